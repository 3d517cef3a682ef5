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

import numpy as np

from agents.coordination.team import select_manager
from protocol.bodies import GroupTask
from protocol.messages import Handover, HandoverAck, Message
from protocol.runtime.session import Runtime

log = logging.getLogger("fcoord.base")


class HandoverTimeout(RuntimeError):
    pass


@dataclass(slots=True)
class BaseStation:
    team_toml: str
    team_source: str = "team"
    resend_period: float = 0.2  # wall seconds
    timeout: float = 60.0  # wall seconds to wait for the manager's acknowledgement
    task: GroupTask | None = None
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
                            task=self.task,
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


def group_task(
    *,
    rows: int,
    cols: int,
    cell_size: float,
    start: tuple[float, float],
    bog: np.ndarray | None,
    tr_feedback: bool,
    task_score_feedback: bool,
    period_s: float,
    tes_threshold: float | None = None,
    otes_threshold: float | None = None,
    policy: str = "paper",
) -> GroupTask:
    """The group task of level A: the area, prior terrain knowledge (bog) and the switches."""
    bits = b"" if bog is None else np.packbits(np.asarray(bog, dtype=np.bool_).ravel()).tobytes()
    return GroupTask(
        rows=rows,
        cols=cols,
        cell_size=cell_size,
        start_x=start[0],
        start_y=start[1],
        bog_bits=bits,
        tr_feedback=tr_feedback,
        task_score_feedback=task_score_feedback,
        period_s=period_s,
        tes_threshold=tes_threshold,
        otes_threshold=otes_threshold,
        policy=policy,  # type: ignore[arg-type]
    )
