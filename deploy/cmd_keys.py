"""``fcoord keys [TEAM] --out DIR``: a team's per-run credentials and router access control
(deploy.secrets), for a deployment started by hand (the README's multi-machine one)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.coordination.team import TeamConfigError, default_team_path, load_team
from deploy.argtypes import CliError
from deploy.secrets import agent_names, make_secrets


def register(sub: Any, bench_sub: Any) -> None:
    del bench_sub
    p = sub.add_parser(
        "keys",
        help="per-robot credentials and a router config with access control",
        description="Write DIR/router/zenoh.json5 (the router's config: listen endpoint, "
        "users, access control), DIR/router/users.txt and DIR/<name>/zenoh.json5 (a "
        "complete client config per robot, for world, base and operator too). Start the "
        "router with `python -m deploy.router --config DIR/router/zenoh.json5` and each "
        "agent with `fcoord agent --robot NAME --zenoh-config DIR/NAME/zenoh.json5 …`.",
    )
    p.add_argument("team", nargs="?", type=Path, help="team file (default: the embedded one)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--team-id", default="default")
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447",
                   help="the router's endpoint, as agents reach it (default "
                   "tcp/127.0.0.1:7447)")  # fmt: skip
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="where the router listens (default: --endpoint); repeatable")
    p.set_defaults(func=cmd_keys)


def cmd_keys(args: argparse.Namespace) -> int:
    try:
        team = load_team(args.team or default_team_path())
    except TeamConfigError as exc:
        raise CliError(str(exc)) from exc
    s = make_secrets(team, args.team_id, args.out, args.endpoint, args.listen)
    names = agent_names(team)
    print(f"wrote credentials for {len(names)} agents ({', '.join(names)}) and "
          f"{s.router} (access control for team {args.team_id!r})")  # fmt: skip
    return 0
