"""``fcoord experiment table1`` and ``fcoord experiment baselines``: the paper's §7 and the
frontier-exploration baselines, each run a separate ``fcoord run`` process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from deploy.cli import CliError
from deploy.experiments.configs import (
    FAILURE_CLASSES,
    PAPER_DENSITIES,
    POLICIES,
    FailureClass,
    Policy,
    WorldSettings,
    baseline_configs,
)
from deploy.experiments.execute import ForkRunner
from deploy.experiments.experiment import ExperimentError, ExperimentOutcome, run_experiment
from deploy.experiments.plan import Plan, baselines_plan, table1_plan
from deploy.experiments.sensitivity import SETTINGS as SENSITIVITY_SETTINGS
from deploy.experiments.sensitivity import sensitivity_plan
from deploy.progress import RunBar, wanted


def _int_list(text: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            elif part:
                out.append(int(part))
    except ValueError:
        msg = f"expected numbers like 1,2,5 or 13-20, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not out:
        raise argparse.ArgumentTypeError("expected at least one number")
    return out


def _float_list(text: str) -> list[float]:
    try:
        return [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0.05,0.10, got {text!r}") from None


def _str_list(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def _common(
    p: argparse.ArgumentParser, seeds: int = 5, densities: tuple[float, ...] = PAPER_DENSITIES
) -> None:
    p.add_argument("--seeds", type=int, default=seeds,
                   help=f"seeds per configuration (default {seeds})")
    p.add_argument("--seed-base", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (default 1)")
    p.add_argument("--out", type=Path, required=True, help="experiment directory")
    p.add_argument("--resume", action="store_true", help="skip runs whose results.json exists")
    # Default tasks: one process per run with the robots as asyncio tasks over real Zenoh
    # sessions (DESIGN: "tasks (tests, large batches)").  Measured on this 2-core machine, a
    # run hosted as processes spends 9-15 s starting its robots with --jobs 2, which alone
    # would take 200 runs past the 20-minute budget; as tasks setup is about 1 s.
    p.add_argument("--hosting", choices=("processes", "tasks"), default="tasks",
                   help="robots of each run as asyncio tasks in one process (default; fast "
                   "setup) or one OS process each (CF by a real SIGKILL)")  # fmt: skip
    p.add_argument("--world-size", type=float, default=38.4, metavar="M",
                   help="world side in metres (default the paper's 38.4)")  # fmt: skip
    p.add_argument("--timeout-scale", type=float, default=1.0, metavar="F",
                   help="multiply the paper's timeouts (5000 s / 15000 s) by F")  # fmt: skip
    p.add_argument("--densities", type=_float_list, default=list(densities),
                   help=f"obstacle densities (default {','.join(f'{d:.2f}' for d in densities)})")
    p.add_argument("--run-wall-limit", type=float, default=3600.0, metavar="S",
                   help="kill a run after S wall s, record it failed (default 3600)")  # fmt: skip
    p.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                   help="no progress bar (there is none either when standard output or "
                   "standard error is not a terminal)")


def register(sub: Any, bench_sub: Any) -> None:
    """Add this module's sub-commands to ``sub`` and benchmarks to ``bench_sub``."""
    del bench_sub
    p = sub.add_parser("experiment",
                       help="the paper's experiments (Table 1), baselines and sensitivity")
    esub = p.add_subparsers(dest="experiment_cmd", metavar="CMD", required=True)
    t = esub.add_parser(
        "table1",
        help="the 20 configurations of the paper's Table 1 at both obstacle densities",
        description="Run every (Table 1 configuration, obstacle density, seed) as its own "
        "`fcoord run` and write runs.csv, summary.json, fig3_time.png, fig3_area.png, "
        "fig4_workers.png and paper_comparison.md into --out.",
    )
    _common(t)
    t.add_argument("--configs", type=_int_list, help="a subset of rows, e.g. 1,2,5 or 13-20")
    t.add_argument("--no-relative-ts", action="store_true",
                   help="skip the second runs of rows 3, 4, 9, 10 with task scores relative "
                        "to the team mean (reported beside eq 15's TS)")
    t.set_defaults(func=cmd_table1)
    b = esub.add_parser(
        "baselines",
        help="the paper's policy against frontier-nearest and frontier-coordinated",
        description="Run each exploration policy with no failure and with each failure class "
        "on the same worlds; write runs.csv, summary.json, figures and comparison.md.",
    )
    _common(b)
    b.add_argument("--policies", type=_str_list, default=list(POLICIES),
                   help=f"subset of {','.join(POLICIES)}")  # fmt: skip
    b.add_argument("--failures", type=_str_list, default=list(FAILURE_CLASSES),
                   help=f"subset of {','.join(FAILURE_CLASSES)}")  # fmt: skip
    b.add_argument("--bog", type=int, default=5, help="bog density in percent (default 5)")
    b.set_defaults(func=cmd_baselines)
    s = esub.add_parser(
        "sensitivity",
        help="claims 3, 5, 6 again with T_m, TES_T, OTES_T and the failure window moved "
        "one at a time",
        description="Run Table 1 rows 7/11, 13/15 and 17/19 under each setting (the "
        "defaults, then one parameter moved down and up) and write runs.csv, summary.json, "
        "sensitivity.md and sensitivity.json into --out.",
    )
    _common(s, seeds=3, densities=(0.05,))
    s.add_argument("--settings", type=_str_list,
                   default=[st.key for st in SENSITIVITY_SETTINGS],
                   help="subset of " + ",".join(st.key for st in SENSITIVITY_SETTINGS))
    s.set_defaults(func=cmd_sensitivity)


def _settings(args: argparse.Namespace) -> tuple[WorldSettings, list[int]]:
    if args.seeds < 1:
        raise CliError(f"--seeds must be >= 1, got {args.seeds}")
    if args.jobs < 1:
        raise CliError(f"--jobs must be >= 1, got {args.jobs}")
    if not args.run_wall_limit > 0:
        raise CliError(f"--run-wall-limit must be > 0 seconds, got {args.run_wall_limit}")
    try:
        settings = WorldSettings(world_size_m=args.world_size, timeout_scale=args.timeout_scale)
    except ValueError as exc:
        raise CliError(str(exc).replace("world_size_m", "--world-size").replace(
            "timeout_scale", "--timeout-scale")) from exc  # fmt: skip
    return settings, list(range(args.seed_base, args.seed_base + args.seeds))


def _run(plan: Plan, args: argparse.Namespace) -> int:
    # Every configuration of a seed and density runs on the same world: its line-scan
    # table is built once and kept in OUT/scan-cache (about 26 MB per world).
    runner = ForkRunner(
        hosting=args.hosting,
        wall_limit_s=args.run_wall_limit,
        scan_cache=args.out / "scan-cache",
    )
    print(
        f"{plan.kind}: {len(plan.runs)} runs ({len(plan.configs)} configurations × "
        f"{len(plan.densities)} densities × {len(plan.seeds)} seeds), {args.jobs} at a time "
        f"→ {args.out}",
        file=sys.stderr,
    )
    bar = RunBar(len(plan.runs), plan.kind, enabled=wanted(args.quiet))
    try:
        with bar:
            outcome = run_experiment(
                plan,
                args.out,
                runner,
                jobs=args.jobs,
                resume=args.resume,
                hosting=args.hosting,
                progress=None,
                on_interrupt=runner.terminate_all,
                on_record=lambda r: bar.advance(failed=r.status == "failed", resumed=r.resumed),
            )
    except ExperimentError as exc:
        raise CliError(str(exc)) from exc
    _report(outcome, args.out)
    return 1 if outcome.failed == len(outcome.records) else 0


def _report(outcome: ExperimentOutcome, out: Path) -> None:
    ok = len(outcome.records) - outcome.failed
    print(f"{ok} of {len(outcome.records)} runs ok, {outcome.failed} failed")
    for r in outcome.records:
        if r.status == "failed":
            print(f"  failed {r.spec.run_id}: {r.error} (log: {out / r.log})")
    for p in outcome.outputs:
        print(f"  wrote {p}")
    print(
        f"wall time {outcome.wall_time_s:.1f} s (this session {outcome.session_wall_s:.1f} s; "
        f"recorded in {out / 'summary.json'})"
    )


def cmd_table1(args: argparse.Namespace) -> int:
    settings, seeds = _settings(args)
    try:
        plan = table1_plan(seeds, rows=args.configs, densities=args.densities, settings=settings,
                           relative_ts=not args.no_relative_ts)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    return _run(plan, args)


def cmd_sensitivity(args: argparse.Namespace) -> int:
    settings, seeds = _settings(args)
    known = {st.key: st for st in SENSITIVITY_SETTINGS}
    bad = [k for k in args.settings if k not in known]
    if bad:
        raise CliError(f"--settings: unknown {bad}; choose from {list(known)}")
    try:
        plan = sensitivity_plan(seeds, densities=args.densities, settings=settings,
                                chosen=[known[k] for k in args.settings])
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    return _run(plan, args)


def cmd_baselines(args: argparse.Namespace) -> int:
    settings, seeds = _settings(args)
    bad_p = [p for p in args.policies if p not in POLICIES]
    if bad_p:
        raise CliError(f"--policies: unknown {bad_p}; choose from {list(POLICIES)}")
    bad_f = [f for f in args.failures if f not in FAILURE_CLASSES]
    if bad_f:
        raise CliError(f"--failures: unknown {bad_f}; choose from {list(FAILURE_CLASSES)}")
    if not 0 <= args.bog <= 90:
        raise CliError(f"--bog must be a percentage in [0, 90], got {args.bog}")
    policies: tuple[Policy, ...] = tuple(p for p in POLICIES if p in args.policies)
    failures: tuple[FailureClass, ...] = tuple(f for f in FAILURE_CLASSES if f in args.failures)
    try:
        plan = baselines_plan(
            baseline_configs(policies, failures, args.bog),
            seeds,
            densities=args.densities,
            settings=settings,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    return _run(plan, args)
