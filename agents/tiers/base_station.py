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
    standby_grace: float = 10.0  # ... and then for the standbys' (one may be dead)
    task: GroupTask | None = None
    manager: str = ""
    standbys: tuple[str, ...] = ()
    _acked: asyncio.Event = field(default_factory=asyncio.Event)
    _acks: set[str] = field(default_factory=set)

    async def run(self, rt: Runtime) -> None:
        from agents.coordination.team import parse_team, standby_candidates

        team = parse_team(self.team_toml, source=self.team_source)
        self.manager = select_manager(team)
        # The paper's level A identifies "manager robot(s)": the handover goes to the manager
        # and to every robot that may stand by for it, so each holds the group task.
        self.standbys = tuple(s for s in standby_candidates(team) if s != self.manager)
        log.info("manager by capability: %s (standing by: %s)", self.manager,
                 ", ".join(self.standbys) or "none")  # fmt: skip
        for name in (self.manager, *self.standbys):
            rt.subscribe(rt.keys.ack(name), self.on_ack, (HandoverAck,))
        seq = 0
        manager_acked_at: float | None = None
        loop = asyncio.get_running_loop()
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
                        pass
                    if self.manager in self._acks:
                        manager_acked_at = manager_acked_at or loop.time()
                        missing = set(self.standbys) - self._acks
                        if not missing:
                            break
                        if loop.time() - manager_acked_at > self.standby_grace:
                            log.warning("no handover acknowledgement from %s",
                                        ", ".join(sorted(missing)))  # fmt: skip
                            break
                    self._acked.clear()
        except TimeoutError:
            raise HandoverTimeout(
                f"manager {self.manager} did not acknowledge the handover in {self.timeout} s"
            ) from None
        log.info("handover to %s acknowledged; base station done", self.manager)

    def on_ack(self, key: str, message: Message) -> None:
        if isinstance(message, HandoverAck):
            self._acks.add(message.sender)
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
    task_scores: str = "absolute",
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
        task_scores=task_scores,  # type: ignore[arg-type]
    )
