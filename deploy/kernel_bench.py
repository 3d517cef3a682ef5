"""``fcoord bench kernels``: the hot kernels timed on one checkout, before against after.

Each workload uses only entry points that today's code and the code before the compiled
kernels (issue 18) both have, so the same file times either tree: executed from a
checkout's root with that checkout first on ``sys.path``, it prints one JSON object of
milliseconds per call.  ``fcoord bench
kernels --before DIR`` runs it on ``DIR`` (a checkout of the older code, e.g. ``git
worktree add --detach DIR main``) and on this tree, one after the other, and prints the
table: kernel, before, after, speed-up.

The workloads (a 384 × 384 world at 10 % obstacles, seed 0, as ``bench world`` uses):

* ``next_goal_near`` / ``_far`` / ``_none``: the explorer's coverage goal in a 64-cell
  tile (searched in its 192² window): the unknown cells start next to the robot; only
  the tile's far corner is unknown; the tile's unknown cells are sealed off (the search
  exhausts the window);
* ``astar_384``: :meth:`GridPlanner.plan` between random free cells ≤ 60 cells apart
  (planner built once);
* ``plan_to_region_384``: a planner built on the whole grid plus one
  ``plan_to_region`` into a tile (what an explorer does to reach its tile);
* ``occupancy_update_scan``: :meth:`OccupancyMap.update_scan` with one scan's cells;
* ``scan_table_build``: a whole grid scan table (180 bins, 4 m);
* ``physics_100s`` / ``physics_with_cells_100s``: ``bench world``'s 4-robot physics for
  100 sim s with 10 Hz scans, without and with every scan's seen cells listed and
  coverage updated, as ``bench world`` times them (set-up untimed; it builds the whole
  scan table, ``scan_table_build``).

Each figure is the median of several repeats in CPU milliseconds of this process
(``time.process_time``: a shared machine's load inflates wall time, not this).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

SIDE = 64  # tile side, cells


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # first call: compile or cache load, imports
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return 1e3 * statistics.median(times)


def workloads(repeats: int = 7) -> dict[str, float]:
    """Milliseconds (CPU, median of ``repeats``) per call of every workload."""
    from agents.exploration.astar import GridPlanner
    from agents.exploration.coverage import next_goal
    from agents.exploration.local_worlds import LocalWorlds
    from agents.exploration.occupancy import CellState, OccupancyMap
    from worldsim import bench
    from worldsim.generate import generate_world
    from worldsim.robots import Pose, RobotSpec
    from worldsim.scantable import ScanTable
    from worldsim.sim import Sim

    world = generate_world(obstacle_density=0.10, bog_fraction=0.05, seed=0)
    occ = np.asarray(world.occupied, dtype=np.bool_)
    shape = (int(occ.shape[0]), int(occ.shape[1]))
    worlds = LocalWorlds.with_side(shape, world.cell_size, SIDE)
    wid = worlds.world_at((shape[0] // 2, shape[1] // 2))
    tile = worlds.worlds[wid]
    free = np.argwhere(~occ[tile.row0 : tile.row1, tile.col0 : tile.col1])
    pose = (int(free[0, 0]) + tile.row0, int(free[0, 1]) + tile.col0)  # near its top-left
    known = np.where(occ, CellState.OCCUPIED, CellState.FREE).astype(np.int8)
    near = np.full(shape, CellState.UNKNOWN, dtype=np.int8)
    near[pose[0] - 3 : pose[0] + 4, pose[1] - 3 : pose[1] + 4] = known[
        pose[0] - 3 : pose[0] + 4, pose[1] - 3 : pose[1] + 4
    ]
    far = known.copy()
    far[tile.row1 - 4 : tile.row1, tile.col1 - 4 : tile.col1] = CellState.UNKNOWN
    sealed = known.copy()
    r1, c1 = tile.row1 - 3, tile.col1 - 3
    sealed[r1 - 2 : r1 + 3, c1 - 2 : c1 + 3] = CellState.OCCUPIED
    sealed[r1, c1] = CellState.UNKNOWN
    out: dict[str, float] = {}
    for name, states in (("near", near), ("far", far), ("none", sealed)):
        states[pose] = CellState.FREE

        def goal(s: np.ndarray[Any, Any] = states) -> object:
            return next_goal(s, worlds, wid, pose)

        out[f"next_goal_{name}"] = _median_ms(goal, repeats)

    rng = np.random.default_rng(0)
    cells = np.argwhere(~occ)
    pairs: list[tuple[tuple[int, int], tuple[int, int]]] = []
    while len(pairs) < 50:
        a, b = cells[rng.integers(len(cells), size=2)]
        if abs(int(a[0]) - int(b[0])) + abs(int(a[1]) - int(b[1])) <= 60:
            pairs.append(((int(a[0]), int(a[1])), (int(b[0]), int(b[1]))))
    planner = GridPlanner(occ)

    def astar_all() -> None:
        for a, b in pairs:
            planner.plan(a, b)

    out["astar_384"] = _median_ms(astar_all, repeats) / len(pairs)
    start = pairs[0][0]
    aim = (tile.row0 + SIDE // 2, tile.col0 + SIDE // 2)
    out["plan_to_region_384"] = _median_ms(
        lambda: GridPlanner(occ).plan_to_region(start, tile.bounds, aim), repeats
    )

    m = OccupancyMap(shape, world.cell_size, source="x")
    sim = Sim(world, seed=0)
    sim.add_robot(RobotSpec("x"), Pose(*world.cell_to_world(*pose)))
    scan = sim.scan("x")
    sr, sc = scan.cells_seen
    hr, hc = scan.cells_hit
    out["occupancy_update_scan"] = _median_ms(lambda: m.update_scan(sr, sc, hr, hc), repeats)

    def table() -> None:
        ScanTable(world.occupied, world.cell_size, 180, 4.0).build_all()

    out["scan_table_build"] = _median_ms(table, 3)

    def physics(cells: bool) -> float:
        # The run as bench world times it (tours and set-up untimed), on CPU time.
        bench._run_team(world, 20.0, 0.1, 0, read_cells=cells)  # imports, kernels
        clock = time.perf_counter
        time.perf_counter = time.process_time
        try:
            runs = [bench._run_team(world, 100.0, 0.1, 0, read_cells=cells)[0] for _ in range(3)]
        finally:
            time.perf_counter = clock
        return 1e3 * statistics.median(runs)

    out["physics_100s"] = physics(False)
    out["physics_with_cells_100s"] = physics(True)
    return out


def compare(before: Path, after: Path) -> dict[str, Any]:
    """Run :func:`workloads` on both checkouts (each in its own process); the table."""
    res = {}
    for label, root in (("before", before), ("after", after)):
        env = dict(os.environ, PYTHONPATH=str(root))
        # Run as ``-c`` from the checkout's root, so it is first on sys.path (run as a
        # script, its own folder would be, and deploy/secrets.py would hide the stdlib's).
        code = f"exec(compile(open({str(Path(__file__).resolve())!r}).read(), 'kb', 'exec'))"
        proc = subprocess.run(
            [sys.executable, "-c", code],
            cwd=root, env=env, capture_output=True, text=True, check=False,
        )  # fmt: skip
        if proc.returncode != 0:
            raise RuntimeError(f"kernel bench on {root} failed: {proc.stderr[-2000:]}")
        res[label] = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = [
        {
            "kernel": k,
            "before_ms": round(res["before"][k], 4),
            "after_ms": round(res["after"][k], 4),
            "speedup": round(res["before"][k] / max(res["after"][k], 1e-9), 1),
        }
        for k in res["after"]
        if k in res["before"]
    ]
    return {"unit": "CPU ms per call, median", "rows": rows}


if __name__ in ("__main__", "builtins"):
    print(json.dumps(workloads()))
