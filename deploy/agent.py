"""Compose one agent process from options: ``fcoord agent --robot NAME --team FILE …``,
or ``python -m deploy.agent …`` (what the launcher starts: it imports only this command).

``NAME`` is a robot of the team file (its tier picks the process shell: grandmothers
manage, mothers and daughters work), or ``base`` for the base station, or ``world`` for
the world simulator.  This is the one module that puts a shell from ``agents.tiers`` or
``worldsim.server`` together with its brain and its :class:`AgentConfig`; the launcher
hosting agents as tasks calls :func:`build` with :class:`AgentOptions` directly (no argv
round trip).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import random
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from agents.coordination.team import TeamConfig, TeamConfigError, load_team
from deploy import evloop
from deploy.argtypes import CliError, add_timing, cfg_pair, positive, share
from protocol.runtime.history import History
from protocol.runtime.session import AgentConfig, Role, serve
from protocol.runtime.stepping import mail_dropper
from protocol.signing import Signing

if TYPE_CHECKING:
    from protocol.bodies import GroupTask

# Roles are imported where they are built: a worker process need not import the world.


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
    scenario: Path | None = None  # the resolved scenario (RUN/scenario.json)
    out_dir: Path | None = None  # world: where ground truth goes
    zenoh_cfg: tuple[tuple[str, str], ...] = ()
    exit_with_parent: int | None = None
    log_level: str = "INFO"
    brain_thread: bool = True  # False: always step the brain on the event loop (tasks hosting)
    scan_cache: Path | None = None  # world: keep built scan tables here
    history: Path | None = None  # robots: append their history to DIR/<robot>.jsonl
    drop_mail: float = 0.0  # test hook: the share of mail this agent loses at sending
    seed: int = 0  # seeds the drop hook's generator (with the robot's name)
    rejections: Path | None = None  # write DIR/<agent>.rejected.json (counters) when leaving
    credentials: Path | None = None  # processes: pass RUN/secrets/<name>/zenoh.json5 on


def _signing(options: AgentOptions) -> Signing | None:
    if options.credentials is None:
        return None
    from deploy.secrets import load_signing

    return load_signing(options.credentials, options.robot)


def load_shells() -> None:
    """Import every process shell :func:`build` can make, and what they build with, now.

    :func:`build` imports a shell only when it makes one; the fork server
    (:mod:`deploy.preload`) calls this once so that a forked robot starts with its shell
    imported.  Only this module builds shells (the layering rule), so only it names them."""
    for name in ("agents.brains.manager", "agents.brains.worker", "agents.tiers.base_station",
                 "agents.tiers.grandmother", "agents.tiers.worker", "deploy.scenario",
                 "worldsim.files", "worldsim.server"):  # fmt: skip
        importlib.import_module(name)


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
        rejections_file=(options.rejections / f"{options.robot}.rejected.json"
                         if options.rejections is not None else None),
        signing=_signing(options),
    )
    role: Role
    if options.robot == "base":
        from agents.tiers.base_station import BaseStation

        role = BaseStation(
            options.team.read_text(encoding="utf-8"),
            team_source=str(options.team),
            task=_group_task(options.scenario) if options.scenario else None,
        )
        return AgentConfig(robot="base", tier="base", **common), role  # type: ignore[arg-type]
    if options.robot == "world":
        from worldsim.server import ClockWorld

        if options.scenario is not None:
            role = _stepped_world(options.scenario, team, options.out_dir, options.scan_cache)
        else:
            role = ClockWorld(speed=options.speed)
        return AgentConfig(robot="world", tier="world", **common), role  # type: ignore[arg-type]
    robots = {r.name: r for r in team.robots}
    if options.robot not in robots:
        raise ValueError(
            f"robot {options.robot!r} is not in {options.team} "
            f"(robots: {', '.join(sorted(robots))})"
        )
    tier = robots[options.robot].tier
    history = History(
        options.history / f"{options.robot}.jsonl" if options.history is not None else None
    )
    drop = mail_dropper(options.drop_mail, random.Random(f"{options.seed}/{options.robot}"))
    if tier == "grandmother":
        import agents.brains.manager
        from agents.tiers.grandmother import Manager

        role = Manager(
            events_path=options.events,
            pulse_period=options.pulse_period,
            miss_limit=options.miss_limit,
            brain_thread=options.brain_thread,
            drop=drop,
            history=history,
        )
    else:
        import agents.brains.worker  # noqa: F401 - import now, not inside the running loop
        from agents.tiers.worker import Worker

        role = Worker(
            tier=tier, team=team, brain_thread=options.brain_thread, drop=drop, history=history
        )
    return AgentConfig(robot=options.robot, tier=tier, **common), role  # type: ignore[arg-type]


def _group_task(path: Path) -> GroupTask:
    from agents.tiers.base_station import group_task
    from deploy.scenario import load_resolved
    from worldsim.files import load_world

    res = load_resolved(path)
    world = load_world(res.world_file)
    return group_task(
        rows=world.rows,
        cols=world.cols,
        cell_size=world.cell_size,
        start=world.start,
        bog=world.bog,
        tr_feedback=res.tr_feedback,
        task_score_feedback=res.task_score_feedback,
        period_s=res.period_s,
        tes_threshold=res.tes_threshold,
        otes_threshold=res.otes_threshold,
        policy=res.policy,
        task_scores=res.task_scores,
    )


def _stepped_world(
    path: Path, team: TeamConfig, out_dir: Path | None, scan_cache: Path | None = None
) -> Role:
    from deploy.scenario import load_resolved
    from worldsim.files import load_world
    from worldsim.server import SteppedWorld, body_spec

    res = load_resolved(path)
    world = load_world(res.world_file)
    bodies = [
        body_spec(r.name, r.speed, r.laser_range, r.drive, r.capabilities.act.base_size)
        for r in team.workers
    ]
    speed: float | str = res.speed
    from agents.coordination.team import managing_robots

    return SteppedWorld(
        managers=managing_robots(team),
        world=world,
        bodies=bodies,
        participants=[r.name for r in team.robots],
        speed=speed if speed == "max" else float(speed),  # type: ignore[arg-type]
        timeout_s=res.timeout_s,
        breakpoints=res.breakpoints,
        seed=res.seed,
        out_dir=out_dir,
        scan_cache=scan_cache,
    )


def run_agent(options: AgentOptions) -> int:
    configure_logging(options.robot, options.log_level)
    config, role = build(options)
    from agents.tiers.base_station import HandoverTimeout

    failed: list[BaseException] = []
    try:
        evloop.run(serve(config, role))
    except* HandoverTimeout as group:
        failed.extend(group.exceptions)
    if failed:
        logging.getLogger("fcoord").error("%s", failed[0])
        return 1
    return 0


# --- the command line ----------------------------------------------------------------------
def register_agent(p: argparse.ArgumentParser) -> None:
    """The ``agent`` command's arguments (``fcoord agent`` and ``python -m deploy.agent``)."""
    p.add_argument("--robot", required=True, metavar="NAME")
    p.add_argument("--team", required=True, type=Path, metavar="FILE", help="team file (TOML)")
    p.add_argument("--team-id", default="default",
                   help="key-space name of the team (default: default)")  # fmt: skip
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, repeatable "
                   "(default tcp/127.0.0.1:7447)")  # fmt: skip
    p.add_argument("--mode", choices=("client", "peer"), default="client")
    p.add_argument("--events", type=Path, metavar="FILE",
                   help="manager: append events here (JSON lines)")  # fmt: skip
    p.add_argument("--speed", type=positive(float), default=1.0,
                   help="world: sim seconds per wall second")  # fmt: skip
    p.add_argument("--cfg", type=cfg_pair, action="append", default=[], metavar="KEY:VALUE",
                   help="extra Zenoh config entry, e.g. transport/link/tx/lease:500")  # fmt: skip
    p.add_argument("--scenario", type=Path, metavar="FILE",
                   help="world/base: the resolved scenario (RUN/scenario.json written by "
                   "fcoord run)")  # fmt: skip
    p.add_argument("--out", type=Path, metavar="DIR", help="world: where ground truth goes")
    p.add_argument("--exit-with-parent", type=int, metavar="PID", help=argparse.SUPPRESS)
    p.add_argument("--log-level", default="INFO")
    p.add_argument("--scan-cache", type=Path, metavar="DIR",
                   help="world: load the world's line-scan table from DIR if it was built "
                   "before, else build it and keep it there (about 26 MB per 384x384 "
                   "world)")  # fmt: skip
    p.add_argument("--brain-inline", action="store_true",
                   help="step the robot's brain on the event loop always (what --hosting "
                   "tasks does: agents in one process share one GIL); by default the first "
                   "step, and any after one of 20 ms or more, runs in a worker thread so "
                   "that a long step does not hold up the pulses")  # fmt: skip
    p.add_argument("--history", type=Path, metavar="DIR",
                   help="robots: append acknowledgements, accepted manager epochs and fenced "
                   "mail to DIR/<robot>.jsonl (what a fault checker reads)")  # fmt: skip
    p.add_argument("--zenoh-config", type=Path, metavar="FILE",
                   help="this agent's client config with its credentials "
                   "(RUN/secrets/<name>/zenoh.json5, made by fcoord keys / deploy / run); "
                   "its endpoint is used unless --connect is given")  # fmt: skip
    p.add_argument("--rejections", type=Path, metavar="DIR",
                   help="when leaving, write what this agent rejected (by reason and by key) "
                   "to DIR/<agent>.rejected.json")  # fmt: skip
    p.add_argument("--drop-mail", type=share, default=0.0, metavar="P",
                   help="test hook: lose this share of the agent's mail at sending (the "
                   "superstep protocol recovers it)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of the --drop-mail draw")
    add_timing(p)
    p.set_defaults(func=cmd_agent)


def options_from_args(args: argparse.Namespace) -> AgentOptions:
    """The ``agent`` command's parsed arguments as :class:`AgentOptions`."""
    connect = tuple(args.connect or ())
    auth: tuple[tuple[str, str], ...] = ()
    if args.zenoh_config is not None:  # RUN/secrets/<name>/zenoh.json5 (deploy.secrets)
        from deploy.secrets import credentials

        endpoints, auth = credentials(args.zenoh_config)
        connect = connect or endpoints
    return AgentOptions(
        robot=args.robot,
        team=args.team,
        team_id=args.team_id,
        connect=connect or ("tcp/127.0.0.1:7447",),
        mode=args.mode,
        pulse_period=args.pulse_period,
        miss_limit=args.miss_limit,
        lease_ms=args.lease_ms,
        events=args.events,
        speed=args.speed,
        scenario=args.scenario,
        out_dir=args.out,
        zenoh_cfg=(*tuple(args.cfg), *auth),
        exit_with_parent=args.exit_with_parent,
        log_level=args.log_level,
        brain_thread=not args.brain_inline,
        scan_cache=args.scan_cache,
        history=args.history,
        rejections=args.rejections,
        credentials=args.zenoh_config,
        drop_mail=args.drop_mail,
        seed=args.seed,
    )




def cmd_agent(args: argparse.Namespace) -> int:
    try:
        return run_agent(options_from_args(args))
    except (TeamConfigError, ValueError) as exc:
        raise CliError(str(exc)) from exc


def main(argv: list[str] | None = None) -> int:
    """``python -m deploy.agent``: only this command's parser (start-up time matters when
    a launcher starts a dozen agents at once)."""
    parser = argparse.ArgumentParser(prog="python -m deploy.agent")
    register_agent(parser)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except CliError as exc:
        print(f"fcoord agent: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # Through the imported module, so that the classes are the ones the shells use.
    from deploy.agent import main as _main

    sys.exit(_main())
