"""A Zenoh router as a Python session in router mode (no zenohd binary is needed).

``python -m deploy.router --listen tcp/127.0.0.1:7447 [--connect tcp/OTHER:7447]`` runs
until SIGTERM/SIGINT.  Routers on several hosts connect to each other with ``--connect``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path

import zenoh

from protocol.runtime.session import SHARED_MEMORY, no_scouting_wait, zenoh_config


def router_config(
    path: Path, listen: tuple[str, ...] = (), connect: tuple[str, ...] = (),
    lease_ms: int | None = None,
) -> zenoh.Config:  # fmt: skip
    """A router config from ``path`` (users, access control), with ``listen`` replacing
    its endpoints when given."""
    conf = zenoh.Config.from_file(str(path))
    conf.insert_json5("transport/shared_memory/enabled", SHARED_MEMORY)  # see there
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    else:
        no_scouting_wait(conf)
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    return conf


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.router", description=__doc__)
    parser.add_argument("--listen", action="append", default=[], help="endpoint, repeatable")
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="a router config with users and access control "
                        "(RUN/secrets/router/zenoh.json5, deploy.secrets); --listen adds to it")
    parser.add_argument(
        "--connect", action="append", default=[], help="another router's endpoint, repeatable"
    )
    parser.add_argument(
        "--lease-ms", type=int, default=None, metavar="MS",
        help="lease of this router's links (Zenoh's default 10 s if not given): a router "
        "linked to another notices a cut link after about this long",
    )
    parser.add_argument("--exit-with-parent", type=int, metavar="PID", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.listen and args.config is None:
        parser.error("give --listen ENDPOINT (or --config FILE)")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    zenoh.init_log_from_env_or("warn")
    if args.config is not None:
        conf = router_config(args.config, tuple(args.listen), tuple(args.connect), args.lease_ms)
    else:
        conf = zenoh_config("router", connect=tuple(args.connect), listen=tuple(args.listen),
                            lease_ms=args.lease_ms)
    session = zenoh.open(conf)
    try:
        print(f"router listening on {', '.join(args.listen) or args.config}", flush=True)
        # A launcher killed outright (SIGKILL) cannot stop its router: with
        # --exit-with-parent the router notices its parent has gone and stops itself.
        while not stop.wait(0.5):
            if args.exit_with_parent is not None and os.getppid() != args.exit_with_parent:
                print(f"parent {args.exit_with_parent} is gone; stopping", flush=True)
                break
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
