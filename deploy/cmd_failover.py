"""``fcoord bench failover``: kill and hang the active manager of a running team, again and
again, and measure the takeovers; then check the recorded history (deploy.history)."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import shutil
import signal
import tempfile
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.coordination.team import default_team_path
from deploy.argtypes import CliError, positive
from deploy.driver import RunError, RunOptions, run_sync
from deploy.experiments.stats import percentile
from deploy.launcher import Deployment
from deploy.operator import takeover_from
from deploy.scenario import default_scenario
from deploy.toml_out import to_toml
from protocol.messages import Event


def register(sub: Any, bench_sub: Any) -> None:
    del sub
    b = bench_sub.add_parser(
        "failover",
        help="kill and hang the active manager K times each; takeover latency, losses",
        description="Run a team with 2K+1 grandmothers (one manager, the rest standing by "
        "in turn) over real processes; watch QUIET wall seconds for false takeovers, then "
        "SIGKILL the active manager K times and SIGSTOP it K times (each hung one is "
        "resumed once a standby has taken over, and must step down), and print one JSON "
        "object: takeover latencies (p50/p95), false takeovers, step-downs, and from the "
        "recorded history the acknowledged cells lost and the commands accepted from a "
        "stale epoch (both must be 0).",
    )
    b.add_argument("--kills", type=positive(int), default=5, help="kills, and hangs (default 5)")
    b.add_argument("--quiet", type=float, default=60.0, metavar="S",
                   help="wall seconds with no fault first, counting false takeovers "
                   "(default 60)")  # fmt: skip
    b.add_argument("--speed", type=positive(float), default=4.0,
                   help="sim seconds per wall second of the run (default 4)")  # fmt: skip
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--json", action="store_true", help="print JSON (the default)")
    b.add_argument("--keep", type=Path, metavar="DIR", help="keep the run directory here")
    b.set_defaults(func=cmd_bench_failover)


def bench_team(grandmothers: int) -> str:
    """The default team with ``grandmothers`` manager-capable grandmothers in all."""
    doc = tomllib.loads(default_team_path().read_text(encoding="utf-8"))
    robots = doc["robots"]
    gm = next(r for r in robots if r["name"] == "gm2")
    extra = []
    for i in range(3, grandmothers + 1):
        r = json.loads(json.dumps(gm))
        r["name"] = f"gm{i}"
        extra.append(r)
    doc["robots"] = [*robots[:2], *extra, *robots[2:]]
    return to_toml(doc, header=f"fcoord bench failover: {grandmothers} grandmothers")


def step_down_of(manager: str, epoch: int) -> Callable[[Event], bool]:
    """``manager`` stepped down from ``epoch`` (or a later one), not from an earlier turn."""
    return lambda e: e.event == "step_down" and e.robot == manager and e.term >= epoch


def _pct(values: list[float], q: float) -> float | None:
    return round(percentile(values, q), 1) if values else None


async def _faults(d: Deployment, n: int, quiet: float, out: dict[str, Any]) -> None:
    out.update(takeover_ms=[], hang_takeover_ms=[], step_downs=0, missed=[])
    await d.wait_event(lambda e: e.event == "devolved", within=120.0)  # the run is on
    await asyncio.sleep(quiet)
    out["false_takeovers"] = sum(1 for e in d.events if e.event == "takeover")
    for kind in ["kill"] * n + ["hang"] * n:
        manager, epoch = d.manager, d.term
        t0 = time.time()
        d.signal(manager, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)
        try:
            # A hung manager resumes, steps down and may stand by and manage again: only a
            # takeover of a newer epoch answers this fault (an older one gave -4.8 s).
            ev: Event = await d.wait_event(takeover_from(manager, epoch), within=10.0)
        except TimeoutError:
            out["missed"].append(f"{kind} {manager}: no takeover in 10 s")
            return
        ms = (ev.wall_time - t0) * 1000
        out["takeover_ms" if kind == "kill" else "hang_takeover_ms"].append(ms)
        if kind == "hang":
            d.signal(manager, signal.SIGCONT)
            try:
                await d.wait_event(step_down_of(manager, epoch), within=5.0)
                out["step_downs"] += 1
            except TimeoutError:
                out["missed"].append(f"hang {manager}: no step_down after SIGCONT")
        await asyncio.sleep(2.0)  # the new manager appoints and fills its next standby


def cmd_bench_failover(args: argparse.Namespace) -> int:
    n = args.kills
    tmp = Path(tempfile.mkdtemp(prefix="fcoord-bench-failover-"))
    team = tmp / "team.toml"
    team.write_text(bench_team(2 * n + 1), encoding="utf-8")
    sc = default_scenario()
    sc = sc.model_copy(
        update={
            "failures": (),
            "team": sc.team.model_copy(update={"file": str(team), "quantities": {}}),
            "run": sc.run.model_copy(update={"timeout_s": 100_000.0, "speed": args.speed}),
        }
    )
    measured: dict[str, Any] = {}

    async def during(d: Deployment) -> None:
        await _faults(d, n, args.quiet, measured)

    out = args.keep or tmp / "run"
    try:
        r = run_sync(RunOptions(scenario=sc, out=out, seed=args.seed, hosting="processes",
                                draw_map=False, during=during, record=False,
                                wall_limit_s=args.quiet + 60 * n + 300))  # fmt: skip
    except RunError as exc:
        raise CliError(f"{exc} (run directory kept: {out})") from exc
    h = r["history"]
    result = {
        "kills": len(measured.get("takeover_ms", [])),
        "hangs": len(measured.get("hang_takeover_ms", [])),
        "takeover_ms_p50": _pct(measured.get("takeover_ms", []), 0.5),
        "takeover_ms_p95": _pct(measured.get("takeover_ms", []), 0.95),
        "hang_takeover_ms_p50": _pct(measured.get("hang_takeover_ms", []), 0.5),
        "hang_takeover_ms_p95": _pct(measured.get("hang_takeover_ms", []), 0.95),
        "step_downs": measured.get("step_downs", 0),
        "false_takeovers": measured.get("false_takeovers"),
        "quiet_s": args.quiet,
        "acked_cells": h["acked_cells"],
        "acked_cells_lost": h["acked_cells_lost"],
        "split_brain": h["split_brain"],
        "fenced_mails": h["fenced_mails"],
        "epochs": len(h["epochs"]),
        "missed": measured.get("missed", []),
        "outcome": r["outcome"],
        "sim_s": r["timing"]["sim_s"],
        "goal_takeover_p95_ms": 1000,
        "goal_hang_takeover_p95_ms": round(0.1 * 3 * 1000 + 1000),
    }
    if args.keep is None:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v)
                      for k, v in result.items()}))  # fmt: skip
    return 0 if not result["missed"] else 1
