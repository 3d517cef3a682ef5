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

RX_THREADS = 8
"""Receiving threads of a router's Zenoh runtime (Zenoh's default is 2); see
:func:`receiving_threads`."""


def receiving_threads(threads: int) -> str | None:
    """Give this process's Zenoh runtime ``threads`` receiving threads; call it before the
    first session opens.  Returns the ``ZENOH_RUNTIME`` it set, or ``None`` when the user's
    own ``ZENOH_RUNTIME`` is left as it is.

    Why: Zenoh sets SO_LINGER to 10 s on every TCP link (``TCP_LINGER_TIMEOUT``, fixed at
    its build), and drops an expired link on the receiving thread that ran it.  When the
    peer has gone silent with data still unsent to it (a cut cable, a dead host, a stopped
    process whose window is full), that ``close()`` blocks the thread for up to 10 s.  With
    Zenoh's 2 receiving threads, two links expiring within 10 s of each other stopped every
    link of the router, the healthy ones too: in a chaos run two hosts cut 1.2 s apart left
    the whole team on host a without each other's pulses for 8.8 s, every robot was failed
    and readmitted, and the run's result changed from one rerun to the next (a thread dump
    showed both threads in ``close``; upstream eclipse-zenoh/zenoh#2718 and #1101, open).
    With ``threads`` threads it takes that many silent links at once.  Idle threads cost
    nothing measurable (``fcoord bench team``, docs/results/kernels.md)."""
    if "ZENOH_RUNTIME" in os.environ:
        return None
    os.environ["ZENOH_RUNTIME"] = f"(rx: (worker_threads: {int(threads)}))"
    return os.environ["ZENOH_RUNTIME"]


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
    parser.add_argument(
        "--rx-threads", type=int, default=RX_THREADS, metavar="N",
        help=f"receiving threads (default {RX_THREADS}; Zenoh's own default is 2): each link "
        "whose peer went silent blocks one for up to 10 s as Zenoh closes it, and with all "
        "of them blocked the router forwards nothing. A ZENOH_RUNTIME in the environment "
        "wins over this",
    )
    parser.add_argument("--exit-with-parent", type=int, metavar="PID", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.listen and args.config is None:
        parser.error("give --listen ENDPOINT (or --config FILE)")
    if args.rx_threads < 1:
        parser.error(f"--rx-threads must be at least 1, got {args.rx_threads}")
    receiving_threads(args.rx_threads)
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
