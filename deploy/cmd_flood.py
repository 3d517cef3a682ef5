"""``fcoord bench flood``: a running team's robot mail key and the world's control key each
flooded with messages for a while; false complete failures, pulse delays and the memory
of the flooded agents measured (no agent may grow without bound: their inboxes are
bounded and drop the oldest, deploy.fuzz payloads are refused)."""

from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from deploy.argtypes import CliError, positive
from deploy.driver import RunError, RunOptions, run_sync
from deploy.fuzz import payloads, targets
from deploy.launcher import Deployment
from deploy.scenario import default_scenario
from protocol.runtime.session import zenoh_config


def register(sub: Any, bench_sub: Any) -> None:
    del sub
    b = bench_sub.add_parser(
        "flood",
        help="flood a robot's mail key and the world's control key; false CF, memory",
        description="Run the embedded scenario over real processes, paced, and for "
        "--seconds flood d1's mail key and the world's control key with --rate invalid "
        "messages per second each (from a publisher process of its own).  Prints one "
        "JSON object: messages sent, false complete failures, the flooded agents' memory "
        "(RSS) before, at the end and after, and whether the run still completed.",
    )
    b.add_argument("--rate", type=positive(float), default=10_000.0,
                   help="messages per second on each key (default 10000)")  # fmt: skip
    b.add_argument("--seconds", type=positive(float), default=10.0,
                   help="flood duration (default 10)")  # fmt: skip
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--json", action="store_true", help="print JSON (the default)")
    b.set_defaults(func=cmd_bench_flood)


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    except (OSError, ValueError):
        return None
    return None


def _flood(endpoint: str, keys_payloads: list[tuple[str, list[bytes]]], rate: float,
           seconds: float, sent: list[int]) -> None:  # fmt: skip
    """Publish, on a thread of its own: ``rate`` per second on each key, for ``seconds``."""
    session = zenoh.open(zenoh_config("client", (endpoint,)))
    pubs = [(session.declare_publisher(k), ps) for k, ps in keys_payloads]
    t0 = time.monotonic()
    i = 0
    try:
        while (now := time.monotonic() - t0) < seconds:
            due = int(now * rate)
            while i < due:
                for pub, ps in pubs:
                    pub.put(ps[i % len(ps)])
                    sent[0] += 1
                i += 1
            time.sleep(0.001)
    finally:
        session.close()  # type: ignore[no-untyped-call]


async def _measure(d: Deployment, args: argparse.Namespace, out: dict[str, Any]) -> None:
    await d.wait_event(lambda e: e.event == "devolved", within=60.0)
    await asyncio.sleep(2.0)
    flooded = ("d1", "world")
    pids = {n: d.children[n].pid for n in flooded}
    out["rss_before_mb"] = {n: rss_mb(p) for n, p in pids.items()}
    ts = {t.key: t for t in targets(d.keys, ())}
    team = d.options.team_id
    chosen = [d.keys.mail("d2", "d1"), d.keys.world_control]
    pay = {k: [p for t, _c, p in payloads([ts[k]], team, 400, args.seed, oversize_every=0)]
           for k in chosen}  # fmt: skip
    before = len(d.events)
    sent = [0]
    t0 = time.monotonic()
    th = threading.Thread(target=_flood, args=(d.endpoint, list(pay.items()), args.rate,
                                                args.seconds, sent), daemon=True)  # fmt: skip
    th.start()
    peak: dict[str, float] = {n: 0.0 for n in flooded}
    while th.is_alive():
        for n, p in pids.items():
            peak[n] = max(peak[n], rss_mb(p) or 0.0)
        await asyncio.sleep(0.25)
    out["flood_wall_s"] = round(time.monotonic() - t0, 2)
    out["sent"] = sent[0]
    out["rss_peak_mb"] = peak
    await asyncio.sleep(5.0)
    out["rss_after_mb"] = {n: rss_mb(p) for n, p in pids.items()}
    during = d.events[before:]
    out["false_cf"] = sum(1 for e in during if e.event == "complete_failure")
    out["suspects"] = sum(1 for e in during if e.event == "suspect")


def cmd_bench_flood(args: argparse.Namespace) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="fcoord-bench-flood-"))
    base = default_scenario()
    sc = base.model_copy(update={"failures": (),
                                 "run": base.run.model_copy(update={"speed": 4.0})})
    measured: dict[str, Any] = {}

    async def during(d: Deployment) -> None:
        await _measure(d, args, measured)

    try:
        r = run_sync(RunOptions(record=False, scenario=sc, out=tmp / "run", seed=args.seed,
                                hosting="processes", draw_map=False, during=during,
                                secure=False))  # (the flood must reach the agents)
    except RunError as exc:
        raise CliError(f"{exc} (run directory kept: {tmp})") from exc
    result = {"rate_per_key": args.rate, "seconds": args.seconds, "keys": 2, **measured,
              "achieved_rate_per_key": round(measured.get("sent", 0) / 2
                                             / max(measured.get("flood_wall_s", 1), 1e-9)),
              "outcome": r["outcome"]}  # fmt: skip
    shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(result))
    return 0 if measured.get("false_cf") == 0 else 1
