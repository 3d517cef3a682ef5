"""The manager's brain (the grandmother, paper §4 and §6): devolve the worker tasks, keep the
global map, and run feedback coordination every T_m.

Per release:

* every :class:`~protocol.bodies.Patch` is merged into the global map and acknowledged
  (:class:`~protocol.bodies.PatchAck`) — merged first, so nothing acknowledged is lost;
* :class:`~protocol.bodies.Achievement` reports are kept for their interval;
  :class:`~protocol.bodies.Progress` from planners is kept (rules 5 and 6 read it).

Every T_m (at ``k·T_m + grace``, once the workers' reports sent at ``k·T_m`` are in):
``record_interval`` + ``assess`` (eq 7–15; CF needs the runtime's ``failed`` set), one
``failure_detected`` record per (robot, kind, task), :class:`~protocol.bodies.TaskScores` to
the planners when ``task_score_feedback``, and — when ``tr_feedback`` — a reallocation
(§6.2) if a failure was found or explorers sit idle with no suitable local world left
(fewer unexplored local worlds than explorers, or only bog worlds and no tracked explorer).
Rule 5 gets ``needs_drive = {"explorer": "tracked"}`` while bog local worlds remain, rule 6
``remaining = {"explorer": unexplored local worlds}``.  Robots whose tasks (or planner /
explorer links) changed get a new ``Assign`` with a higher epoch.

Decisions: ORA/ORA′ (eq 8–9) integrate the last :data:`OTES_WINDOW` intervals ("N task
monitoring time intervals"; ``otes_window=None``: all of them), so a robot that starts to
perform poorly mid-run falls below OTES_T within a few T_m instead of after many times
its healthy history; robots with no data in the window keep the last OTES they were judged
with for the re-ranking (a poor performer that left its task does not get its full value
back).  A
readmitted robot (pulse back after a complete failure) is told it holds no
task and becomes a spare again: its column of the capability matrix is restored (minus
tasks it partially failed).  A new planner is sent the global map as one patch, and the
areas earlier planners' explorers reported done (``Assign.done_areas``): it does not know
them from the map, where some of their cells stay unknown, and its tiling may differ.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agents.brains.common import decode_areas, encode_areas, encode_cells, map_patch
from agents.coordination import Allocation, Monitor, MonitorState, Report, devolve, reallocate
from agents.coordination.monitoring import Assessment, TaskBatch, Verdict
from agents.coordination.team import MonitoringConfig, TeamConfig
from agents.exploration import OccupancyMap
from agents.exploration.occupancy import GRID_UNKNOWN
from protocol.bodies import (
    Achievement,
    Assign,
    GroupTask,
    Patch,
    PatchAck,
    Progress,
    TaskScores,
    TeamBody,
)
from protocol.brain import Record, StepInput, StepOutput
from protocol.messages import NO_PLANNER

OTES_WINDOW = 3
"""Monitoring intervals that ORA/ORA′ (eq 8–9), hence OTES and TS, integrate over."""

_KIND = {
    Verdict.COMPLETE_FAILURE: "CF",
    Verdict.PARTIAL_FAILURE: "PF",
    Verdict.POOR_PERFORMANCE: "PP",
}


def monitoring_for(team: TeamConfig, task: GroupTask) -> TeamConfig:
    """The team file with the scenario's T_m and threshold overrides applied."""
    m = team.monitoring
    cfg = MonitoringConfig(
        period=task.period_s,
        tes_threshold=m.tes_threshold if task.tes_threshold is None else task.tes_threshold,
        otes_threshold=m.otes_threshold if task.otes_threshold is None else task.otes_threshold,
    )
    return team.model_copy(update={"monitoring": cfg})


@dataclass(frozen=True, slots=True)
class _Link:
    tasks: tuple[str, ...]
    planner: str
    explorers: tuple[str, ...]


@dataclass(slots=True)
class ManagerBrain:
    """The grandmother: ``ManagerBrain(name, team, task)``."""

    name: str
    team: TeamConfig
    task: GroupTask
    map: OccupancyMap = field(init=False)
    allocation: Allocation | None = None
    monitor: Monitor = field(init=False)
    state: MonitorState = field(init=False)
    epoch: int = 0
    workers_employed: dict[str, set[str]] = field(default_factory=dict)
    complete: bool = False
    assessments: list[Assessment] = field(default_factory=list)
    otes_window: int | None = OTES_WINDOW
    # The last intervals' reports, each in array form (``Monitor.batch``) once: the OTES
    # window re-records them every interval (a Table 1 run re-batched each ~3 times).
    _recent: list[list[TaskBatch]] = field(default_factory=list)
    _last_otes: dict[tuple[str, str], float] = field(default_factory=dict)
    _initial: Allocation | None = None
    _links: dict[str, _Link] = field(default_factory=dict)
    _reports: dict[int, dict[str, Achievement]] = field(default_factory=dict)
    _progress: dict[str, Progress] = field(default_factory=dict)
    # Areas any planner's explorers closed (Progress.done_areas), for the next planner.
    _done_areas: set[tuple[int, int, int, int]] = field(default_factory=set)
    _detected: set[tuple[str, str, str]] = field(default_factory=set)
    _pf: set[tuple[str, str]] = field(default_factory=set)
    # Robots this brain was told had failed completely and that have not been readmitted
    # since.  Only those are readmitted: the runtime reports a robot as readmitted for as
    # long as it stays back, and also after a blip too short to have been reported failed
    # (a pulse gap under the grace); readmitting those would strip tasks they still hold.
    _failed_seen: set[str] = field(default_factory=set)
    _due: float = 0.0
    _interval: int = 0
    _explored: dict[str, float] = field(default_factory=dict)
    _work: dict[str, float] = field(default_factory=dict)
    _map_seq: int = 0
    _headless_since: float | None = None  # sim time since which nobody can plan
    _announce: bool = False  # a takeover: tell every worker who manages now
    _resync: bool = False  # ... and ask each for its whole map (see take_over)

    def __post_init__(self) -> None:
        self.team = monitoring_for(self.team, self.task)
        self.map = OccupancyMap((self.task.rows, self.task.cols), self.task.cell_size,
                                source=self.name)
        self.monitor = Monitor.from_team(self.team)
        self.state = self.monitor.start()

    @property
    def period(self) -> float:
        return self.task.period_s

    @property
    def grace(self) -> float:
        """Sim seconds after a boundary at which the interval's reports are assessed."""
        return min(0.5, 0.05 * self.period)

    def take_over(self, name: str, *, resync: bool = False, epoch_floor: int = 0) -> None:
        """A standby's replica becomes the manager ``name``: at its next step it sends every
        worker its tasks again (an ``Assign`` from the new sender), so workers mail it from
        then on and resend what the old manager never acknowledged.  ``resync``: this brain
        lacks the old manager's log (a candidate took over), so those Assigns ask every
        worker for its whole map.  ``epoch_floor``: Assign epochs go on from here, so a
        fresh brain's are newer than any the old manager sent (workers obey only newer)."""
        self.name = name
        self.epoch = max(self.epoch, epoch_floor)
        self._announce = True
        self._resync = resync

    # -- the step ---------------------------------------------------------------------------

    def step(self, inp: StepInput) -> StepOutput:
        mails: list[tuple[str, TeamBody]] = []
        records: list[Record] = []
        if self.allocation is None:
            self._announce = False  # the devolution tells every worker who manages
            self._devolve(inp.now, mails, records)
        elif self._announce:
            self._announce = False
            self._send_links(self.allocation, "takeover", mails, force=True)
        for sender, body in inp.mails:
            if isinstance(body, Patch):
                try:
                    self.map.merge(map_patch(sender, body, self.map.shape))
                except ValueError as exc:
                    records.append(Record("bad_patch", sender, cause="manager",
                                          detail=str(exc)))
                    continue
                mails.append((sender, PatchAck(seq=body.seq)))
            elif isinstance(body, Achievement):
                self._reports.setdefault(body.interval, {})[sender] = body
            elif isinstance(body, Progress):
                self._progress[sender] = body
                if body.done_areas:
                    self._done_areas.update(decode_areas(body.done_areas))
                if ((body.finished or body.stalled) and not self.complete
                        and self._is_planner(sender)):
                    self.complete = True
                    event = "exploration_complete" if body.finished else "exploration_stalled"
                    records.append(Record(event, self.name, cause=sender,
                                          detail=json.dumps(self.employed_counts())))
        self._failed_seen |= inp.failed
        for robot in sorted((inp.readmitted & self._failed_seen) - inp.failed):
            self._failed_seen.discard(robot)
            self._readmit(robot, mails, records)
        while inp.now >= self._due - 1e-9:
            self._interval += 1
            self._feedback(inp.now, inp.failed, mails, records)
            self._due = (self._interval + 1) * self.period + self.grace
        return StepOutput(mails=tuple(mails), wake_at=self._due, records=tuple(records))

    def employed_counts(self) -> dict[str, int]:
        """How many workers ever held each task (the paper's Fig 4)."""
        return {t: len(rs) for t, rs in sorted(self.workers_employed.items())}

    def _is_planner(self, robot: str) -> bool:
        return self.allocation is not None and robot in self.allocation.assignment.get(
            "planner", ())

    # -- allocation -------------------------------------------------------------------------

    def _devolve(self, now: float, mails: list[tuple[str, TeamBody]],
                 records: list[Record]) -> None:
        self.allocation = devolve(self.team, exclude=[self.name])
        self._initial = self.allocation
        self._due = self.period + self.grace
        records.append(Record("devolved", self.name, detail=json.dumps(
            {t: list(self.allocation.assignment[t]) for t in self.allocation.task_order})))
        self._send_links(self.allocation, "devolution", mails, force=True)

    def _links_of(self, a: Allocation) -> dict[str, _Link]:
        planners = tuple(sorted(a.assignment.get("planner", ())))
        explorers = tuple(sorted(a.assignment.get("explorer", ())))
        sup: dict[str, str] = {}
        team_of: dict[str, list[str]] = {p: [] for p in planners}
        for k, e in enumerate(explorers):
            if planners:
                p = planners[k % len(planners)]
                sup[e] = p
                team_of[p].append(e)
        out = {}
        for r in a.robots:
            tasks = a.tasks_of(r)
            out[r] = _Link(
                tasks=tasks,
                planner=sup.get(r, "") if "explorer" in tasks else "",
                explorers=tuple(team_of.get(r, ())) if "planner" in tasks else (),
            )
        return out

    def _send_links(self, a: Allocation, reason: str, mails: list[tuple[str, TeamBody]],
                    *, force: bool = False, only: Mapping[str, str] | None = None) -> None:
        links = self._links_of(a)
        changed = [r for r in sorted(links) if force or self._links.get(r) != links[r]]
        if not changed:
            return
        self.epoch += 1
        for r in changed:
            link = links[r]
            old = self._links.get(r)
            inherit = b""
            if "planner" in link.tasks and (old is None or "planner" not in old.tasks):
                self._send_map(r, mails)
                inherit = encode_areas(sorted(self._done_areas))
            util = a.utilisation.get(r, {})
            why = (only or {}).get(r, reason)
            mails.append((r, Assign(
                epoch=self.epoch,
                tasks=link.tasks,
                utilisation={t: u.as_dict() for t, u in sorted(util.items())},
                planner=link.planner,
                explorers=link.explorers,
                task_score_feedback=self.task.task_score_feedback,
                reason=why[:512],
                task=self.task,
                resync=self._resync,
                done_areas=inherit,
            )))
            for t in link.tasks:
                self.workers_employed.setdefault(t, set()).add(r)
        self._links = links
        self._resync = False  # asked once, of every worker (force=True after a takeover)

    def _send_map(self, robot: str, mails: list[tuple[str, TeamBody]]) -> None:
        states = self.map.states().reshape(-1)
        known = np.flatnonzero(states != GRID_UNKNOWN)
        if known.size == 0:
            return
        self._map_seq += 1
        mails.append((robot, Patch(seq=self._map_seq, cells=encode_cells(known),
                                   states=states[known].astype(np.int8).tobytes())))

    def _readmit(self, robot: str, mails: list[tuple[str, TeamBody]],
                 records: list[Record]) -> None:
        a, first = self.allocation, self._initial
        if a is None or first is None or robot not in a.robots:
            return
        j = a.robots.index(robot)
        capable = a.capable.copy()
        capable[:, j] = first.capable[:, j]
        for r, t in self._pf:
            if r == robot:
                capable[a.tasks.index(t), j] = False
        self.allocation = dataclasses.replace(a, capable=capable)
        self.epoch += 1
        self._links[robot] = _Link((), "", ())
        mails.append((robot, Assign(epoch=self.epoch, tasks=(), reason="readmitted: spare",
                                    task=self.task)))
        records.append(Record("readmitted", robot, detail="spare"))

    # -- feedback coordination --------------------------------------------------------------

    def _reports_for(self, interval: int, a: Allocation) -> list[Report]:
        out: list[Report] = []
        got = self._reports.pop(interval, {})
        for old in [k for k in self._reports if k < interval]:
            del self._reports[old]
        for robot in sorted(got):
            rep = got[robot]
            held = set(a.tasks_of(robot))
            by_task: dict[str, tuple[dict[str, dict[str, float]], dict[str, dict[str, float]]]] = {}
            for e in rep.entries:
                if e.task not in held:
                    continue
                keys = self.monitor.schemas[e.task].keys
                if (e.category, e.sub) not in keys:
                    continue
                ach, exp = by_task.setdefault(e.task, ({}, {}))
                ach.setdefault(e.category, {})[e.sub] = e.value
                exp.setdefault(e.category, {})[e.sub] = e.expected
                if e.task == "explorer" and e.category == "sense" and e.sub == "area":
                    self._explored[robot] = self._explored.get(robot, 0.0) + e.value
            if "explorer" in held:
                self._work[robot] = self._work.get(robot, 0.0) + rep.work_s.get("explorer", 0.0)
            for t in sorted(by_task):
                ach, exp = by_task[t]
                out.append(Report(robot, t, ach, exp))
        return out

    def _feedback(self, now: float, failed: frozenset[str], mails: list[tuple[str, TeamBody]],
                  records: list[Record]) -> None:
        a = self.allocation
        assert a is not None
        reports = self.monitor.batch(self._reports_for(self._interval, a))
        self.state = self.monitor.record_interval(self.state, reports)
        assessment = self._assess(reports, a, failed)
        self.assessments.append(assessment)
        failures = assessment.failures()
        for (robot, task), verdict in sorted(failures.items()):
            key = (robot, _KIND[verdict], task)
            if key not in self._detected:
                self._detected.add(key)
                records.append(Record("failure_detected", robot, cause=_KIND[verdict],
                                      detail=task))
            if verdict is Verdict.PARTIAL_FAILURE:
                self._pf.add((robot, task))
        held = {r for rs in a.assignment.values() for r in rs}
        for robot in sorted(failed - held):
            key = (robot, "CF", "")
            if robot in a.robots and key not in self._detected and not any(
                    k[0] == robot and k[1] == "CF" for k in self._detected):
                self._detected.add(key)
                records.append(Record("failure_detected", robot, cause="CF", detail="spare"))
        if self.task.task_score_feedback:
            scores = assessment.task_scores("explorer")
            explorers = sorted(scores)
            body = TaskScores(
                epoch=self.epoch,
                scores={r: scores[r] for r in explorers},
                rates={r: self._explored.get(r, 0.0) / self._work[r]
                       for r in explorers if self._work.get(r, 0.0) > 0},
                explored={r: self._explored.get(r, 0.0) for r in explorers},
                active_time={r: self._work.get(r, 0.0) for r in explorers},
            )
            for p in sorted(a.assignment.get("planner", ())):
                mails.append((p, body))
        if not self.complete:
            self._watch_planners(now, a, failed, records)
        if not self.task.tr_feedback or self.complete:
            return
        progress = self._merged_progress(a)
        idle = self._idle_trigger(a, progress, failed)
        vacant = not (failures or idle) and self._vacancy_trigger(a, progress, failed)
        if not (failures or idle or vacant):
            return
        needs = {"explorer": "tracked"} if progress and progress.bog_local_worlds else {}
        remaining = {"explorer": progress.unexplored_local_worlds} if progress else {}
        result = reallocate(a, assessment, needs_drive=needs,  # type: ignore[arg-type]
                            remaining=remaining, complete_failures=sorted(failed))
        self.allocation = result.allocation
        why: dict[str, str] = {}
        for ch in result.changes:
            if ch.verdict is Verdict.COMPLETE_FAILURE and not ch.before:
                continue  # handled when it failed
            detail = f"{ch.outcome.value}: {'; '.join(ch.reasons)}"
            why[ch.robot] = detail
            cause = _KIND.get(ch.verdict, "") if ch.verdict is not None else (
                "idle" if idle else "vacant" if vacant else "")
            records.append(Record("reallocation", ch.robot, cause=cause, detail=detail[:4000]))
        self._send_links(result.allocation, "reallocation", mails, only=why)

    def _assess(self, reports: list[TaskBatch], a: Allocation,
                failed: frozenset[str]) -> Assessment:
        """eq 11–15 over the window (see the module docstring)."""
        if self.otes_window is None:
            return self.monitor.assess(self.state, a.assignment, pulse_lost=failed)
        self._recent = [*self._recent, reports][-self.otes_window:]
        window = self.monitor.window(self._recent)
        recent = self.monitor.assess(window, a.assignment, pulse_lost=failed)
        for t, r, v, ok in zip(recent.history_tasks, recent.history_robots,
                               recent.history_otes_ind.tolist(),
                               recent.history_judged.tolist(), strict=True):
            if ok:
                self._last_otes[(t, r)] = v
        seen = set(zip(recent.history_tasks, recent.history_robots, strict=True))
        old = sorted(k for k in self._last_otes if k not in seen)
        return dataclasses.replace(
            recent,
            interval=self._interval,
            history_tasks=recent.history_tasks + tuple(t for t, _ in old),
            history_robots=recent.history_robots + tuple(r for _, r in old),
            history_otes_ind=np.concatenate([recent.history_otes_ind,
                                             np.array([self._last_otes[k] for k in old])]),
            history_judged=np.concatenate([recent.history_judged,
                                           np.ones(len(old), dtype=np.bool_)]),
        )

    def _merged_progress(self, a: Allocation) -> Progress | None:
        got = [self._progress[p] for p in sorted(a.assignment.get("planner", ()))
               if p in self._progress]
        if not got:
            return None
        return Progress(
            unexplored_local_worlds=sum(p.unexplored_local_worlds for p in got),
            bog_local_worlds=sum(p.bog_local_worlds for p in got),
            idle_explorers=tuple(sorted({e for p in got for e in p.idle_explorers})),
            finished=all(p.finished for p in got),
            stalled=any(p.stalled for p in got) and all(p.finished or p.stalled for p in got),
        )

    def _watch_planners(self, now: float, a: Allocation, failed: frozenset[str],
                        records: list[Record]) -> None:
        """End the run stalled once nobody can plan for ``planner_vacancy_s``: no live robot
        holds the planner task and none can be given it (TR feedback off, which never
        replaces a planner, or no live robot capable of it).  Without a planner no local
        world is given out and only a planner declares exploration over, so the run went
        on to its timeout (chaos seed 19 run 2: both mothers killed at 419 and 925.5 s,
        then 14 000 sim s of idle explorers).  The wait lets a hung or cut planner come
        back (readmitted, the vacancy trigger gives it the task again)."""
        if "planner" not in a.tasks:
            return
        if any(r not in failed for r in a.assignment.get("planner", ())):
            self._headless_since = None
            return
        i = a.tasks.index("planner")
        if self.task.tr_feedback and any(a.capable[i, j] and r not in failed
                                         for j, r in enumerate(a.robots)):
            self._headless_since = None
            return
        if self._headless_since is None:
            self._headless_since = now
        if now - self._headless_since >= self.team.manager.planner_vacancy_s - 1e-9:
            self.complete = True
            records.append(Record("exploration_stalled", self.name, cause=NO_PLANNER,
                                  detail=self._why_no_planner(a, i, failed)))

    def _why_no_planner(self, a: Allocation, i: int, failed: frozenset[str]) -> str:
        """Each robot that could plan (task ``i``) at the start, and why it cannot now, in
        words: the world puts them in the run's ``ended_because`` (rule 2 keeps a robot
        judged partially failed in a task out of it for good, even with nobody else left,
        so a robot judged so and failed since is named for the partial failure: back, it
        could still not plan; chaos seed 32 run 5)."""
        first = self._initial if self._initial is not None else a
        why: list[str] = []
        for j, r in enumerate(a.robots):
            if not first.capable[i, j]:
                continue
            if (r, "planner") in self._pf:  # (first: a failure since would not free it)
                why.append(f"{r}: partial failure in planner")
            elif r in failed:
                why.append(f"{r}: failed")
            else:
                why.append(f"{r}: not given the task (TR feedback off)")
        return "; ".join(why)

    def _vacancy_trigger(self, a: Allocation, progress: Progress | None,
                         failed: frozenset[str]) -> bool:
        """A task the group task still needs that nobody holds, and a live spare able to do
        it: rule 1 found no spare when the task's last holder failed, and one is back now
        (readmitted).  Not a trigger of the paper's (§6.2 reallocates on failures and idle
        explorers), which never sees a robot come back; without it a chaos run with both
        planners down at once, both back as spares within a minute, left the team without a
        planner, and so without local worlds, until its timeout 14 000 sim s later."""
        held = {r for rs in a.assignment.values() for r in rs}
        spares = [j for j, r in enumerate(a.robots) if r not in held and r not in failed]
        for i, task in enumerate(a.tasks):
            want = a.quantity.get(task, 0)
            if task == "explorer" and progress is not None:
                want = min(want, progress.unexplored_local_worlds)  # rule 6's limit
            if want > 0 and not a.assignment.get(task) and any(a.capable[i, j] for j in spares):
                return True
        return False

    def _idle_trigger(self, a: Allocation, progress: Progress | None,
                      failed: frozenset[str]) -> bool:
        """Idle explorers with no suitable local world left (§6: remove or replace them)."""
        if progress is None or not progress.idle_explorers:
            return False
        explorers = a.assignment.get("explorer", ())
        if progress.unexplored_local_worlds < len(explorers):
            return True
        if progress.bog_local_worlds:
            tracked = {r.name for r in self.team.robots if r.drive == "tracked"}
            employed = any(e in tracked for e in explorers)
            i = a.tasks.index("explorer")
            available = any(a.capable[i, j] and r in tracked and r not in failed
                            for j, r in enumerate(a.robots))
            return not employed and available
        return False
