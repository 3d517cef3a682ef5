"""Zenoh's round trip on this machine, measured as a release travels: from this process
through a router process to an echoing process and back (three processes, TCP on
127.0.0.1), the floor under every superstep of a team hosted as processes.

``measure(n)`` starts the router (``python -m deploy.router``) and the echo
(``python -m deploy.roundtrip echo --connect ENDPOINT``), sends ``n`` 64-byte puts one at
a time after a warm-up, each waiting for its echo, and returns the median and p90 in
milliseconds.  Both children stop when this process does (the router with
``--exit-with-parent``, the echo when its standard input closes).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

import zenoh

from deploy.launcher import free_port, port_open
from protocol.runtime.session import zenoh_config

PING = "fcoord/roundtrip/ping"
PONG = "fcoord/roundtrip/pong"
PAYLOAD = bytes(64)


class RoundTripError(RuntimeError):
    """The router or the echo did not come up."""


def measure(n: int = 500, warmup: int = 50, timeout_s: float = 10.0) -> dict[str, Any]:
    """Median and p90 round trip (ms) of ``n`` puts through a router to an echo and back."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(
        [sys.executable, "-m", "deploy.router", "--listen", endpoint,
         "--exit-with-parent", str(os.getpid())],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
    )
    echo: subprocess.Popen[bytes] | None = None
    try:
        deadline = time.monotonic() + timeout_s
        while not port_open(port):
            if router.poll() is not None or time.monotonic() > deadline:
                raise RoundTripError(f"the router did not start on {endpoint}")
            time.sleep(0.02)
        echo = subprocess.Popen(
            [sys.executable, "-m", "deploy.roundtrip", "echo", "--connect", endpoint],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        )
        assert echo.stdout is not None
        if echo.stdout.readline().strip() != b"ready":
            raise RoundTripError("the echo did not start")
        got = threading.Event()
        with zenoh.open(zenoh_config("client", connect=(endpoint,))) as session:
            session.declare_subscriber(PONG, lambda _s: got.set())
            pub = session.declare_publisher(PING)
            times: list[float] = []
            for i in range(warmup + n):
                got.clear()
                t0 = time.perf_counter()
                pub.put(PAYLOAD)
                if not got.wait(timeout_s):
                    raise RoundTripError(f"no echo within {timeout_s:g} s (put {i})")
                if i >= warmup:
                    times.append((time.perf_counter() - t0) * 1e3)
        times.sort()
        return {
            "via": "router",
            "round_trips": n,
            "median_ms": round(statistics.median(times), 4),
            "p90_ms": round(times[int(0.9 * (len(times) - 1))], 4),
        }
    finally:
        for p in (echo, router):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def _echo(connect: str) -> int:
    with zenoh.open(zenoh_config("client", connect=(connect,))) as session:
        pub = session.declare_publisher(PONG)
        session.declare_subscriber(PING, lambda s: pub.put(s.payload.to_bytes()))
        print("ready", flush=True)
        sys.stdin.read()  # until the measuring process is gone
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.roundtrip",
                                     description="Zenoh round trips through a router.")
    sub = parser.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("echo", help="answer every ping with a pong (until stdin closes)")
    e.add_argument("--connect", required=True)
    m = sub.add_parser("measure", help="print the round trip as JSON")
    m.add_argument("-n", type=int, default=500, help="round trips timed (default 500)")
    args = parser.parse_args(argv)
    if args.cmd == "echo":
        return _echo(args.connect)
    if args.n < 1:
        parser.error(f"-n must be >= 1, got {args.n}")
    try:
        print(json.dumps(measure(args.n)))
    except RoundTripError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
