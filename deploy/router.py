"""A Zenoh router as a Python session in router mode (no zenohd binary is needed).

``python -m deploy.router --listen tcp/127.0.0.1:7447 [--connect tcp/OTHER:7447]`` runs
until SIGTERM/SIGINT.  Routers on several hosts connect to each other with ``--connect``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from protocol.runtime.session import zenoh_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.router", description=__doc__)
    parser.add_argument("--listen", action="append", required=True, help="endpoint, repeatable")
    parser.add_argument(
        "--connect", action="append", default=[], help="another router's endpoint, repeatable"
    )
    parser.add_argument(
        "--lease-ms", type=int, default=None, metavar="MS",
        help="lease of this router's links (Zenoh's default 10 s if not given): a router "
        "linked to another notices a cut link after about this long",
    )
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    zenoh.init_log_from_env_or("warn")
    session = zenoh.open(
        zenoh_config("router", connect=tuple(args.connect), listen=tuple(args.listen),
                     lease_ms=args.lease_ms)
    )
    try:
        print(f"router listening on {', '.join(args.listen)}", flush=True)
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
