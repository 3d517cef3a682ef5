"""Run one agent: ``fcoord agent --robot NAME --team FILE …`` or ``python -m agents …``.

``NAME`` is a robot of the team file (its tier picks the role: grandmothers manage,
mothers and daughters work), or ``base`` for the base station, or ``world`` for the
world simulator.
"""

from __future__ import annotations

import asyncio
import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from agents.base_station import BaseStation, HandoverTimeout
from agents.coordination.team import load_team
from agents.manager import Manager
from agents.runtime import AgentConfig, Role, serve
from agents.worker import Worker
from worldsim.server import ClockWorld


@dataclass(frozen=True, slots=True)
class AgentOptions:
    robot: str
    team: Path
    team_id: str = "default"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    mode: str = "client"
    pulse_period: float = 0.1
    miss_limit: int = 3
    lease_ms: int = 1000
    events: Path | None = None
    speed: float = 1.0
    zenoh_cfg: tuple[tuple[str, str], ...] = ()
    exit_with_parent: int | None = None
    log_level: str = "INFO"


def configure_logging(name: str, level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def build(options: AgentOptions) -> tuple[AgentConfig, Role]:
    """The agent's runtime config and role; ``ValueError`` naming what is wrong."""
    team = load_team(options.team)
    common = dict(
        team_id=options.team_id,
        mode=options.mode,
        connect=options.connect,
        pulse_period=options.pulse_period,
        lease_ms=options.lease_ms,
        zenoh_cfg=options.zenoh_cfg,
        exit_with_parent=options.exit_with_parent,
    )
    role: Role
    if options.robot == "base":
        role = BaseStation(options.team.read_text(encoding="utf-8"), team_source=str(options.team))
        return AgentConfig(robot="base", tier="base", **common), role  # type: ignore[arg-type]
    if options.robot == "world":
        return AgentConfig(robot="world", tier="world", **common), ClockWorld(  # type: ignore[arg-type]
            speed=options.speed
        )
    robots = {r.name: r for r in team.robots}
    if options.robot not in robots:
        raise ValueError(
            f"robot {options.robot!r} is not in {options.team} "
            f"(robots: {', '.join(sorted(robots))})"
        )
    tier = robots[options.robot].tier
    if tier == "grandmother":
        role = Manager(
            events_path=options.events,
            pulse_period=options.pulse_period,
            miss_limit=options.miss_limit,
        )
    else:
        role = Worker(tier=tier)
    return AgentConfig(robot=options.robot, tier=tier, **common), role  # type: ignore[arg-type]


def run_agent(options: AgentOptions) -> int:
    configure_logging(options.robot, options.log_level)
    config, role = build(options)
    failed: list[BaseException] = []
    try:
        asyncio.run(serve(config, role))
    except* HandoverTimeout as group:
        failed.extend(group.exceptions)
    if failed:
        logging.getLogger("fcoord").error("%s", failed[0])
        return 1
    return 0
