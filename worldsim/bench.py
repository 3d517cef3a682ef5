"""Benchmarks of the pure core (``fcoord bench world``).  Only this module reads a clock
(``time.perf_counter``), and only to time the work.

* ``rays_per_s``: rays cast per wall second, in batches of ``batch`` rays from random free
  origins at random headings, ``range_m`` long, on a 384×384 world at 10 % obstacles
  (ranges, hits and hit cells; ``rays_per_s_with_cells`` also lists every cell seen).
* ``physics_sim_s_per_wall_s``: sim seconds per wall second for 4 robots following paths
  (collision-free paths planned beforehand, untimed, between random goals a few metres
  apart; the next path is commanded at each done/blocked event, handled as the superstep
  server would: ``advance_until(..., until_event=True)``) and scanning at 10 Hz with the
  default scanner and scan model (the grid model; its per-world table is built whole
  before the clock starts, like the tours — a run computes its entries on first look-up
  instead — and the whole build's time is reported as ``scanner.table_build_s``).  Every
  scan's ranges and hits are computed.
  ``physics_with_cells_sim_s_per_wall_s`` also files every scan's seen and hit cells as
  the world server does (:meth:`~worldsim.robots.ScanBatch.collect`: distinct cells per
  body, handed out sorted and cleared after each advance, as at a release) and updates
  ground-truth coverage after each advance; ``physics_only_sim_s_per_wall_s`` is the same
  team without scans.  The ray count per sim second is reported.  Each figure is the
  best of 5 runs (``timeit``'s rule: the fastest run is the one the OS disturbed least).
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
import numpy.typing as npt

from worldsim.generate import generate_world
from worldsim.geometry import Clearance
from worldsim.raycast import RayCaster
from worldsim.robots import EventKind, FollowPath, Pose, RobotSpec, hand_out
from worldsim.scantable import ScanTable
from worldsim.sim import Sim
from worldsim.world import World


def bench_rays(
    world: World, *, batch: int = 20_000, range_m: float = 4.0, seconds: float = 1.0, seed: int = 0
) -> dict[str, float]:
    """Rays per wall second with and without the seen-cell lists."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(~world.occupied)
    pick = free[rng.integers(len(free), size=batch)]
    x = (pick[:, 1] + rng.random(batch)) * world.cell_size
    y = (pick[:, 0] + rng.random(batch)) * world.cell_size
    th = rng.uniform(-math.pi, math.pi, size=batch)
    caster = RayCaster(world.occupied, world.cell_size)
    out: dict[str, float] = {}
    for key, cells in (("rays_per_s", False), ("rays_per_s_with_cells", True)):
        caster.cast(x, y, th, range_m, want_cells=cells)  # warm up
        best, t_start = math.inf, time.perf_counter()
        while time.perf_counter() - t_start < seconds:  # best of repeats, like timeit
            t0 = time.perf_counter()
            caster.cast(x, y, th, range_m, want_cells=cells)
            best = min(best, time.perf_counter() - t0)
        out[key] = batch / best
    return out


def _cspace(world: World, radius_m: float) -> npt.NDArray[np.bool_]:
    """Cells whose centre a disc of ``radius_m`` (+ one cell of margin) can occupy."""
    clear = Clearance(world.occupied, world.cell_size)
    far = clear.far_mask(radius_m + world.cell_size)
    p = clear.pad
    ok: npt.NDArray[np.bool_] = far[p : p + world.rows, p : p + world.cols]
    return ok


def _bfs_path(
    free: npt.NDArray[np.bool_], start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]] | None:
    """Shortest 8-connected path (no corner cutting) from ``start`` to ``goal`` cells."""
    rows, cols = free.shape
    if not (free[start] and free[goal]):
        return None
    prev = {start: start}
    q = deque([start])
    steps = ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))
    while q:
        cur = q.popleft()
        if cur == goal:
            out = [cur]
            while out[-1] != start:
                out.append(prev[out[-1]])
            return out[::-1]
        r, c = cur
        for dr, dc in steps:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or (nr, nc) in prev:
                continue
            if not free[nr, nc] or not (free[r, nc] and free[nr, c]):
                continue
            prev[(nr, nc)] = cur
            q.append((nr, nc))
    return None


Path = tuple[tuple[float, float], ...]


def _tour(
    world: World, free: npt.NDArray[np.bool_], box: tuple[int, int, int, int], legs: int, seed: int
) -> tuple[tuple[float, float], list[Path]]:
    """A start point and a cycle of collision-free paths (metres) inside ``box`` (row0, col0,
    row1, col1 cells): ``legs`` legs between random goals ~4 m apart, then back home along
    them reversed.  Setup for the physics benchmark (not timed)."""
    rng = np.random.default_rng(seed)
    r0, c0, r1, c1 = box
    sub = free[r0:r1, c0:c1]
    mid = ((r1 - r0) // 2, (c1 - c0) // 2)
    cand = np.argwhere(sub)
    k = int(np.argmin(np.abs(cand - np.array(mid)).sum(axis=1)))
    here = (int(cand[k, 0]), int(cand[k, 1]))
    start = world.cell_to_world(here[0] + r0, here[1] + c0)
    out: list[Path] = []
    ends = [start]
    while len(out) < legs:
        g = (int(rng.integers(0, r1 - r0)), int(rng.integers(0, c1 - c0)))
        if abs(g[0] - here[0]) + abs(g[1] - here[1]) > 60:
            continue
        path = _bfs_path(sub, here, g)
        if path is None or len(path) < 10:
            continue
        corners = [
            path[i]
            for i in range(1, len(path))
            if i == len(path) - 1
            or (path[i][0] - path[i - 1][0], path[i][1] - path[i - 1][1])
            != (path[i + 1][0] - path[i][0], path[i + 1][1] - path[i][1])
        ]
        out.append(tuple(world.cell_to_world(r + r0, c + c0) for r, c in corners))
        ends.append(out[-1][-1])
        here = g
    back = [tuple(reversed((ends[i], *out[i][:-1]))) for i in range(legs - 1, -1, -1)]
    return start, out + back


def _resume(start: tuple[float, float], leg: Path, x: float, y: float) -> Path:
    """The rest of ``leg`` (driven from ``start``) for a robot now at ``(x, y)`` on it."""
    poly = (start, *leg)
    best, j = math.inf, 0
    for i in range(len(poly) - 1):
        (ax, ay), (bx, by) = poly[i], poly[i + 1]
        vx, vy = bx - ax, by - ay
        vv = vx * vx + vy * vy
        t = 0.0 if vv == 0 else min(1.0, max(0.0, ((x - ax) * vx + (y - ay) * vy) / vv))
        d = math.hypot(ax + t * vx - x, ay + t * vy - y)
        if d < best:
            best, j = d, i
    return poly[j + 1 :]


def _run_team(
    world: World,
    sim_seconds: float,
    scan_period: float | None,
    seed: int,
    *,
    read_cells: bool = False,
) -> tuple[float, float, int, int]:
    """4 robots, one per quadrant, follow planned tours for ``sim_seconds``; a blocked robot
    waits 1 s and resumes its path.  Every scan's ranges and hits are computed; with
    ``read_cells`` every scan's seen and hit cells are also filed per robot and handed out
    after each advance, and ground-truth coverage is brought up to date (what the world
    server does for its robots: ``SteppedWorld._take_scans`` and ``_observe``).

    Returns (wall seconds, fraction of robot-time spent moving, rays cast, events).
    """
    sim = Sim(world, seed=seed)
    free = _cspace(world, RobotSpec("x").radius_m)
    hr, hc = world.rows // 2, world.cols // 2
    boxes = [(0, 0, hr, hc), (0, hc, hr, world.cols), (hr, 0, world.rows, hc),
             (hr, hc, world.rows, world.cols)]  # fmt: skip
    names = [f"r{i}" for i in range(4)]
    tours: dict[str, list[Path]] = {}
    for i, n in enumerate(names):
        start, tours[n] = _tour(world, free, boxes[i], legs=12, seed=seed + i)
        sim.add_robot(RobotSpec(n), Pose(*start))
    # per-world set-up (clearance masks, the scan table if it scans), like the tours
    sim.prepare(scans=scan_period is not None, whole_table=True)
    nxt = dict.fromkeys(names, 0)
    leg_start: dict[str, tuple[float, float]] = {}
    current: dict[str, Path] = {}
    wake: dict[str, float] = {}

    def go(name: str) -> None:
        p = sim.pose(name)
        leg = tours[name][nxt[name] % len(tours[name])]
        nxt[name] += 1
        leg_start[name], current[name] = (p.x, p.y), leg
        sim.command(name, FollowPath(leg))

    index = {n: i for i, n in enumerate(names)}
    seen = np.zeros((len(names), world.rows * world.cols), np.bool_)
    hit = np.zeros_like(seen)
    moving_time = 0.0
    rays = cells_out = 0
    covered = 0.0
    n_events = 0
    t0 = time.perf_counter()
    for n in names:
        go(n)
    end = sim.now + sim_seconds
    while sim.now < end:
        t_start = sim.now
        moving = sum(1 for n in names if sim.state(n).moving)
        until = min([end, *wake.values()])
        res = sim.advance_until(until, until_event=True, scan_period=scan_period)
        moving_time += moving * (sim.now - t_start)
        rays += res.scans.n_rays
        if read_cells:
            owner = np.array([index[r] for r in res.scans.robots], dtype=np.intp)
            cells, at, hits, hit_at = res.scans.collect(owner, seen, hit)
            for i in range(len(names)):  # each robot's release: its distinct cells, sorted
                free_out, hit_out = hand_out(seen[i], hit[i], cells[at[i] : at[i + 1]],
                                             hits[hit_at[i] : hit_at[i + 1]])  # fmt: skip
                cells_out += free_out.size + hit_out.size
            covered = sim.coverage().seen_m2
        n_events += len(res.events)
        for ev in res.events:
            if ev.kind is EventKind.PATH_DONE:
                go(ev.robot)
            else:
                wake[ev.robot] = sim.now + 1.0
        for n, t in list(wake.items()):
            if t <= sim.now:
                del wake[n]
                p = sim.pose(n)
                sim.command(n, FollowPath(_resume(leg_start[n], current[n], p.x, p.y)))
    wall = time.perf_counter() - t0
    if read_cells and not (cells_out > 0 and covered > 0):
        raise RuntimeError("the benchmark's scans saw no cells")
    return wall, moving_time / (4 * sim_seconds), rays, n_events


def bench_physics(
    world: World, *, sim_seconds: float = 200.0, seed: int = 0, repeats: int = 2
) -> dict[str, float]:
    """Sim seconds per wall second (best of ``repeats``), with 10 Hz scans and without (10×
    longer)."""
    out: dict[str, float] = {}
    runs = [_run_team(world, sim_seconds, 0.1, seed) for _ in range(repeats)]
    wall, moving, rays, events = min(runs)
    out["physics_sim_s_per_wall_s"] = sim_seconds / wall
    out["physics_moving_fraction"] = moving
    out["physics_rays_per_sim_s"] = rays / sim_seconds
    out["physics_events_per_sim_s"] = events / sim_seconds
    runs = [_run_team(world, sim_seconds, 0.1, seed, read_cells=True) for _ in range(repeats)]
    out["physics_with_cells_sim_s_per_wall_s"] = sim_seconds / min(runs)[0]
    runs = [_run_team(world, sim_seconds * 10, None, seed) for _ in range(repeats)]
    wall0, moving0, _, events0 = min(runs)
    out["physics_only_sim_s_per_wall_s"] = sim_seconds * 10 / wall0
    out["physics_only_moving_fraction"] = moving0
    out["physics_only_events_per_sim_s"] = events0 / (sim_seconds * 10)
    return out


def run(*, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """All world benchmarks as one JSON-able dict."""
    world = generate_world(obstacle_density=0.10, bog_fraction=0.05, seed=seed)
    probe = Sim(world)
    probe.add_robot(RobotSpec("x"))
    table = ScanTable(world.occupied, world.cell_size, probe.config.scan_bins,
                      RobotSpec("x").sensor_range_m)  # fmt: skip
    t0 = time.perf_counter()
    table.build_all()
    build_s = time.perf_counter() - t0
    res: dict[str, Any] = {
        "world": {"rows": world.rows, "cols": world.cols, "obstacles": 0.10, "bog": 0.05},
        "scanner": {
            "rays_per_scan": int(RobotSpec("x").ray_offsets().size),
            "range_m": RobotSpec("x").sensor_range_m,
            "model": probe.config.scan_model,
            "table_build_s": round(build_s, 3),
        },
    }
    res.update(bench_rays(world, seconds=0.2 if quick else 1.0, seed=seed))
    res.update(
        bench_physics(
            world, sim_seconds=20.0 if quick else 100.0, seed=seed, repeats=1 if quick else 5
        )
    )
    res["goals"] = {
        "rays_per_s": 1_000_000,
        "physics_sim_s_per_wall_s": 5_000,
        "physics_with_cells_sim_s_per_wall_s": 5_000,  # issue 18's figure
    }
    return res
