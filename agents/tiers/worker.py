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
from dataclasses import dataclass

from agents.coordination.team import TeamConfig
from protocol.brain import Brain, IdleBrain
from protocol.messages import Command, Message, Status, Tier
from protocol.runtime.session import Runtime
from protocol.runtime.stepping import Stepper

log = logging.getLogger("fcoord.worker")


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
    brain_thread: bool = True  # step the brain in a thread (see Stepper.in_thread)
    _rt: Runtime | None = None

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.cmd(rt.name), self.on_command)
        rt.subscribe(rt.keys.operator_cmd(rt.name), self.on_command)
        peers = self.team.peers_of(rt.name) if self.team else ()
        stepper = Stepper(
            self.brain_factory(rt.name, self.team), in_thread=self.brain_thread, peers=peers
        )
        async with asyncio.TaskGroup() as tg:
            tg.create_task(stepper.run(rt))
            tg.create_task(self._report_loop(rt))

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
            ),
        )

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
