"""A worker robot's brain (a mother or a daughter): idle until its first
:class:`~protocol.bodies.Assign`, then the planner and/or explorer task it holds.

The worker routes mails to its task brains, merges their outputs, follows re-assignments
(an ``Assign`` with a higher epoch; older ones are ignored) and, every T_m, sends the
manager one :class:`~protocol.bodies.Achievement` with RA/RA′ for each task it held over the
interval (eq 7; definitions in :mod:`agents.brains.achievement`).  An explorer whose task
is taken away halts its body.  A worker holding no task (a spare) has nothing to report
and sleeps until mail comes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agents.brains.common import encode_cells, interval_index, next_boundary
from agents.brains.explorer import RESEND_PERIODS, ExplorerBrain
from agents.brains.planner import PlannerBrain
from agents.coordination.team import TeamConfig
from agents.exploration.occupancy import GRID_UNKNOWN
from protocol.bodies import (
    Achievement,
    AchievementEntry,
    AreaAssign,
    Assign,
    ExplorerState,
    GroupTask,
    Patch,
    PatchAck,
    Progress,
    TaskScores,
    TeamBody,
)
from protocol.brain import Record, StepInput, StepOutput
from protocol.messages import WorldCommand


@dataclass(slots=True)
class WorkerBrain:
    """One worker: ``WorkerBrain(name, team)``."""

    name: str
    team: TeamConfig
    manager: str = ""
    epoch: int = -1
    tasks: tuple[str, ...] = ()
    task: GroupTask | None = None
    planner: PlannerBrain | None = None
    explorer: ExplorerBrain | None = None
    _next_report: float = -1.0
    _t0: float = 0.0
    _assigns: list[Assign] = field(default_factory=list)
    # Between explorers (the task dropped, perhaps given back later): the last patch seq
    # used, and the unacknowledged patches, re-sent to the manager until it acknowledges
    # them — what a worker saw is never lost because its task changed.
    _patch_seq: int = 0
    _orphans: dict[int, Patch] = field(default_factory=dict)
    _orphans_at: float = -math.inf

    def step(self, inp: StepInput) -> StepOutput:
        now = inp.now
        if not self.tasks and 0 <= self._next_report <= now + 1e-9:
            # A spare sleeps through the boundaries (it has nothing to report); on waking,
            # its interval starts at the last boundary, as if it had woken at each one.
            self._t0 = math.floor(now / self._period + 1e-9) * self._period
            self._next_report = next_boundary(now, self._period)
        commands: list[WorldCommand] = []
        records: list[Record] = []
        to_planner: list[tuple[str, TeamBody]] = []
        to_explorer: list[tuple[str, TeamBody]] = []
        for sender, body in inp.mails:
            if isinstance(body, Assign):
                if body.epoch > self.epoch:
                    if body.resync:
                        # Before the new tasks: an Assign that takes the planner or explorer
                        # task away drops that brain, and its map with it (chaos seed 22 run
                        # 5: a fresh manager's devolution moved m2 off the planner task in
                        # its resync Assign, and 106 945 acknowledged cells went with m2's
                        # map).  The patch goes to the new manager (resent until acked).
                        self._resync(records)
                    self._apply(sender, body, now, commands, records)
            elif isinstance(body, ExplorerState | TaskScores | Patch | Progress):
                to_planner.append((sender, body))
            elif isinstance(body, PatchAck):
                self._orphans.pop(body.seq, None)
                to_explorer.append((sender, body))
            elif isinstance(body, AreaAssign):
                to_explorer.append((sender, body))
        mails: list[tuple[str, TeamBody]] = []
        wakes: list[float | None] = []
        watch = None
        if self.planner is not None:
            out = self.planner.step(StepInput(inp.step, now, tuple(to_planner)))
            mails += out.mails
            records += out.records
            wakes.append(out.wake_at)
        if self.explorer is not None:
            out = self.explorer.step(StepInput(inp.step, now, tuple(to_explorer), inp.obs))
            mails += out.mails
            commands += out.commands
            records += out.records
            wakes.append(out.wake_at)
            watch = out.watch
        if self._orphans and self.manager:
            resend_at = self._orphans_at + RESEND_PERIODS * self._period
            if now >= resend_at - 1e-9:
                self._orphans_at = now
                resend_at = now + RESEND_PERIODS * self._period
                mails += [(self.manager, body) for _, body in sorted(self._orphans.items())]
            wakes.append(resend_at)
        if self.manager and self._next_report >= 0 and now >= self._next_report - 1e-9:
            report = self._achievement(now)
            if report is not None:
                mails.append((self.manager, report))
            self._t0 = now
            self._next_report = next_boundary(now, self._period)
        if self._next_report > now and self.tasks:
            wakes.append(self._next_report)
        future = [w for w in wakes if w is not None and w > now]
        return StepOutput(mails=tuple(mails), commands=tuple(commands),
                          wake_at=min(future) if future else None, records=tuple(records),
                          watch=watch)

    @property
    def _period(self) -> float:
        return self.task.period_s if self.task is not None else self.team.monitoring.period

    def _apply(self, sender: str, body: Assign, now: float, commands: list[WorldCommand],
               records: list[Record]) -> None:
        self.epoch = body.epoch
        self.manager = sender  # after a takeover: the new manager (its Assign says so)
        if body.task is not None:
            self.task = body.task
        before = self.tasks
        self.tasks = tuple(body.tasks)
        task = self.task
        if "planner" in self.tasks and task is not None:
            if self.planner is None:
                self.planner = PlannerBrain(self.name, self.team, task, sender,
                                            tuple(body.explorers), body.done_areas)
            else:
                self.planner.manager = sender
                self.planner.set_explorers(body.explorers, now)
                self.planner.inherit(body.done_areas)
        elif self.planner is not None:
            self.planner = None
        if "explorer" in self.tasks and task is not None:
            if self.explorer is None:
                self.explorer = ExplorerBrain(self.name, self.team.robot(self.name), task,
                                              sender, body.planner,
                                              first_patch_seq=self._patch_seq,
                                              carried=self._orphans)
                self._orphans = {}
            else:
                self.explorer.set_manager(sender)
                self.explorer.set_planner(body.planner)
        elif self.explorer is not None:
            commands += self.explorer.stop()
            self._patch_seq = max(self._patch_seq, self.explorer.last_patch_seq)
            self._orphans.update(self.explorer.unacked_patches())
            self._orphans_at = -math.inf
            self.explorer = None
        if self._next_report < 0:
            self._next_report = next_boundary(now, self._period)
            self._t0 = now
        if before != self.tasks:
            records.append(Record("tasks", self.name, cause=f"epoch {body.epoch}",
                                  detail=",".join(self.tasks) or "spare"))

    def _resync(self, records: list[Record]) -> None:
        """The new manager lacks the old one's log: send it everything this worker's maps
        know (the planner's holds its explorers' cells; the explorer's its own), as one
        state patch re-sent until acknowledged."""
        maps = [b.map for b in (self.planner, self.explorer) if b is not None]
        if not maps:
            return
        states = maps[0].states().reshape(-1)
        for other in maps[1:]:
            more = other.states().reshape(-1)
            states = np.where(states == GRID_UNKNOWN, more, states)
        known = np.flatnonzero(states != GRID_UNKNOWN)
        if known.size == 0:
            return
        if self.explorer is not None:
            seq = self.explorer.claim_patch_seq()
        else:
            self._patch_seq += 1
            seq = self._patch_seq
        self._orphans[seq] = Patch(seq=seq, cells=encode_cells(known),
                                   states=states[known].astype(np.int8).tobytes())
        self._orphans_at = -math.inf
        records.append(Record("resync", self.name, cause=f"patch {seq}",
                              detail=f"{known.size} cells"))

    def _achievement(self, now: float) -> Achievement | None:
        entries: list[AchievementEntry] = []
        work: dict[str, float] = {}
        if self.planner is not None:
            tally, t = self.planner.close_interval()
            entries += tally.entries()
            work["planner"] = t
        if self.explorer is not None:
            et = self.explorer.close_interval()
            entries += et.entries(self.explorer.robot)
            work["explorer"] = et.t_work
        if not entries:
            return None
        return Achievement(interval=interval_index(now, self._period), t0=self._t0, t1=now,
                           entries=tuple(entries), work_s=work)
