"""Level C: a mother or daughter worker.

In the runtime foundation a worker pulses (the runtime does that), reports its status,
and obeys commands from the manager or the operator (stop, resume, shutdown, stall).
Its planner and explorer roles are built on top of this in the live team.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from agents.coordination.team import TeamConfig
from protocol.bodies import Patch, PatchAck
from protocol.brain import Brain, IdleBrain, StepInput, StepOutput
from protocol.messages import Command, Mail, Message, Pulse, Status, Tier, WorldPlan, WorldTile
from protocol.runtime.history import History, pack_cells
from protocol.runtime.session import Runtime
from protocol.runtime.stepping import Stepper

log = logging.getLogger("fcoord.worker")

PLAN_PERIOD_S = 5.0  # sim seconds between a planner's unchanged WorldPlans (late watchers)


def default_worker_brain(name: str, team: TeamConfig | None) -> Brain:
    if team is None:
        return IdleBrain()
    from agents.brains.worker import WorkerBrain

    return WorkerBrain(name, team)


@dataclass(slots=True)
class Worker:
    """A worker: status reports, commands, and its brain stepped with the world."""

    tier: Tier
    team: TeamConfig | None = None
    status_period: float = 0.5  # wall seconds between status reports
    state: str = "idle"
    brain_factory: Callable[[str, TeamConfig | None], Brain] = default_worker_brain
    brain_thread: bool = True  # a long step in a thread, a short one inline (Stepper.in_thread)
    drop: Callable[[Mail], bool] | None = None  # test hook: lose mail at the sender
    history: History = field(default_factory=lambda: History(None))
    _rt: Runtime | None = None
    _stepper: Stepper | None = None
    _patches: dict[int, bytes] = field(default_factory=dict)  # sent to a manager, unacked
    _accepted: int = 0
    _report_seq: int = 0
    _fenced: int = 0
    _managers: frozenset[str] = frozenset()  # the grandmothers: who may acknowledge patches
    _plan: tuple[WorldTile, ...] = ()  # the last WorldPlan sent
    _plan_due: float = 0.0  # sim time: resend an unchanged plan from then on
    _plan_seq: int = 0

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.cmd(rt.name), self.on_command, (Command,))
        rt.subscribe(rt.keys.operator_cmd(rt.name), self.on_command, (Command,))
        peers = self.team.early_peers_of(rt.name) if self.team else ()
        self._stepper = stepper = Stepper(
            self.brain_factory(rt.name, self.team),
            in_thread=self.brain_thread,
            peers=peers,
            drop=self.drop,
            on_output=self._on_output,
        )
        # The managers' pulses carry their epoch: a takeover is known within a pulse period,
        # so a stale manager's mails are fenced even before the new one has mailed us.
        robots = self.team.robots if self.team else ()
        self._managers = frozenset(r.name for r in robots if r.tier == "grandmother")
        for g in sorted(self._managers):
            rt.subscribe(rt.keys.pulse(g), self.on_manager_pulse, (Pulse,))
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(stepper.run(rt))
                tg.create_task(self._report_loop(rt))
        finally:
            self.history.close()

    def on_manager_pulse(self, key: str, message: Message) -> None:
        book = self._stepper.book if self._stepper is not None else None
        if isinstance(message, Pulse) and message.term is not None and book is not None:
            book.see_term(message.term)

    def _on_output(self, inp: StepInput, out: StepOutput) -> None:
        """The history a checker reads: each (epoch, manager) accepted, mails fenced, and
        every patch a manager acknowledged with the cells it held."""
        book = self._stepper.book if self._stepper is not None else None
        if book is None:
            return
        for term, manager in book.accepted[self._accepted :]:
            self.history.record("accepted", term=term, manager=manager)
        self._accepted = len(book.accepted)
        if book.fenced > self._fenced:
            self.history.record("fenced", count=book.fenced - self._fenced, seen=book.term_seen)
            self._fenced = book.fenced
        for rec in out.records:  # what the brain noted (tasks, planner_stalled, bad_patch…)
            log.info("%s at %.1f s: %s %s%s", rec.robot, inp.now, rec.event, rec.cause,
                     f": {rec.detail}" if rec.detail else "")  # fmt: skip
        managers = self._managers
        for sender, body in inp.mails:
            if isinstance(body, PatchAck) and sender in managers:
                cells = self._patches.pop(body.seq, None)
                if cells is not None:
                    self.history.record("ack", seq=body.seq, manager=sender,
                                        cells_dz=pack_cells(cells))  # fmt: skip
        for to, body in out.mails:
            if isinstance(body, Patch) and to in managers:
                self._patches[body.seq] = body.cells
        self._publish_plan(inp.now)

    def _publish_plan(self, now: float) -> None:
        """As planner, publish its local worlds (``<robot>/worlds``) when they change and
        every :data:`PLAN_PERIOD_S`; once empty when it stops planning.  For watchers only.
        Runs between two steps, so the brain is not being stepped while it is read."""
        rt, stepper = self._rt, self._stepper
        planner = getattr(stepper.brain, "planner", None) if stepper is not None else None
        if rt is None or (planner is None and not self._plan):
            return
        if not rt.listened(rt.keys.worlds(rt.name)):
            return  # nobody watching: what a watcher arriving later is sent is the plan then
        tiles = planner.plan() if planner is not None else ()
        if not tiles and not self._plan:
            return
        if tiles == self._plan and now < self._plan_due:
            return
        self._plan, self._plan_due = tiles, now + PLAN_PERIOD_S
        self._plan_seq += 1
        resolution = planner.task.cell_size if planner is not None else 1.0
        rt.publish(rt.keys.worlds(rt.name), WorldPlan(
            sender=rt.name, sim_time=now, seq=self._plan_seq, resolution=resolution,
            tiles=tiles))  # fmt: skip

    async def _report_loop(self, rt: Runtime) -> None:
        while True:
            self.report(rt)
            await asyncio.sleep(self.status_period)

    def report(self, rt: Runtime) -> None:
        rt.publish(
            rt.keys.report(rt.name),
            Status(
                sender=rt.name,
                tier=self.tier,
                state=self.state,  # type: ignore[arg-type]
                sim_time=rt.sim_time,
                rejected=rt.rejected_total,
                rejected_by=dict(rt.rejected_by),
                seq=self._report_seq,
                incarnation=rt.incarnation,
            ),
        )
        self._report_seq += 1

    def on_command(self, key: str, message: Message) -> None:
        if not isinstance(message, Command) or message.target != self._name_of(key):
            return
        if self._rt is None or self._rt.keys.sender_of(key) not in ("manager", "operator"):
            return
        log.info("command %s from %s", message.action, message.sender)
        if message.action == "stop":
            self.state = "stopped"
        elif message.action == "resume":
            self.state = "idle"
        elif message.action == "stall":
            # Fault injection: a hang *inside* Python.  Blocking the loop on purpose stops
            # the pulses while Zenoh's own threads keep the liveliness token alive.
            time.sleep(message.seconds)
        elif message.action == "shutdown" and self._rt is not None:
            self._rt.request_stop()

    @staticmethod
    def _name_of(key: str) -> str:
        return key.rsplit("/", 1)[-1]
