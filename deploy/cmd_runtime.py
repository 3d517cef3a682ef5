"""Runtime sub-commands: agent, deploy, status, inject, demo, bench detection."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from deploy.agent import register_agent
from deploy.argtypes import CliError, add_timing, positive
from deploy.experiments.stats import percentile
from deploy.launcher import DeployError, Deployment, DeployOptions, load_run, pid_alive
from deploy.operator import ask_health, complete_failure_of, gone_of, send
from deploy.toml_out import to_toml
from deploy.viz.flags import add_viz_flags
from protocol.messages import Command, Event, Fault, HealthTable, WorldControl


def register(sub: Any, bench_sub: Any) -> None:
    p = sub.add_parser(
        "agent",
        help="run one agent (a robot, 'base' or 'world')",
        description="Run one agent process. NAME is a robot of the team file, "
        "'base' (the base station) or 'world' (the world simulator). "
        "The same as python -m deploy.agent.",
    )
    register_agent(p)

    p = sub.add_parser(
        "deploy",
        help="start a whole team as local processes and stay in the foreground",
        description="Start the Zenoh router, the world simulator, every robot of the team "
        "and the base station as separate processes on 127.0.0.1; stop them all on "
        "Ctrl-C or SIGTERM.  Records what the team publishes to RUN/run.mcap (unless "
        "--no-record) and serves it live to Foxglove with --foxglove.",
    )
    p.add_argument(
        "team", nargs="?", type=Path, help="team file (default: the embedded default team)"
    )
    p.add_argument(
        "--run-dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="where agents.json, logs/ and events.jsonl go",
    )
    p.add_argument("--team-id", default="default")
    p.add_argument("--port", type=int, help="router port on 127.0.0.1 (default: a free one)")
    p.add_argument(
        "--speed", type=positive(float), default=1.0, help="sim seconds per wall second"
    )
    p.add_argument("--duration", type=positive(float), help="stop after this many wall seconds")
    add_timing(p)
    p.add_argument("--insecure", action="store_true",
                   help="no per-run credentials and router access control (by default the "
                   "run directory gets RUN/secrets/: every agent authenticates and may "
                   "publish only under its own keys)")
    add_viz_flags(p)
    p.set_defaults(func=cmd_deploy)

    p = sub.add_parser(
        "status", help="list a deployment's agents and their health as the manager sees it"
    )
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("inject", help="inject a fault into a running deployment")
    isub = p.add_subparsers(dest="fault", metavar="FAULT", required=True)
    for name, what in (
        ("kill", "SIGKILL: complete failure"),
        ("hang", "SIGSTOP: the process freezes"),
        ("resume", "SIGCONT: a hung process goes on"),
    ):
        q = isub.add_parser(name, help=what)
        q.add_argument("robot", metavar="ROBOT")
        q.add_argument("--run-dir", type=Path, required=True, metavar="DIR")
        q.set_defaults(func=cmd_inject)
    q = isub.add_parser("stall", help="block the agent's event loop (pulses stop, token stays)")
    q.add_argument("robot", metavar="ROBOT")
    q.add_argument("--run-dir", type=Path, required=True, metavar="DIR")
    q.add_argument("--seconds", type=positive(float), default=2.0)
    q.set_defaults(func=cmd_inject)
    for name, what in (
        ("degrade", "poor performance: the world scales the robot's speed by --factor"),
        ("sensor-fault", "partial failure: the robot's line scanner returns nothing"),
        ("drive-fault", "partial failure: the robot's drive stalls"),
        ("clear", "heal every world-side fault of the robot"),
    ):
        q = isub.add_parser(name, help=what)
        q.add_argument("robot", metavar="ROBOT")
        q.add_argument("--run-dir", type=Path, required=True, metavar="DIR")
        if name == "degrade":
            q.add_argument("--factor", type=float, required=True, help="0 < F <= 1")
        q.set_defaults(func=cmd_inject)

    b = bench_sub.add_parser("detection", help="kill→CF and hang→CF latency over real processes")
    b.add_argument(
        "--kills", type=positive(int), default=5, help="workers to kill and to hang, each"
    )
    b.add_argument(
        "--json", action="store_true", help="print JSON (the default; kept for symmetry)"
    )
    add_timing(b)
    b.set_defaults(func=cmd_bench_detection)


# --- deploy ----------------------------------------------------------------------------------
def _print_event(ev: Event) -> None:
    cause = f" ({ev.cause})" if ev.cause else ""
    print(f"[sim {ev.sim_time:8.2f} s] {ev.robot}: {ev.event}{cause}", flush=True)


def _options(args: argparse.Namespace, run_dir: Path, team: Path | None) -> DeployOptions:
    return DeployOptions(
        run_dir=run_dir,
        team_path=team,
        team_id=getattr(args, "team_id", "default"),
        port=getattr(args, "port", None),
        pulse_period=getattr(args, "pulse_period", 0.1),
        miss_limit=getattr(args, "miss_limit", 3),
        lease_ms=getattr(args, "lease_ms", 1000),
        speed=getattr(args, "speed", 1.0),
        secure=not getattr(args, "insecure", False),
    )


async def _deploy_foreground(
    options: DeployOptions, duration: float | None, record: bool = False,
    foxglove: int | None = None,
) -> None:  # fmt: skip
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    async with contextlib.AsyncExitStack() as stack:
        viz = _viz(stack, options, record, foxglove)
        d = await stack.enter_async_context(Deployment(options))
        if viz is not None:  # (RUN/run.mcap, Foxglove: closed before the team stops)
            stack.push_async_callback(viz.close)
            await viz.attach()
            viz.seen_before(d.events)
        d.on_event = _print_event
        for ev in d.events:
            _print_event(ev)
        names = ", ".join(sorted(c.name for c in d.children.values()))
        print(f"deployed {len(d.children)} processes ({names}); router {d.endpoint}", flush=True)
        print(f"run directory: {options.run_dir}  (Ctrl-C stops everything)", flush=True)
        watcher = asyncio.create_task(_watch_managers(d, stop))
        try:
            async with asyncio.timeout(duration):
                await stop.wait()
        except TimeoutError:
            pass
        finally:
            watcher.cancel()
        print("stopping…", flush=True)


MANAGERLESS_GRACE_S = 3.0
"""How long no manager-capable robot must be seen before the deployment gives up: our own
link dropping (the router restarted by the supervisor) hides every token for a moment."""


async def _watch_managers(d: Deployment, stop: asyncio.Event) -> None:
    """End the deployment, saying why, once no manager-capable robot is alive."""
    managers = set(d.managers)
    since: float | None = None
    while not stop.is_set():
        await asyncio.sleep(0.5)
        if not managers or managers & d.live:
            since = None
            continue
        alive = [m for m in managers if d.children[m].poll() is None]
        since = since if since is not None else time.monotonic()
        if not alive or time.monotonic() - since >= MANAGERLESS_GRACE_S:
            print("no manager-capable robot alive: the team cannot be managed; stopping",
                  flush=True)  # fmt: skip
            stop.set()


def _viz(
    stack: contextlib.AsyncExitStack, options: DeployOptions, record: bool, foxglove: int | None
) -> Any:
    """The recorder and live server of a deployment (deploy.viz), sinks open, or None."""
    if not record and foxglove is None:
        return None
    from deploy.viz.session import RunViz, VizOptions

    options.run_dir.mkdir(parents=True, exist_ok=True)
    viz = RunViz(options.run_dir, VizOptions(record=record, foxglove=foxglove),
                 metadata={"scenario": "deploy", "team_id": options.team_id})  # fmt: skip
    stack.push_async_callback(viz.close)
    try:
        viz.open_sinks()
    except ValueError as exc:  # a busy port, an unwritable recording
        raise DeployError(str(exc)) from None
    return viz


def cmd_deploy(args: argparse.Namespace) -> int:
    try:
        asyncio.run(_deploy_foreground(_options(args, args.run_dir, args.team), args.duration,
                                       record=not args.no_record, foxglove=args.foxglove))
    except* DeployError as group:
        raise CliError(str(group.exceptions[0])) from None
    return 0


# --- status ------------------------------------------------------------------------------------
def status_rows(
    run_dir: Path, timeout: float = 3.0
) -> tuple[list[dict[str, Any]], HealthTable | None]:
    doc = load_run(run_dir)
    table = ask_health(doc["router"], doc["team_id"], timeout, doc["auth"])
    seen = {e.robot: e for e in table.entries} if table else {}
    rows = []
    for name, info in doc["agents"].items():
        entry = seen.get(name)
        rows.append(
            {
                "robot": name,
                "pid": info["pid"],
                "tier": info["tier"],
                "role": entry.role if entry and entry.role else info["role"],
                "health": entry.health
                if entry
                else ("n/a" if name in ("router", "world", "base") else "unknown"),
                "process": "running" if pid_alive(int(info["pid"])) else "gone",
                "rejected": entry.rejected if entry else None,
                "rejected_by": dict(entry.rejected_by) if entry else {},
            }
        )
    return rows, table


def cmd_status(args: argparse.Namespace) -> int:
    try:
        rows, table = status_rows(args.run_dir)
    except DeployError as exc:
        raise CliError(str(exc)) from exc
    if args.json:
        print(
            json.dumps(
                {
                    "agents": rows,
                    "manager_answered": table is not None,
                    "manager": table.sender if table else None,
                    "epoch": table.term if table else None,
                    "standbys": list(table.standbys) if table else [],
                    "sim_time_s": table.sim_time if table else None,
                },
                indent=2,
            )
        )
        return 0
    if table is None:
        print("warning: the manager did not answer; health unknown", file=sys.stderr)
    else:
        standing = ", ".join(table.standbys) or "none"
        print(f"manager {table.sender} (epoch {table.term}, {table.role}); standing by: {standing}")
    print(f"{'robot':<10} {'pid':>8} {'tier':<12} {'role':<12} {'health':<8} process")
    for r in rows:
        print(
            f"{r['robot']:<10} {r['pid']:>8} {r['tier']:<12} {r['role']:<12} "
            f"{r['health']:<8} {r['process']}"
        )
    return 0


# --- inject ------------------------------------------------------------------------------------
SIGNALS = {"kill": signal.SIGKILL, "hang": signal.SIGSTOP, "resume": signal.SIGCONT}


WORLD_FAULTS = {
    "degrade": "degrade",
    "sensor-fault": "sensor",
    "drive-fault": "drive",
    "clear": "clear",
}


def _world_fault(doc: dict[str, Any], fault: str, robot: str, factor: float) -> str:
    if fault == "degrade" and not 0 < factor <= 1:
        raise DeployError(f"--factor must be in (0, 1], got {factor}")
    f = Fault(robot=robot, fault=WORLD_FAULTS[fault], factor=factor if fault == "degrade" else 1.0)  # type: ignore[arg-type]
    msg = WorldControl(sender="operator", action="faults", faults=(f,))
    send(doc["router"], doc["team_id"], lambda k: k.world_control, msg, doc["auth"],
         doc["signing"])
    return f"{robot}: {fault} sent to the world simulator"


def inject(run_dir: Path, fault: str, robot: str, seconds: float = 2.0, factor: float = 1.0) -> str:
    doc = load_run(run_dir)
    info = doc["agents"].get(robot)
    if info is None:
        raise DeployError(
            f"no agent {robot!r} in {run_dir} (agents: {', '.join(sorted(doc['agents']))})"
        )
    pid = int(info["pid"])
    if not pid_alive(pid):
        raise DeployError(f"{robot} (pid {pid}) is not running")
    if fault == "stall":
        cmd = Command(sender="operator", target=robot, action="stall", seconds=seconds,
                      seq=time.time_ns())
        send(doc["router"], doc["team_id"], lambda k: k.operator_cmd(robot), cmd, doc["auth"],
             doc["signing"])
        return f"{robot}: event loop stalled for {seconds} s"
    if fault in WORLD_FAULTS:
        return _world_fault(doc, fault, robot, factor)
    os.kill(pid, SIGNALS[fault])
    return f"{robot} (pid {pid}): {SIGNALS[fault].name} sent"


def cmd_inject(args: argparse.Namespace) -> int:
    try:
        print(
            inject(
                args.run_dir,
                args.fault,
                args.robot,
                getattr(args, "seconds", 2.0),
                getattr(args, "factor", 1.0),
            )
        )
    except DeployError as exc:
        raise CliError(str(exc)) from exc
    return 0


# --- bench detection -------------------------------------------------------------------------
def _bench_team(workers: int) -> str:
    """A grandmother and ``workers`` daughters: the least a detection bench needs."""
    doc = {
        "manager": {
            "requires": {"proc": {"benchmark": 50}},
            "weights": {"proc": {"benchmark": 1.0}},
        },
        "tasks": [{"name": "explorer", "quantity": 1, "requires": {"sense": {"laser": 1.0}}}],
        "robots": [
            {"name": "gm", "tier": "grandmother", "capabilities": {"proc": {"benchmark": 100}}},
            *(
                {"name": f"w{i:02d}", "tier": "daughter", "capabilities": {"sense": {"laser": 4.0}}}
                for i in range(workers)
            ),
        ],
    }
    return to_toml(doc, header="fcoord bench detection: one manager, daughters to kill and hang")


async def _bench_detection(n: int, args: argparse.Namespace) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="fcoord-bench-") as tmp:
        run = Path(tmp)
        team = run / "bench_team.toml"
        team.write_text(_bench_team(2 * n), encoding="utf-8")
        opts = _options(args, run, team)
        # from the signal to the runtime's verdict (cf) and to coordination acting (gone)
        cf_ms: dict[signal.Signals, list[float]] = {signal.SIGKILL: [], signal.SIGSTOP: []}
        gone_ms: dict[signal.Signals, list[float]] = {signal.SIGKILL: [], signal.SIGSTOP: []}
        async with Deployment(opts) as d:
            workers = sorted(c.name for c in d.children.values() if c.tier == "daughter")
            touched: set[str] = set()
            await asyncio.sleep(1.0)
            for i, robot in enumerate(workers):
                sig = signal.SIGKILL if i < n else signal.SIGSTOP
                touched.add(robot)
                since = len(d.events)
                t0 = time.time()
                d.signal(robot, sig)
                ev = await d.wait_event(complete_failure_of(robot), 15.0, since)
                cf_ms[sig].append((ev.wall_time - t0) * 1000)
                ev = await d.wait_event(gone_of(robot), 15.0, since)  # coordination acts
                gone_ms[sig].append((ev.wall_time - t0) * 1000)
                await asyncio.sleep(0.3)
            await asyncio.sleep(1.0)
            false_cf = sum(
                1 for e in d.events if e.event == "complete_failure" and e.robot not in touched
            )
            causes = sorted({e.cause for e in d.events if e.event == "complete_failure"})
    return {
        "kills": n,
        "hangs": n,
        "pulse_period_s": args.pulse_period,
        "miss_limit": args.miss_limit,
        "kill_to_cf_ms_p50": round(percentile(cf_ms[signal.SIGKILL], 0.5), 2),
        "kill_to_cf_ms_p95": round(percentile(cf_ms[signal.SIGKILL], 0.95), 2),
        "hang_to_cf_ms_p50": round(percentile(cf_ms[signal.SIGSTOP], 0.5), 2),
        "hang_to_cf_ms_p95": round(percentile(cf_ms[signal.SIGSTOP], 0.95), 2),
        # when the manager's coordination treats the robot as failed (its ``gone`` event):
        # a lost token at once; a hung robot's token outlives it by its session's lease
        "kill_to_gone_ms_p50": round(percentile(gone_ms[signal.SIGKILL], 0.5), 2),
        "hang_to_gone_ms_p50": round(percentile(gone_ms[signal.SIGSTOP], 0.5), 2),
        "hang_to_gone_ms_p95": round(percentile(gone_ms[signal.SIGSTOP], 0.95), 2),
        "lease_ms": args.lease_ms,
        "false_cf": false_cf,
        "cf_causes": causes,
        "goal_kill_p95_ms": 50,
        "goal_hang_p95_ms": round(args.pulse_period * args.miss_limit * 1000 + 100, 1),
    }


def cmd_bench_detection(args: argparse.Namespace) -> int:
    try:
        result = asyncio.run(_bench_detection(args.kills, args))
    except* DeployError as group:
        raise CliError(str(group.exceptions[0])) from None
    print(json.dumps(result))
    return 0
