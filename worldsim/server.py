"""The world-sim process: owns the simulated clock and publishes it.

The runtime foundation serves a trivial world: sim time advances at ``speed`` × wall
time and is published on ``world/clock`` every ``publish_period``.  It watches the
team's liveliness tokens and logs agents appearing and vanishing; nothing about an agent
coming or going can stop it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field

from agents.runtime import Runtime
from protocol.messages import Clock

log = logging.getLogger("fcoord.world")


@dataclass(slots=True)
class ClockWorld:
    speed: float = 1.0  # sim seconds per wall second
    publish_period: float = 0.1  # wall seconds
    live: set[str] = field(default_factory=set)

    async def run(self, rt: Runtime) -> None:
        if self.speed <= 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        rt.watch_liveliness(rt.keys.all_alive, self.on_token)
        start = time.monotonic()
        while True:
            rt.sim_time = (time.monotonic() - start) * self.speed
            rt.publish(rt.keys.clock, Clock(sender="world", sim_time=rt.sim_time, speed=self.speed))
            await asyncio.sleep(self.publish_period)

    def on_token(self, key: str, present: bool) -> None:
        robot = key.split("/")[2]
        if present and robot not in self.live:
            self.live.add(robot)
            log.info("agent %s appeared (%d live)", robot, len(self.live))
        elif not present and robot in self.live:
            self.live.discard(robot)
            log.info("agent %s vanished (%d live)", robot, len(self.live))
