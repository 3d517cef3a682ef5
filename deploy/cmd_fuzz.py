"""``fcoord bench fuzz``: garbage on every kind of key a running team listens to, then the
counters every agent wrote compared with what was sent, and the run compared with the same
run without garbage (deploy.fuzz)."""

from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import tempfile
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from agents.coordination.team import managing_robots
from deploy.argtypes import CliError, positive
from deploy.driver import RunError, RunOptions, run_sync
from deploy.fuzz import Target, expected, payloads, targets
from deploy.launcher import Deployment
from deploy.scenario import Scenario, default_scenario
from protocol.codec import decode
from protocol.errors import RemoteProtocolError
from protocol.runtime.session import zenoh_config

BLOCK = zenoh.CongestionControl.BLOCK  # every payload leaves (DROP lost ~6 % at 5 000/s)


def register(sub: Any, bench_sub: Any) -> None:
    del sub
    b = bench_sub.add_parser(
        "fuzz",
        help="invalid payloads on every kind of key a running team listens to",
        description="Run the embedded scenario twice over real processes: once clean, once "
        "with --payloads invalid payloads (random bytes, cut-short messages, wrong types, "
        "another schema or team, the wrong kind, a forged sender, oversize, replayed pulses "
        "and mail) on a robot's mail, the world's control key, a robot's commands, a "
        "robot's pulse and a robot's observations.  Prints one JSON object: payloads sent, "
        "agents that crashed, whether the run hung, rejections counted against expected "
        "per agent, and whether the results equal the clean run's.",
    )
    b.add_argument("--payloads", type=positive(int), default=100_000,
                   help="invalid payloads (default 100000)")  # fmt: skip
    b.add_argument("--rate", type=positive(float), default=5000.0,
                   help="payloads per wall second (default 5000)")  # fmt: skip
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--json", action="store_true", help="print JSON (the default)")
    b.set_defaults(func=cmd_bench_fuzz)


@dataclass(slots=True)
class FuzzReport:
    sent: list[tuple[Target, str]] = field(default_factory=list)
    classes: Counter[str] = field(default_factory=Counter)
    wall_s: float = 0.0


def fuzz_during(
    n: int, seed: int, rate: float, report: FuzzReport, replays: int = 20,
    oversize_every: int = 500,
) -> Callable[[Deployment], Awaitable[None]]:  # fmt: skip
    """A ``RunOptions.during`` hook: once the team is up, send ``n`` payloads at ``rate``
    per second (and replay ``replays`` captured pulses), then let the run go on
    to its own end."""

    async def during(d: Deployment) -> None:
        await d.wait_event(lambda e: e.event == "devolved", within=60.0)
        team = d.options.team_id
        ts = targets(d.keys, managing_robots(d.team))
        session = await asyncio.to_thread(zenoh.open, zenoh_config("client", (d.endpoint,)))
        captured: list[tuple[Target, bytes]] = []
        by_key = {t.key: t for t in ts}
        pulse_t = by_key[d.keys.pulse("d4")]
        subs = [
            session.declare_subscriber(d.keys.pulse("d4"), lambda s: captured.append(
                (pulse_t, bytes(s.payload.to_bytes())))),
        ]  # fmt: skip
        t0 = time.monotonic()
        try:
            for i, (t, cls, data) in enumerate(payloads(ts, team, n, seed, oversize_every)):
                session.put(t.key, data, congestion_control=BLOCK)
                report.sent.append((t, cls))
                report.classes[cls] += 1
                ahead = (i + 1) / rate - (time.monotonic() - t0)
                if ahead > 0.005:
                    await asyncio.sleep(ahead)
            await asyncio.sleep(0.5)  # something to replay
            real = [c for c in captured if _valid(c[1], team, c[0].key)]  # not our garbage
            # (a replayed mail is byte for byte a republished one: dropped as a duplicate,
            # not counted as rejected — so only pulses are replayed here)
            pulses = [c for c in real if c[0] is pulse_t][:replays]
            for t, data in pulses:
                session.put(t.key, data, congestion_control=BLOCK)
                report.sent.append((t, "replay"))
                report.classes["replay"] += 1
        finally:  # (off the loop: closing waits for Zenoh's callback threads)
            def close() -> None:
                for s in subs:
                    s.undeclare()  # type: ignore[no-untyped-call]
                session.close()  # type: ignore[no-untyped-call]

            await asyncio.to_thread(close)
        report.wall_s = time.monotonic() - t0
        await asyncio.Event().wait()  # the run ends by itself (this task is then cancelled)

    return during


def _valid(data: bytes, team: str, key: str) -> bool:
    try:
        decode(data, team=team, key=key)
    except RemoteProtocolError:
        return False
    return True


def counted(run_dir: Path) -> dict[str, dict[str, Any]]:
    """What every agent counted as rejected (``RUN/history/<agent>.rejected.json``)."""
    out: dict[str, dict[str, Any]] = {}
    for p in sorted((run_dir / "history").glob("*.rejected.json")):
        doc = json.loads(p.read_text(encoding="utf-8"))
        out[str(doc["agent"])] = doc
    return out


def compare(report: FuzzReport, run_dir: Path) -> dict[str, Any]:
    """Rejections counted against expected, per agent."""
    want = expected(report.sent)
    got = counted(run_dir)
    agents = sorted(set(want) | set(got))

    def seen(a: str) -> tuple[int, int]:
        doc = got.get(a, {})
        return int(doc.get("total", 0)), int(doc.get("inbox_dropped", 0))

    # A payload an agent's full inbox dropped unread was never judged: it counts neither
    # way, so an agent matches when counted ≤ expected ≤ counted + dropped.
    wrong = {a: {"expected": want.get(a, 0), "counted": seen(a)[0],
                 "inbox_dropped": seen(a)[1]}
             for a in agents
             if not seen(a)[0] <= want.get(a, 0) <= sum(seen(a))}  # fmt: skip
    reasons: Counter[str] = Counter()
    for doc in got.values():
        reasons.update(doc.get("by_reason", {}))
    return {"expected_rejections": sum(want.values()),
            "counted_rejections": sum(d.get("total", 0) for d in got.values()),
            "agents_reporting": len(got), "mismatched": wrong,
            "by_reason": dict(sorted(reasons.items()))}  # fmt: skip


def truth_of(run_dir: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((run_dir / "truth.json").read_text(encoding="utf-8"))
    return {k: doc.get(k) for k in ("finished", "sim_time_s", "steps", "seen_m2")}


def fuzzed_run(
    scenario: Scenario, out: Path, seed: int, n: int, rate: float, *, wall_limit_s: float,
    oversize_every: int = 500,
) -> tuple[dict[str, Any], FuzzReport]:  # fmt: skip
    report = FuzzReport()
    # Insecure: the garbage must reach the agents (with access control the router drops
    # most of it first) — this measures the agents' own defences.
    r = run_sync(RunOptions(scenario=scenario, out=out, seed=seed, hosting="processes",
                            record=False,
                            draw_map=False, wall_limit_s=wall_limit_s, secure=False,
                            during=fuzz_during(n, seed, rate, report,
                                               oversize_every=oversize_every)))  # fmt: skip
    return r, report


def cmd_bench_fuzz(args: argparse.Namespace) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="fcoord-bench-fuzz-"))
    base = default_scenario()
    # Paced, so the run lasts while the garbage comes (and long enough for all of it).
    speed = max(1.0, min(8.0, 800.0 * args.rate / args.payloads))
    sc = base.model_copy(update={"run": base.run.model_copy(update={"speed": speed})})
    try:
        run_sync(RunOptions(scenario=base, out=tmp / "clean", seed=args.seed, record=False,
                            hosting="processes", draw_map=False, secure=False))  # fmt: skip
        r, report = fuzzed_run(sc, tmp / "fuzzed", args.seed, args.payloads, args.rate,
                               wall_limit_s=3600, oversize_every=5000)  # fmt: skip
    except RunError as exc:
        raise CliError(f"{exc} (run directories kept: {tmp})") from exc
    cmp = compare(report, tmp / "fuzzed")
    crashed = [n for n, c in sorted(_exits(tmp / "fuzzed").items()) if c]
    result = {
        "fuzzed": len(report.sent),
        "classes": dict(sorted(report.classes.items())),
        "send_wall_s": round(report.wall_s, 1),
        "fuzz_crashes": len(crashed),
        "crashed": crashed,
        "fuzz_hangs": 0 if r["outcome"] in ("complete", "stalled") else 1,
        **cmp,
        "same_results_as_clean": truth_of(tmp / "fuzzed") == truth_of(tmp / "clean"),
        "outcome": r["outcome"],
    }
    if not result["same_results_as_clean"]:  # say how, and keep both runs to look at
        result["clean"], result["with_garbage"] = truth_of(tmp / "clean"), truth_of(tmp / "fuzzed")
        result["kept"] = str(tmp)
    if "kept" not in result:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(result))
    ok = not crashed and not cmp["mismatched"] and result["same_results_as_clean"]
    return 0 if ok else 1


def _exits(run_dir: Path) -> dict[str, bool]:
    """Per agent log: did it end with a traceback (a crash)?"""
    out: dict[str, bool] = {}
    for p in sorted((run_dir / "logs").glob("*.log")):
        out[p.stem] = "Traceback (most recent call last)" in p.read_text(encoding="utf-8",
                                                                           errors="replace")
    return out
