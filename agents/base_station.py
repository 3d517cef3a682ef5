"""Level A: the base station.

It reads the team file, identifies the manager by capability
(:func:`agents.coordination.team.select_manager`), and hands it the group task and the
team, resending every ``resend_period`` until the manager acknowledges.  Then its job is
done and it leaves: after devolution the team no longer needs it (paper §3).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field

from agents.coordination.team import select_manager
from agents.runtime import Runtime
from protocol.messages import Handover, HandoverAck, Message

log = logging.getLogger("fcoord.base")


class HandoverTimeout(RuntimeError):
    pass


@dataclass(slots=True)
class BaseStation:
    team_toml: str
    team_source: str = "team"
    resend_period: float = 0.2  # wall seconds
    timeout: float = 60.0  # wall seconds to wait for the manager's acknowledgement
    manager: str = ""
    _acked: asyncio.Event = field(default_factory=asyncio.Event)

    async def run(self, rt: Runtime) -> None:
        from agents.coordination.team import parse_team

        team = parse_team(self.team_toml, source=self.team_source)
        self.manager = select_manager(team)
        log.info("manager by capability: %s", self.manager)
        rt.subscribe(rt.keys.ack(self.manager), self.on_ack)
        seq = 0
        try:
            async with asyncio.timeout(self.timeout):
                while not self._acked.is_set():
                    rt.publish(
                        rt.keys.handover,
                        Handover(
                            sender="base",
                            manager=self.manager,
                            group_task="explore",
                            team_toml=self.team_toml,
                            seq=seq,
                        ),
                    )
                    seq += 1
                    try:
                        async with asyncio.timeout(self.resend_period):
                            await self._acked.wait()
                    except TimeoutError:
                        continue
        except TimeoutError:
            raise HandoverTimeout(
                f"manager {self.manager} did not acknowledge the handover in {self.timeout} s"
            ) from None
        log.info("handover to %s acknowledged; base station done", self.manager)

    def on_ack(self, key: str, message: Message) -> None:
        if isinstance(message, HandoverAck):
            self._acked.set()
