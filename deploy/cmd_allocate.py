"""``fcoord allocate`` (worker task devolution, paper §4) and ``fcoord bench allocation``."""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.coordination.devolution import Allocation, devolve
from agents.coordination.monitoring import Monitor, MonitorState, TaskBatch
from agents.coordination.reallocation import reallocate
from agents.coordination.synthetic import synthetic_team
from agents.coordination.team import (
    Drive,
    TeamConfig,
    TeamConfigError,
    default_team_path,
    load_team,
)
from deploy.cli import CliError


def register(sub: Any, bench_sub: Any) -> None:
    """Add ``allocate`` to ``sub`` and ``allocation`` to ``bench_sub``."""
    p = sub.add_parser(
        "allocate",
        help="run worker task devolution on a team file and print the result",
        description=(
            "Worker task devolution (paper §4, steps 1-9): prints the robot-task capability "
            "matrix, the task order, the assignment and the initial resource utilisation."
        ),
    )
    p.add_argument(
        "team",
        nargs="?",
        type=Path,
        default=None,
        help=f"team file (TOML); default: the packaged {default_team_path().name}",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_allocate)

    b = bench_sub.add_parser(
        "allocation",
        help="time devolution, monitoring and reallocation on a synthetic team",
    )
    b.add_argument("--robots", type=int, default=1000)
    b.add_argument("--tasks", type=int, default=50)
    b.add_argument("--repeat", type=int, default=21, help="timed runs per step (median)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", action="store_true", help="print JSON (always JSON; accepted)")
    b.set_defaults(func=_bench)


def _load(path: Path | None) -> TeamConfig:
    try:
        return load_team(path if path is not None else default_team_path())
    except TeamConfigError as exc:
        raise CliError(str(exc)) from None


def _allocate(args: argparse.Namespace) -> int:
    allocation = devolve(_load(args.team))
    if args.json:
        print(json.dumps(allocation.to_json(), indent=2))
    else:
        print(format_allocation(allocation))
    return 0


def format_allocation(a: Allocation) -> str:
    """The human-readable ``fcoord allocate`` report."""
    lines = ["Robot-task capability matrix (rank order, value V):"]
    for t in a.task_order:
        row = ", ".join(f"{rr.robot} {rr.value:.3f}" for rr in a.ranked(t)) or "(none capable)"
        lines.append(f"  {t}: {row}")
    lines.append("Task order: " + ", ".join(a.task_order))
    lines.append("Assignment:")
    for t in a.task_order:
        got = ", ".join(a.assignment[t]) or "-"
        short = a.quantity[t] - len(a.assignment[t])
        lines.append(
            f"  {t} ({len(a.assignment[t])}/{a.quantity[t]}): {got}"
            + (f"  [{short} unfilled]" if short else "")
        )
    lines.append("Resource utilisation RU (plan comm sense act):")
    for r, by_task in a.utilisation.items():
        for t, u in by_task.items():
            lines.append(f"  {r} {t}: {u.plan:.2f} {u.comm:.2f} {u.sense:.2f} {u.act:.2f}")
    lines.append("Unassigned robots: " + (", ".join(a.unassigned_robots) or "-"))
    return "\n".join(lines)


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _interval_batches(a: Allocation, monitor: Monitor, rng: np.random.Generator) -> list[TaskBatch]:
    out = []
    for t in a.task_order:
        robots = tuple(sorted(a.assignment[t]))
        s = len(monitor.schemas[t].keys)
        expected = rng.uniform(1.0, 10.0, (len(robots), s))
        achieved = expected * rng.uniform(0.0, 1.0, (len(robots), 1))
        out.append(TaskBatch(t, robots, achieved, expected))
    return out


def run_bench(robots: int, tasks: int, repeat: int, seed: int) -> dict[str, object]:
    """Medians (ms) of devolve, one monitoring step for all robots, and reallocate."""
    team = synthetic_team(robots, tasks, seed)
    rng = np.random.default_rng(seed)
    allocation = devolve(team)
    monitor = Monitor.from_team(team)
    state: MonitorState = monitor.start()
    for _ in range(3):
        state = monitor.record_interval(state, _interval_batches(allocation, monitor, rng))
    batches = _interval_batches(allocation, monitor, rng)
    lost = frozenset(allocation.robots[: max(1, robots // 100)])

    def monitor_step() -> object:
        s = monitor.record_interval(state, batches)
        return monitor.assess(s, allocation.assignment, lost)

    assessment = monitor.assess(state, allocation.assignment, lost)
    drives = {"tracked"} & set(allocation.arrays.drive.tolist())
    needs: dict[str, Drive] = {allocation.task_order[0]: "tracked"} if drives and tasks else {}
    remaining = {allocation.task_order[-1]: 1} if tasks else {}
    return {
        "robots": robots,
        "tasks": tasks,
        "repeat": repeat,
        "seed": seed,
        "assigned_pairs": sum(len(v) for v in allocation.assignment.values()),
        "failures": len(assessment.failures()),
        "devolve_ms_median": _median_ms(lambda: devolve(team), repeat),
        "reallocate_ms_median": _median_ms(
            lambda: reallocate(allocation, assessment, needs_drive=needs, remaining=remaining),
            repeat,
        ),
        "monitor_ms_median": _median_ms(monitor_step, repeat),
    }


def _bench(args: argparse.Namespace) -> int:
    for name in ("robots", "tasks"):
        if getattr(args, name) < 0:
            raise CliError(f"--{name} must be ≥ 0, got {getattr(args, name)}")
    if args.repeat < 1:
        raise CliError(f"--repeat must be ≥ 1, got {args.repeat}")
    print(json.dumps(run_bench(args.robots, args.tasks, args.repeat, args.seed)))
    return 0
