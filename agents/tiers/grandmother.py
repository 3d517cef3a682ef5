"""Level B: the grandmother manager.

A grandmother waits for the base station's handover (the group task and the team).  The
one it names becomes the manager: it tracks every other robot's health through
:class:`protocol.health.HealthTracker`, fed by pulses and liveliness PUT/DELETE, records
events (complete failure with cause ``liveliness`` or ``pulse-timeout``, re-admission as
a spare, …) as JSON lines and on ``manager/events``, and answers ``manager/status``
queries with its health table.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from agents.coordination.team import TeamConfig, TeamConfigError, parse_team
from protocol.bodies import GroupTask, Patch, PatchAck
from protocol.brain import Brain, StepInput, StepOutput
from protocol.errors import RemoteProtocolError
from protocol.health import Health, HealthEvent, HealthTracker
from protocol.messages import (
    Event,
    Handover,
    HandoverAck,
    HealthEntry,
    HealthTable,
    Message,
    Pulse,
    Status,
)
from protocol.runtime.session import Runtime
from protocol.runtime.stepping import Stepper

log = logging.getLogger("fcoord.manager")


def default_manager_brain(name: str, team: TeamConfig, task: GroupTask) -> Brain:
    from agents.brains.manager import ManagerBrain

    return ManagerBrain(name, team, task)


BrainFactory = Callable[[str, TeamConfig, GroupTask], Brain]


@dataclass(slots=True)
class Manager:
    events_path: Path | None = None
    pulse_period: float = 0.1
    miss_limit: int = 3
    check_period: float = 0.01  # wall seconds between pulse-deadline checks
    hang_grace: float = 2.0  # wall seconds a pulse-timeout must last to reach coordination
    brain_factory: BrainFactory = default_manager_brain
    brain_thread: bool = True  # step the brain in a thread (see Stepper.in_thread)
    # Wall clock for pulses and failure detection (the only wall-time facts a manager uses;
    # DESIGN.md principle 5), injectable for tests.
    clock: Callable[[], float] = time.time
    team: TeamConfig | None = None
    task: GroupTask | None = None
    tracker: HealthTracker | None = None
    ever_failed: set[str] = field(default_factory=set)
    readmitted: set[str] = field(default_factory=set)
    roles: dict[str, str] = field(default_factory=dict)
    reported_rejects: dict[str, int] = field(default_factory=dict)
    _handed: asyncio.Event = field(default_factory=asyncio.Event)
    _events_file: IO[str] | None = None
    _rt: Runtime | None = None
    _brain: Brain | None = None
    _held: dict[str, list[str]] = field(default_factory=dict)
    acked: dict[str, list[np.ndarray]] = field(default_factory=dict)

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.handover, self.on_handover)
        rt.serve_queries(rt.keys.status, self.on_status_query)
        await self._handed.wait()
        assert self.team is not None
        workers = tuple(r.name for r in self.team.robots if r.name != rt.name)
        self.tracker = HealthTracker(workers, self.pulse_period, self.miss_limit)
        for r in self.team.robots:
            self.roles[r.name] = "manager" if r.name == rt.name else "worker"
        if self.events_path is not None:
            self.events_path.parent.mkdir(parents=True, exist_ok=True)
            self._events_file = self.events_path.open("a", encoding="utf-8")
        self.record(HealthEvent(rt.name, "manager", "handover", self.clock(), rt.sim_time))
        rt.subscribe(rt.keys.all_pulses, self.on_pulse)
        rt.watch_liveliness(rt.keys.all_alive, self.on_token)
        rt.subscribe(rt.keys.all_reports, self.on_report)
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._check_loop(rt))
                if self.task is not None:
                    brain = self.brain_factory(rt.name, self.team, self.task)
                    self._brain = brain
                    stepper = Stepper(
                        brain,
                        health=self._health_facts,
                        on_output=self._on_output,
                        in_thread=self.brain_thread,
                        peers=self.team.peers_of(rt.name),
                    )
                    tg.create_task(stepper.run(rt))
        finally:
            if self._events_file is not None:
                self._events_file.close()
            if self.events_path is not None:
                self.write_final(self.events_path.parent)

    async def _check_loop(self, rt: Runtime) -> None:
        assert self.tracker is not None
        last = self.clock()
        while True:
            now = self.clock()
            lag = now - last - self.check_period
            if lag > self.pulse_period:
                # Our own loop was stalled: we did not listen, so nobody missed a pulse.
                log.warning("manager stalled for %.0f ms; not counted against pulses", lag * 1000)
                self.tracker.forgive(lag)
            last = now
            for ev in self.tracker.check(now, rt.sim_time):
                self.record(ev)
            await asyncio.sleep(self.check_period)

    def _health_facts(self) -> tuple[frozenset[str], frozenset[str]]:
        """Robots the runtime saw fail completely, and those re-admitted since (for the brain)."""
        if self.tracker is None:
            return frozenset(), frozenset()
        return self.tracker.gone(self.clock(), self.hang_grace), frozenset(self.readmitted)

    def _on_output(self, inp: StepInput, out: StepOutput) -> None:
        rt = self._rt
        assert rt is not None
        for rec in out.records:
            self.record(
                HealthEvent(rec.robot, rec.event, rec.cause, self.clock(), inp.now), rec.detail
            )
        self._note_acks(inp, out)
        allocation = getattr(self._brain, "allocation", None)
        if allocation is not None and self.team is not None:
            held = {
                r.name: list(allocation.tasks_of(r.name))
                for r in self.team.robots
                if r.name != rt.name
            }
            if held != self._held:
                self._held = held
                for robot, tasks in held.items():
                    self.roles[robot] = "+".join(tasks) if tasks else "spare"
                self.record(
                    HealthEvent(rt.name, "roles", "", self.clock(), inp.now),
                    json.dumps({"roles": held}, sort_keys=True),
                )

    def _note_acks(self, inp: StepInput, out: StepOutput) -> None:
        """Keep, per robot, every map cell the manager has acknowledged (for audits)."""
        patches = {
            (sender, body.seq): body.cells for sender, body in inp.mails if isinstance(body, Patch)
        }
        for to, body in out.mails:
            if isinstance(body, PatchAck) and (to, body.seq) in patches:
                cells = np.frombuffer(patches[(to, body.seq)], dtype="<i4")
                self.acked.setdefault(to, []).append(cells.astype(np.int32))

    def write_final(self, run_dir: Path) -> None:
        """The global map (OccupancyGrid states) and each robot's acknowledged cells."""
        brain_map = getattr(self._brain, "map", None)
        if brain_map is None:
            return
        np.save(run_dir / "global_map.npy", np.asarray(brain_map.states(), dtype=np.int8))
        (run_dir / "acked").mkdir(exist_ok=True)
        for robot, chunks in self.acked.items():
            cells = np.unique(np.concatenate(chunks)) if chunks else np.zeros(0, np.int32)
            np.save(run_dir / "acked" / f"{robot}.npy", cells)

    # --- handlers ----------------------------------------------------------------------
    def on_handover(self, key: str, message: Message) -> None:
        rt = self._rt
        if rt is None or not isinstance(message, Handover) or message.manager != rt.name:
            return
        if self.team is None:
            try:
                self.team = parse_team(message.team_toml, source="handover")
            except TeamConfigError as exc:
                raise RemoteProtocolError(
                    f"handover team invalid: {exc}", key=key, sender="base"
                ) from None
            self.task = message.task
            log.info(
                "handover accepted: %d robots, group task %s",
                len(self.team.robots),
                message.group_task,
            )
            self._handed.set()
        rt.publish(rt.keys.ack(rt.name), HandoverAck(sender=rt.name, seq=message.seq))

    def on_pulse(self, key: str, message: Message) -> None:
        if self.tracker is None or self._rt is None or not isinstance(message, Pulse):
            return
        ev = self.tracker.on_pulse(message.sender, self.clock(), self._rt.sim_time)
        if ev is not None:
            self.record(ev)

    def on_token(self, key: str, present: bool) -> None:
        if self.tracker is None or self._rt is None:
            return
        robot = self._rt.keys.sender_of(key)
        ev = self.tracker.on_token(robot, present, self.clock(), self._rt.sim_time)
        if ev is not None:
            self.record(ev)

    def on_report(self, key: str, message: Message) -> None:
        if isinstance(message, Status):
            self.reported_rejects[message.sender] = message.rejected

    def on_status_query(self, key: str, payload: bytes) -> HealthTable:
        rt = self._rt
        assert rt is not None
        entries: list[HealthEntry] = []
        now = self.clock()
        if self.team is not None and self.tracker is not None:
            for robot in self.team.robots:
                if robot.name == rt.name:
                    health, age = "alive", 0.0
                else:
                    health = self.tracker.health(robot.name).value
                    last = self.tracker.last_pulse(robot.name)
                    age = now - last if last >= 0 else -1.0
                entries.append(
                    HealthEntry(
                        robot=robot.name,
                        tier=robot.tier,
                        health=health,  # type: ignore[arg-type]
                        role=self.roles.get(robot.name, ""),
                        last_pulse_age_s=round(age, 4),
                        rejected=rt.rejected_total
                        if robot.name == rt.name
                        else self.reported_rejects.get(robot.name, 0),
                    )
                )
        return HealthTable(
            sender=rt.name, sim_time=rt.sim_time, entries=tuple(entries), rejected=dict(rt.rejected)
        )

    # --- events --------------------------------------------------------------------------
    def record(self, ev: HealthEvent, detail: str = "") -> None:
        rt = self._rt
        assert rt is not None
        if ev.event == "complete_failure":
            self.ever_failed.add(ev.robot)
            self.readmitted.discard(ev.robot)
        if ev.event == "readmitted":
            self.roles[ev.robot] = "spare"
            self.readmitted.add(ev.robot)
        level = logging.WARNING if ev.event in ("complete_failure", "suspect") else logging.INFO
        log.log(level, "%s %s (%s) at sim %.2f s", ev.robot, ev.event, ev.cause, ev.sim_time)
        message = Event(
            sender=rt.name,
            event=ev.event,
            robot=ev.robot,
            cause=ev.cause,
            wall_time=ev.wall_time,
            sim_time=ev.sim_time,
            detail=detail[:4096],
        )
        if self._events_file is not None:
            self._events_file.write(json.dumps(message.model_dump(exclude={"kind"})) + "\n")
            self._events_file.flush()
        rt.publish(rt.keys.events, message)

    @property
    def health(self) -> dict[str, Health]:
        return self.tracker.snapshot() if self.tracker is not None else {}
