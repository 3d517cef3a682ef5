"""``fcoord path`` (grid A* on MovingAI scenarios) and ``fcoord bench astar``.

``fcoord path --map FILE.map --scen FILE.scen [--json] [--two-tier SIDE]`` solves every
scenario with the grid A* of :mod:`agents.exploration.astar` and compares with the
scenario's optimal length.  ``--two-tier SIDE`` also plans each query with the two-tier A*
over local worlds of ``SIDE`` cells and reports its length against the flat one.

``fcoord bench astar [--map FILE.map] [--scen FILE.scen | --queries N --seed S] [--json]``
times our A* and networkx's ``astar_path`` side by side on the same 8-connected graph (same
octile costs, no corner cutting, same octile heuristic).  networkx is the ``bench`` extra
and is imported only here, only when the benchmark runs.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.exploration.astar import GridPath, GridPlanner, NoPath
from agents.exploration.grid import SQRT2, Cell, octile
from agents.exploration.local_worlds import LocalWorlds
from agents.exploration.two_tier import TwoTierPlanner
from deploy.cli import CliError
from worldsim.formats import (
    GridMap,
    MapFormatError,
    Scenario,
    read_movingai_map,
    read_movingai_scen,
)

DEFAULT_MAP = (
    Path(__file__).resolve().parents[1].parent / "shared" / "data" / "movingai" / "arena.map"
)


def register(sub: Any, bench_sub: Any) -> None:
    """Add ``path`` to ``sub`` and ``astar`` to ``bench_sub``."""
    p = sub.add_parser("path", help="solve MovingAI scenarios with the grid A*")
    p.add_argument("--map", required=True, type=Path, help="MovingAI .map file")
    p.add_argument("--scen", required=True, type=Path, help="MovingAI .scen file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--two-tier",
        type=int,
        metavar="SIDE",
        default=None,
        help="also plan two-tier over local worlds of SIDE cells and compare lengths",
    )
    p.set_defaults(func=_run_path)

    b = bench_sub.add_parser("astar", help="our grid A* vs networkx astar_path, side by side")
    b.add_argument("--map", type=Path, default=DEFAULT_MAP, help="MovingAI .map file")
    b.add_argument("--scen", type=Path, default=None, help="queries from a .scen file")
    b.add_argument("--queries", type=int, default=200, help="random queries if no .scen")
    b.add_argument("--seed", type=int, default=0, help="seed for random queries")
    b.add_argument("--rounds", type=int, default=3, help="time each query this often (min)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_run_bench)


# -- fcoord path ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PathRow:
    """One solved scenario: lengths in cells (``length`` is ``None`` if no path)."""

    line: int
    length: float | None
    optimal: float
    two_tier: float | None = None


def _load(map_path: Path, scen_path: Path | None) -> tuple[GridMap, list[Scenario]]:
    try:
        grid = read_movingai_map(map_path)
        scen = read_movingai_scen(scen_path) if scen_path is not None else []
    except MapFormatError as exc:
        raise CliError(str(exc)) from exc
    for s in scen:
        for name, (r, c) in (("start", s.start), ("goal", s.goal)):
            if not (0 <= r < grid.height and 0 <= c < grid.width):
                raise CliError(
                    f"{scen_path}:{s.line}: {name} (row {r}, col {c}) is outside the "
                    f"{grid.height}x{grid.width} map"
                )
    return grid, scen


def solve_scenarios(
    grid: GridMap, scenarios: list[Scenario], two_tier_side: int | None = None
) -> tuple[list[PathRow], list[float]]:
    """Solve each scenario; returns rows and the per-query A* times in milliseconds."""
    planner = GridPlanner(grid.blocked)
    two: TwoTierPlanner | None = None
    if two_tier_side is not None:
        worlds = LocalWorlds.with_side(grid.blocked.shape, 1.0, two_tier_side)
        two = TwoTierPlanner(grid.blocked, worlds)
    rows: list[PathRow] = []
    times: list[float] = []
    for s in scenarios:
        t0 = time.perf_counter()
        res = planner.plan(s.start, s.goal)
        times.append((time.perf_counter() - t0) * 1e3)
        length = res.length if isinstance(res, GridPath) else None
        tt: float | None = None
        if two is not None:
            tres = two.plan(s.start, s.goal)
            tt = None if isinstance(tres, NoPath) else tres.length
        rows.append(PathRow(line=s.line, length=length, optimal=s.optimal, two_tier=tt))
    return rows, times


def path_summary(rows: list[PathRow], times: list[float]) -> dict[str, Any]:
    """The ``--json`` object of ``fcoord path``."""
    errors = [abs(r.length - r.optimal) for r in rows if r.length is not None]
    out: dict[str, Any] = {
        "n": len(rows),
        "max_abs_error": max(errors) if errors else 0.0,
        "ms_per_query_median": statistics.median(times) if times else 0.0,
        "unsolved": sum(1 for r in rows if r.length is None),
        "results": [{"line": r.line, "length": r.length, "optimal": r.optimal} for r in rows],
    }
    if any(r.two_tier is not None for r in rows):
        ratios = [
            r.two_tier / r.length
            for r in rows
            if r.two_tier is not None and r.length is not None and r.length > 0
        ]
        for item, r in zip(out["results"], rows, strict=True):
            item["two_tier_length"] = r.two_tier
        out["two_tier_mean_ratio"] = statistics.fmean(ratios) if ratios else 1.0
        out["two_tier_max_ratio"] = max(ratios) if ratios else 1.0
    return out


def _run_path(args: argparse.Namespace) -> int:
    if args.two_tier is not None and args.two_tier <= 0:
        raise CliError(f"--two-tier must be a positive number of cells, got {args.two_tier}")
    grid, scen = _load(args.map, args.scen)
    rows, times = solve_scenarios(grid, scen, args.two_tier)
    summary = path_summary(rows, times)
    if args.json:
        print(json.dumps(summary))
        return 0
    for r in rows:
        if r.length is None:
            print(f"line {r.line:5d}: no path            optimal {r.optimal:10.5f}")
            continue
        extra = "" if r.two_tier is None else f"  two-tier {r.two_tier:10.5f}"
        print(
            f"line {r.line:5d}: length {r.length:10.5f}  optimal {r.optimal:10.5f}  "
            f"|diff| {abs(r.length - r.optimal):.2e}{extra}"
        )
    print(
        f"{summary['n']} scenarios, max |diff| {summary['max_abs_error']:.2e}, "
        f"unsolved {summary['unsolved']}, median {summary['ms_per_query_median']:.3f} ms/query"
    )
    if "two_tier_mean_ratio" in summary:
        print(
            f"two-tier / flat length: mean {summary['two_tier_mean_ratio']:.4f}, "
            f"max {summary['two_tier_max_ratio']:.4f}"
        )
    return 0


# -- fcoord bench astar --------------------------------------------------------------------


def build_networkx_graph(blocked: np.ndarray[Any, Any]) -> Any:
    """The same 8-connected graph as our A*: nodes ``(row, col)``, weights 1 / sqrt 2,
    diagonal edges only where both orthogonal cells are free (no corner cutting)."""
    try:
        import networkx as nx
    except ImportError as exc:
        raise CliError("the A* benchmark needs networkx: pip install 'fcoord[bench]'") from exc
    h, w = blocked.shape
    graph = nx.Graph()
    free = ~blocked
    for r in range(h):
        for c in range(w):
            if not free[r, c]:
                continue
            graph.add_node((r, c))
            for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
                rr, cc = r + dr, c + dc
                if not (0 <= rr < h and 0 <= cc < w) or not free[rr, cc]:
                    continue
                if dr and dc:
                    if not (free[r + dr, c] and free[r, c + dc]):
                        continue
                    graph.add_edge((r, c), (rr, cc), weight=SQRT2)
                else:
                    graph.add_edge((r, c), (rr, cc), weight=1.0)
    return graph


def _random_queries(
    planner: GridPlanner, blocked: np.ndarray[Any, Any], n: int, seed: int
) -> list[tuple[Cell, Cell]]:
    rng = random.Random(seed)
    free = [(int(r), int(c)) for r, c in zip(*np.nonzero(~blocked), strict=True)]
    if len(free) < 2:
        raise CliError("the map has fewer than two free cells")
    out: list[tuple[Cell, Cell]] = []
    attempts = 0
    while len(out) < n and attempts < 20 * n:
        attempts += 1
        a, b = rng.sample(free, 2)
        if isinstance(planner.plan(a, b), GridPath):
            out.append((a, b))
    if not out:
        raise CliError("no connected start/goal pairs found on the map")
    return out


def bench_astar(grid: GridMap, queries: list[tuple[Cell, Cell]], rounds: int = 3) -> dict[str, Any]:
    """Time both A*s on each query (min over ``rounds``); medians in ms and the speedup."""
    import networkx as nx  # build_networkx_graph already checked that it is there

    blocked = grid.blocked
    t0 = time.perf_counter()
    planner = GridPlanner(blocked)
    ours_build = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    graph = build_networkx_graph(blocked)
    nx_build = (time.perf_counter() - t0) * 1e3

    def heuristic(a: Cell, b: Cell) -> float:
        return octile(a, b)

    ours_ms: list[float] = []
    nx_ms: list[float] = []
    max_diff = 0.0
    for start, goal in queries:
        best_ours = best_nx = math.inf
        ours_len = nx_len = math.nan
        for _ in range(rounds):
            t0 = time.perf_counter()
            res = planner.plan(start, goal)
            best_ours = min(best_ours, time.perf_counter() - t0)
            ours_len = res.length if isinstance(res, GridPath) else math.nan
            t0 = time.perf_counter()
            try:
                path = nx.astar_path(graph, start, goal, heuristic=heuristic, weight="weight")
                best_nx = min(best_nx, time.perf_counter() - t0)
                nx_len = float(nx.path_weight(graph, path, weight="weight"))
            except nx.NetworkXNoPath:
                best_nx = min(best_nx, time.perf_counter() - t0)
                nx_len = math.nan
        ours_ms.append(best_ours * 1e3)
        nx_ms.append(best_nx * 1e3)
        if not (math.isnan(ours_len) and math.isnan(nx_len)):
            max_diff = max(max_diff, abs(ours_len - nx_len))
    ours_med = statistics.median(ours_ms)
    nx_med = statistics.median(nx_ms)
    return {
        "n": len(queries),
        "rounds": rounds,
        "ms_per_query_median": ours_med,
        "networkx_ms_per_query_median": nx_med,
        "speedup_vs_networkx": nx_med / ours_med if ours_med > 0 else math.inf,
        "max_length_diff": max_diff,
        "build_ms": {"ours": ours_build, "networkx": nx_build},
        "graph": {"nodes": graph.number_of_nodes(), "edges": graph.number_of_edges()},
    }


def _run_bench(args: argparse.Namespace) -> int:
    if args.rounds <= 0:
        raise CliError(f"--rounds must be positive, got {args.rounds}")
    if args.queries <= 0:
        raise CliError(f"--queries must be positive, got {args.queries}")
    scen_path: Path | None = args.scen
    grid, scen = _load(args.map, scen_path)
    build_networkx_graph(np.zeros((1, 1), dtype=np.bool_))  # fail early without networkx
    if scen:
        queries = [(s.start, s.goal) for s in scen]
        source = str(scen_path)
    else:
        queries = _random_queries(GridPlanner(grid.blocked), grid.blocked, args.queries, args.seed)
        source = f"random (seed {args.seed})"
    result = {"map": str(args.map), "queries": source, **bench_astar(grid, queries, args.rounds)}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"map {result['map']}, {result['n']} queries from {source}, min of {args.rounds} rounds")
    print(f"ours     {result['ms_per_query_median']:.4f} ms/query (median)")
    print(f"networkx {result['networkx_ms_per_query_median']:.4f} ms/query (median)")
    print(
        f"speedup  {result['speedup_vs_networkx']:.1f}x, max length diff "
        f"{result['max_length_diff']:.2e}"
    )
    return 0
