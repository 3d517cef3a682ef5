"""The exact ray caster: stops at obstacles, never sees through them, edges, corners."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from worldsim.generate import generate_world
from worldsim.raycast import RayCaster


def test_open_ray_runs_to_max_range() -> None:
    rc = RayCaster(np.zeros((50, 50), dtype=np.bool_), 0.1)
    h = rc.cast(np.array([1.05]), np.array([1.05]), np.array([0.0]), 2.0)
    assert h.ranges[0] == pytest.approx(2.0) and not h.hit[0]
    assert h.hit_rows[0] == -1
    # along row 10: cells (10, 10) .. (10, 30) inclusive
    assert h.seen_rows.tolist() == [10] * 21
    assert h.seen_cols.tolist() == list(range(10, 31))


def test_ray_stops_at_the_obstacle_face() -> None:
    occ = np.zeros((20, 20), dtype=np.bool_)
    occ[:, 12] = True  # a wall at x in [1.2, 1.3)
    rc = RayCaster(occ, 0.1)
    h = rc.cast(np.array([0.55]), np.array([0.55]), np.array([0.0]), 5.0)
    assert h.hit[0] and h.ranges[0] == pytest.approx(1.2 - 0.55)
    assert (h.hit_rows[0], h.hit_cols[0]) == (5, 12)
    assert h.seen_cols.max() == 12 and occ[h.seen_rows, h.seen_cols].sum() == 1
    # backwards (heading π) the same wall is behind: the ray reaches the grid edge, no hit
    b = rc.cast(np.array([0.55]), np.array([0.55]), np.array([math.pi]), 5.0)
    assert not b.hit[0] and b.ranges[0] == pytest.approx(0.55)


def test_no_slipping_between_diagonal_obstacles() -> None:
    occ = np.zeros((10, 10), dtype=np.bool_)
    occ[4, 5] = occ[5, 4] = True  # diagonal pair; the corner at (0.5, 0.5) is shared
    rc = RayCaster(occ, 0.1)
    # from the centre of (4, 4) at 45°: passes exactly through the shared corner
    h = rc.cast(np.array([0.45]), np.array([0.45]), np.array([math.pi / 4]), 3.0)
    assert h.hit[0] and h.ranges[0] == pytest.approx(math.hypot(0.05, 0.05))
    assert (int(h.hit_rows[0]), int(h.hit_cols[0])) in {(4, 5), (5, 4)}


def test_origin_inside_obstacle_or_outside() -> None:
    occ = np.zeros((10, 10), dtype=np.bool_)
    occ[2, 2] = True
    rc = RayCaster(occ, 0.1)
    h = rc.cast(np.array([0.25, -1.0]), np.array([0.25, 0.5]), np.array([0.0, 0.0]), 1.0)
    assert h.hit[0] and h.ranges[0] == 0.0 and (h.hit_rows[0], h.hit_cols[0]) == (2, 2)
    assert not h.hit[1] and h.ranges[1] == 0.0


def test_chunking_does_not_change_results() -> None:
    w = generate_world(size_m=9.6, seed=2)
    rng = np.random.default_rng(1)
    n = 3000
    x, y = rng.uniform(0, 9.6, n), rng.uniform(0, 9.6, n)
    th = rng.uniform(-math.pi, math.pi, n)
    rc = RayCaster(w.occupied, w.cell_size)
    a = rc.cast(x, y, th, 3.0)
    b = rc.cast(x, y, th, 3.0, chunk=257)
    for f in ("ranges", "hit", "hit_rows", "hit_cols", "seen_ray", "seen_rows", "seen_cols"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_bad_inputs() -> None:
    rc = RayCaster(np.zeros((4, 4), dtype=np.bool_), 0.1)
    with pytest.raises(ValueError, match="finite"):
        rc.cast(np.array([math.nan]), np.array([0.1]), np.array([0.0]), 1.0)
    with pytest.raises(ValueError, match="max_range"):
        rc.cast(np.array([0.1]), np.array([0.1]), np.array([0.0]), -1.0)


grids = st.integers(3, 16).flatmap(
    lambda n: st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=3, max_size=16)
)


@settings(max_examples=150, deadline=None)
@given(
    grid=grids,
    fx=st.floats(0.0, 0.999),
    fy=st.floats(0.0, 0.999),
    theta=st.floats(-math.pi, math.pi),
    max_range=st.floats(0.0, 3.0),
    snap=st.booleans(),
)
# y = 0.5 m sits on a cell boundary where 0.5 // 0.1 and floor(0.5 / 0.1) disagree (found in CI).
@example(grid=[[False] * 10] * 10, fx=0.0, fy=0.5, theta=0.0, max_range=0.0, snap=False)
def test_rays_stop_at_obstacles_and_never_see_through(
    grid: list[list[bool]], fx: float, fy: float, theta: float, max_range: float, snap: bool
) -> None:
    cs = 0.1
    occ = np.array(grid, dtype=np.bool_)
    rows, cols = occ.shape
    x, y = fx * cols * cs, fy * rows * cs
    if snap:  # cell centres and 45° multiples: the corner cases
        x = (math.floor(x / cs) + 0.5) * cs
        y = (math.floor(y / cs) + 0.5) * cs
        theta = round(theta / (math.pi / 4)) * (math.pi / 4)
    r0, c0 = math.floor(y / cs), math.floor(x / cs)  # the world convention (world_to_cell)
    if occ[r0, c0]:
        occ[r0, c0] = False
    rc = RayCaster(occ, cs)
    h = rc.cast(np.array([x]), np.array([y]), np.array([theta]), max_range)
    rng = float(h.ranges[0])
    assert 0.0 <= rng <= max_range + 1e-12
    dx, dy = math.cos(theta), math.sin(theta)
    # 1. nothing occupied strictly before the end of the ray (dense sampling of the segment)
    for t in np.linspace(0.0, rng, 400, endpoint=False)[1:]:
        px, py = x + t * dx, y + t * dy
        r, c = math.floor(py / cs), math.floor(px / cs)
        if 0 <= r < rows and 0 <= c < cols:
            # allow sampling right on a cell boundary to round either way
            if occ[r, c]:
                fr, fc = py / cs - r, px / cs - c
                assert min(fr, 1 - fr, fc, 1 - fc) < 1e-6, (t, r, c)
    # 2. a hit cell is occupied and touches the end point; otherwise the ray ran out
    end_x, end_y = x + rng * dx, y + rng * dy
    if h.hit[0]:
        r, c = int(h.hit_rows[0]), int(h.hit_cols[0])
        assert occ[r, c]
        assert c * cs - 1e-9 <= end_x <= (c + 1) * cs + 1e-9
        assert r * cs - 1e-9 <= end_y <= (r + 1) * cs + 1e-9
    else:
        on_edge = (
            end_x <= 1e-9 or end_y <= 1e-9
            or end_x >= cols * cs - 1e-9 or end_y >= rows * cs - 1e-9
        )  # fmt: skip
        assert math.isclose(rng, max_range, abs_tol=1e-9) or on_edge
    # 3. every seen cell is free except the hit cell, and cells are listed along the ray
    seen = list(zip(h.seen_rows.tolist(), h.seen_cols.tolist(), strict=True))
    assert seen[0] == (r0, c0)
    for r, c in seen[:-1] if h.hit[0] else seen:
        assert not occ[r, c]
    if h.hit[0]:
        assert seen[-1] == (int(h.hit_rows[0]), int(h.hit_cols[0]))
    for (ra, ca), (rb, cb) in itertools.pairwise(seen):
        assert abs(ra - rb) + abs(ca - cb) == 1  # 4-connected traversal
