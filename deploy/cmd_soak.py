"""``fcoord bench soak`` and ``fcoord bench reliability``.

soak: many agents pulsing at 10 Hz for a long while, nothing injected: no robot may be
declared failed, and their memory must stay flat.  reliability: the short version of every
fault measurement in one JSON object (chaos with kills, hangs and link cuts; fuzz; flood;
soak; router restart and a router outage shorter than the miss window), for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import signal
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from deploy.argtypes import CliError, positive
from deploy.cmd_flood import rss_mb
from deploy.cmd_runtime import _bench_team, _options
from deploy.experiments.stats import percentile
from deploy.launcher import DeployError, Deployment
from deploy.operator import OperatorError


def register(sub: Any, bench_sub: Any) -> None:
    del sub
    s = bench_sub.add_parser(
        "soak",
        help="many agents pulsing for a long while: false CF and memory",
        description="Deploy one grandmother and --agents - 1 daughters (one process each, or "
        "--hosting tasks in this process), pulses every --pulse-period, for --minutes; "
        "print one JSON object: complete failures declared (all false: nothing is "
        "injected), suspects, and the agents' memory (RSS) at the start and the end.",
    )
    s.add_argument("--agents", type=positive(int), default=50)
    s.add_argument("--minutes", type=positive(float), default=10.0)
    s.add_argument("--hosting", choices=("processes", "tasks"), default="processes")
    s.add_argument("--pulse-period", type=positive(float), default=0.1)
    s.add_argument("--json", action="store_true", help="print JSON (the default)")
    s.set_defaults(func=cmd_bench_soak)
    r = bench_sub.add_parser(
        "reliability",
        help="the short version of every fault measurement, one JSON object",
        description="Run, in turn: fcoord chaos (--chaos-runs runs, each with a kill, a "
        "hang and — with root and `ip` — two link cuts), bench fuzz (--fuzz payloads), "
        "bench flood (--flood-seconds), bench soak (--soak-agents for --soak-minutes), a "
        "router SIGKILL (restarted by the launcher) and a router SIGSTOP shorter than the "
        "miss window; print one JSON object with the figures the README's reliability "
        "table quotes.  Takes several minutes; the options make the long versions.",
    )
    r.add_argument("--chaos-runs", type=positive(int), default=3)
    r.add_argument("--fuzz", type=positive(int), default=10_000)
    r.add_argument("--flood-seconds", type=positive(float), default=10.0)
    r.add_argument("--soak-agents", type=positive(int), default=50)
    r.add_argument("--soak-minutes", type=positive(float), default=1.0)
    r.add_argument("--json", action="store_true", help="print JSON (the default)")
    r.set_defaults(func=cmd_bench_reliability)


async def _soak(n: int, minutes: float, hosting: str, pulse: float) -> dict[str, Any]:
    tmp = tempfile.mkdtemp(prefix="fcoord-soak-")
    try:
        r = await _soak_in(Path(tmp), n, minutes, hosting, pulse)
    except DeployError as exc:  # keep the logs it points to
        raise CliError(f"{exc} (run directory kept: {tmp})") from None
    shutil.rmtree(tmp, ignore_errors=True)
    return r


async def _soak_in(run: Path, n: int, minutes: float, hosting: str,
                   pulse: float) -> dict[str, Any]:  # fmt: skip
    team = run / "soak_team.toml"
    team.write_text(_bench_team(n - 1), encoding="utf-8")
    ns = argparse.Namespace(pulse_period=pulse)
    opts = _options(ns, run, team)
    opts = replace(opts, hosting=hosting, ready_timeout=300.0)
    async with Deployment(opts) as d:
        pids = sorted({c.pid for c in d.children.values()})
        start = {p: rss_mb(p) or 0.0 for p in pids}
        t0 = time.monotonic()
        before = len(d.events)
        samples: list[float] = []
        while time.monotonic() - t0 < minutes * 60:
            await asyncio.sleep(min(5.0, minutes * 60))
            samples.append(sum(rss_mb(p) or 0.0 for p in pids))
        end = {p: rss_mb(p) or 0.0 for p in pids}
        during = d.events[before:]
        cf = [e.robot for e in during if e.event == "complete_failure"]
        suspects = sum(1 for e in during if e.event == "suspect")
    growth = [end[p] - start[p] for p in pids if start[p]]
    return {
        "soak_agents": n, "soak_minutes": minutes, "hosting": hosting,
        "pulse_period_s": pulse, "soak_false_cf": len(cf), "false_cf_robots": sorted(set(cf)),
        "suspects": suspects,
        "rss_total_start_mb": round(sum(start.values()), 1),
        "rss_total_end_mb": round(sum(end.values()), 1),
        "rss_growth_mb_max": round(max(growth, default=0.0), 1),
        "rss_total_samples_mb": [round(x, 1) for x in samples],
    }  # fmt: skip


def cmd_bench_soak(args: argparse.Namespace) -> int:
    r = asyncio.run(_soak(args.agents, args.minutes, args.hosting, args.pulse_period))
    print(json.dumps(r))
    return 0 if r["soak_false_cf"] == 0 else 1


async def _router_faults() -> dict[str, Any]:
    """A router SIGKILL (the launcher restarts it) and a 0.15 s SIGSTOP (shorter than the
    0.3 s miss window: nobody may be declared failed)."""
    with tempfile.TemporaryDirectory(prefix="fcoord-router-") as tmp:
        run = Path(tmp)
        async with Deployment(_options(argparse.Namespace(), run, None)) as d:
            await asyncio.sleep(2.0)
            n0 = len(d.events)
            d.signal("router", signal.SIGSTOP)
            await asyncio.sleep(0.15)
            d.signal("router", signal.SIGCONT)
            await asyncio.sleep(3.0)
            outage_cf = sum(1 for e in d.events[n0:] if e.event == "complete_failure")
            t0 = time.monotonic()
            first = d.children["router"].pid
            d.signal("router", signal.SIGKILL)
            while d.children["router"].pid == first and time.monotonic() - t0 < 10:  # noqa: ASYNC110 (the supervisor task swaps the child)
                await asyncio.sleep(0.02)
            restart_ms = (time.monotonic() - t0) * 1000
            rejoin_ms: float | None = None
            while time.monotonic() - t0 < 20:  # every robot alive as the manager sees it
                await asyncio.sleep(0.1)
                try:
                    table = await d.health(within=0.5)
                except OperatorError:  # no manager answers yet: keep asking
                    continue
                if all(e.health == "alive" for e in table.entries):
                    rejoin_ms = (time.monotonic() - t0) * 1000
                    break
    return {"router_outage_s": 0.15, "router_outage_false_cf": outage_cf,
            "router_restart_ms": round(restart_ms, 1),
            "router_kill_all_back_ms": round(rejoin_ms, 1) if rejoin_ms else None}  # fmt: skip


def _cli_json(argv: list[str]) -> dict[str, Any]:
    import contextlib
    import io

    from deploy.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(argv)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.startswith("{")]
    if not lines:
        raise CliError(f"fcoord {' '.join(argv)} printed no JSON: {buf.getvalue()[-300:]}")
    out: dict[str, Any] = json.loads(lines[-1])
    return out


def cmd_bench_reliability(args: argparse.Namespace) -> int:
    from deploy.netns import unavailable

    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fcoord-reliability-") as tmp:
        cuts = "2" if unavailable() is None else "0"
        from deploy.cli import main

        main(["chaos", "--runs", str(args.chaos_runs), "--kills", "1", "--hangs", "1",
              "--cuts", cuts, "--window", "20", "200", "--hold", "20", "--quiet",
              "--out", f"{tmp}/chaos"])  # fmt: skip
        rows = _chaos_rows(Path(tmp) / "chaos")
    detect = [x for r in rows for x in r.get("detect_ms") or []]
    takeover = [x for r in rows for x in r.get("takeover_ms") or []]
    cut = [x for r in rows for x in r.get("partition_cf_ms") or []]
    rejoin = [x for r in rows for x in r.get("rejoin_ms") or []]
    fuzz = _cli_json(["bench", "fuzz", "--payloads", str(args.fuzz), "--rate", "2000"])
    flood = _cli_json(["bench", "flood", "--seconds", str(args.flood_seconds)])
    soak = asyncio.run(_soak(args.soak_agents, args.soak_minutes, "processes", 0.1))
    router = asyncio.run(_router_faults())

    def p95(xs: list[float]) -> float | None:
        return round(percentile(xs, 0.95), 1) if xs else None

    result = {
        "chaos_runs": len(rows),
        "chaos_completed": sum(1 for r in rows if r.get("outcome") == "complete"),
        "chaos_held": sum(1 for r in rows if r.get("ok")),
        # (cells lost where a manager was left: with none left nobody holds the map)
        "acked_cells_lost": sum(r.get("acked_cells_lost") or 0 for r in rows
                                if r.get("outcome") != "no_manager"),
        "chaos_outcomes": sorted(str(r.get("outcome")) for r in rows),
        "chaos_failed_why": [str(r.get("why")) for r in rows if not r.get("ok")],
        "false_cf": sum(r.get("false_cf") or 0 for r in rows),
        "kill_to_cf_ms_p95": p95(detect),
        "takeover_ms_p95": p95(takeover),
        "partition_cf_ms_p95": p95(cut),
        "rejoin_ms_p95": p95(rejoin),
        "split_brain": sum(r.get("split_brain") or 0 for r in rows),
        "cuts_per_run": int(cuts),
        "fuzzed": fuzz.get("fuzzed"),
        "fuzz_crashes": fuzz.get("fuzz_crashes"),
        "fuzz_rejections_mismatched": len(fuzz.get("mismatched") or {}),
        "fuzz_same_results": fuzz.get("same_results_as_clean"),
        "flood_rate_per_key": flood.get("achieved_rate_per_key"),
        "flood_false_cf": flood.get("false_cf"),
        "flood_rss_peak_mb": flood.get("rss_peak_mb"),
        "soak_agents": soak["soak_agents"],
        "soak_minutes": soak["soak_minutes"],
        "soak_false_cf": soak["soak_false_cf"],
        "soak_rss_growth_mb_max": soak["rss_growth_mb_max"],
        **router,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    print(json.dumps(result))
    return 0


def _chaos_rows(out: Path) -> list[dict[str, Any]]:
    """``chaos.csv`` back as the rows :func:`deploy.chaos.judge` made (lists and flags)."""
    import csv

    def value(v: str) -> Any:
        if v in ("True", "False"):
            return v == "True"
        try:
            return json.loads(v)
        except (TypeError, ValueError):
            return v

    with (out / "chaos.csv").open(encoding="utf-8", newline="") as f:
        return [{k: value(v) for k, v in r.items()} for r in csv.DictReader(f)]
