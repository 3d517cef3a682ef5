"""``fcoord chaos``: N runs of a scenario, each with K random SIGKILLs and H random
SIGSTOP/SIGCONT pairs of workers and managers at sim times drawn from the seed."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

from agents.coordination.team import managing_robots
from deploy.argtypes import CliError
from deploy.chaos import draw, judge, planner_capable, with_failures
from deploy.driver import RunError, RunOptions, run_sync
from deploy.netns import unavailable
from deploy.progress import RunBar, wanted
from deploy.scenario import ScenarioError, default_scenario, load_scenario, resolve_team


def register(sub: Any, bench_sub: Any) -> None:
    del bench_sub
    p = sub.add_parser(
        "chaos",
        help="runs with random kills, hangs and link cuts of workers and managers; a table "
        "of what held",
        description="Run SCENARIO (default: the embedded one) --runs times, its own "
        "[[failures]] dropped unless --keep-failures, each with --kills SIGKILLs, --hangs "
        "SIGSTOP/SIGCONT pairs and --cuts "
        "link cut/heal pairs (the robot alone on a host in a network namespace of its own, "
        "its link taken down, up again --hold sim s later; needs root and `ip`) of "
        "distinct robots — workers and grandmothers alike — at sim times drawn from --seed. "
        "Writes OUT/chaos.csv, OUT/summary.json and OUT/latencies.png, prints a table, and "
        "exits 1 if a run went wrong (it may end without a manager only when every "
        "manager-capable robot was killed, and must say so; likewise it may end stalled "
        "for want of a planner only when every planner-capable robot was killed or "
        "judged partially failed as planner). Hangs need one process per "
        "robot, so runs are hosted as processes.",
    )
    p.add_argument("scenario", nargs="?", type=Path, help="scenario file (TOML)")
    p.add_argument("--runs", type=int, default=5, help="runs (default 5)")
    p.add_argument("--seed", type=int, default=1, help="seed of the fault draw and the worlds")
    p.add_argument("--kills", type=int, default=2, help="SIGKILLs per run (default 2)")
    p.add_argument("--hangs", type=int, default=1, help="SIGSTOP/SIGCONT pairs per run (default 1)")
    p.add_argument("--cuts", type=int, default=0,
                   help="link cut/heal pairs per run (default 0; need root and `ip`)")
    p.add_argument("--window", type=float, nargs=2, default=(20.0, 300.0), metavar=("LO", "HI"),
                   help="sim seconds within which faults strike (default 20 300)")  # fmt: skip
    p.add_argument("--hold", type=float, default=30.0, metavar="S",
                   help="sim seconds a hang or a cut lasts before SIGCONT or the heal "
                   "(default 30)")  # fmt: skip
    p.add_argument("--keep-failures", action="store_true",
                   help="keep the scenario's own [[failures]] in every run (the default "
                   "scenario's poor performer d2, sensor failure d1 and SIGKILL of d3) and "
                   "draw the chaos among the robots they do not name")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true",
                   help="no line per run and no progress bar (there is no bar either when "
                   "standard output or standard error is not a terminal)")
    p.set_defaults(func=cmd_chaos)


def cmd_chaos(args: argparse.Namespace) -> int:
    if args.cuts:
        why = unavailable()
        if why is not None:
            raise CliError(f"--cuts: link cuts need network namespaces: {why}")
    if not args.hold > 0:
        raise CliError(f"--hold must be > 0 sim seconds, got {args.hold}")
    if args.runs < 1:
        raise CliError(f"--runs must be >= 1, got {args.runs}")
    try:
        scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc
    base = args.scenario.resolve().parent if args.scenario else None
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    try:
        _, team = resolve_team(scenario, base, out)
        plans = draw(tuple(r.name for r in team.robots), runs=args.runs, seed=args.seed,
                     kills=args.kills, hangs=args.hangs, cuts=args.cuts,
                     window_s=tuple(args.window), hang_s=args.hold,
                     scripted=tuple(scenario.failures) if args.keep_failures else ())  # fmt: skip
    except (ScenarioError, ValueError) as exc:
        raise CliError(str(exc)) from exc
    managers = managing_robots(team)
    planners = planner_capable(team)
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    with RunBar(len(plans), "chaos", enabled=wanted(args.quiet)) as bar:
        for plan in plans:
            run_dir = out / f"run-{plan.run:03d}"
            results: dict[str, Any] | None = None
            error = ""
            try:
                results = run_sync(RunOptions(
                    scenario=with_failures(scenario, plan), out=run_dir,
                    seed=args.seed + plan.run, base_dir=base, hosting="processes",
                    draw_map=False))  # fmt: skip
            except RunError as exc:
                error = str(exc)
            row = judge(plan, results, managers, error, planners)
            rows.append(row)
            bar.advance(failed=not row["ok"])
            if not args.quiet:
                mark = "ok  " if row["ok"] else "FAIL"
                bar.print(f"{mark} run {plan.run:3d}  {row['outcome']:<10} kills "
                          f"{row['kills'] or '-'}  hangs {row['hangs'] or '-'}  cuts "
                          f"{row['cuts'] or '-'}  {row['why']}")  # fmt: skip
    wall = time.monotonic() - t0
    _write(out, rows, args, wall)
    bad = [r for r in rows if not r["ok"]]
    print(f"chaos: {len(rows) - len(bad)} of {len(rows)} runs held ({args.kills} kills, "
          f"{args.hangs} hangs, {args.cuts} cuts each; {wall:.0f} s); {out / 'chaos.csv'}")
    return 1 if bad else 0


def _write(out: Path, rows: list[dict[str, Any]], args: argparse.Namespace, wall: float) -> None:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "chaos.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()})
    detect = [x for r in rows for x in r.get("detect_ms") or []]
    takeover = [x for r in rows for x in r.get("takeover_ms") or []]
    cut = [x for r in rows for x in r.get("partition_cf_ms") or []]
    rejoin = [x for r in rows for x in r.get("rejoin_ms") or []]
    summary = {
        "runs": len(rows),
        "held": sum(1 for r in rows if r["ok"]),
        "kills_per_run": args.kills,
        "hangs_per_run": args.hangs,
        "cuts_per_run": args.cuts,
        "seed": args.seed,
        "keep_failures": args.keep_failures,
        "wall_s": round(wall, 1),
        # cells lost where a manager was left (with none left, nobody holds the map)
        "acked_cells_lost": sum(r.get("acked_cells_lost") or 0 for r in rows
                                if r["outcome"] != "no_manager"),
        "split_brain": sum(r.get("split_brain") or 0 for r in rows),
        "false_cf": sum(r.get("false_cf") or 0 for r in rows),
        "detect_ms_max": max(detect, default=None),
        "takeover_ms_max": max(takeover, default=None),
        "partition_cf_ms_max": max(cut, default=None),
        "rejoin_ms_max": max(rejoin, default=None),
        "outcomes": {o: sum(1 for r in rows if r["outcome"] == o)
                     for o in sorted({r["outcome"] for r in rows})},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        labels = ["worker fault → CF", "manager fault → takeover", "worker cut → CF",
                  "heal → back"]
        ax.hist([detect, takeover, cut, rejoin], bins=20, label=labels)
        ax.set_xlabel("wall ms from the signal, cut or heal")
        ax.set_ylabel("faults")
        ax.set_title(f"chaos: {len(rows)} runs")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "latencies.png", dpi=120)
        plt.close(fig)
    except Exception as exc:  # a picture must never lose the table
        print(f"warning: latencies.png not written: {exc}", file=sys.stderr)
