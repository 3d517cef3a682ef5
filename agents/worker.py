"""Level C: a mother or daughter worker.

In the runtime foundation a worker pulses (the runtime does that), reports its status,
and obeys commands from the manager or the operator (stop, resume, shutdown, stall).
Its planner and explorer roles are built on top of this in the live team.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass

from agents.runtime import Runtime
from protocol.messages import Command, Message, Status, Tier

log = logging.getLogger("fcoord.worker")


@dataclass(slots=True)
class Worker:
    tier: Tier
    status_period: float = 0.5  # wall seconds between status reports
    state: str = "idle"
    _rt: Runtime | None = None

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.cmd(rt.name), self.on_command)
        rt.subscribe(rt.keys.operator_cmd(rt.name), self.on_command)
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
        if key.split("/")[2] not in ("manager", "operator"):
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
