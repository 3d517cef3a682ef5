"""The grid scanner model equals the exact caster cast from the cell centre at the quantised
heading, ray by ray (ranges, hits, hit cells and every cell seen), and coverage recorded
lazily equals marking every scan's cells at once."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from worldsim.generate import generate_world
from worldsim.raycast import RayCaster
from worldsim.robots import Pose, RobotSpec
from worldsim.scantable import ScanTable, build_template
from worldsim.sim import Sim, SimConfig
from worldsim.world import World


def _table_vs_caster(occ: np.ndarray, n_bins: int, range_m: float, seed: int) -> None:
    cs = 0.1
    table = ScanTable(occ, cs, n_bins, range_m)
    caster = RayCaster(occ, cs)
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(~occ.ravel())
    n = 400
    flat = free[rng.integers(len(free), size=n)]
    bins = rng.integers(0, n_bins, size=n)
    # Odd multiples of 45° pass exactly through cell corners from a cell centre, where the
    # caster's choice of cell follows float rounding of its start; every other direction
    # a whole number of degrees (or the default 2° bins) has no such tie.
    eighth = bins * 8
    bins = np.where((eighth % n_bins == 0) & ((eighth // n_bins) % 2 == 1), 0, bins)
    r_m = rng.uniform(0.0, range_m, size=n)
    n_in = np.array([table.n_within(r / cs)[b] for r, b in zip(r_m, bins, strict=True)])
    code, t_end, hit = table.look(flat * n_bins + bins, bins, n_in, r_m / cs)
    rows, cols = flat // occ.shape[1], flat % occ.shape[1]
    want = caster.cast((cols + 0.5) * cs, (rows + 0.5) * cs, bins * 2 * math.pi / n_bins, r_m)
    np.testing.assert_allclose(t_end * cs, want.ranges, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(hit, want.hit)
    hr, hc = table.stop_cells(flat, bins, code)
    np.testing.assert_array_equal(hr[hit], want.hit_rows[hit])
    np.testing.assert_array_equal(hc[hit], want.hit_cols[hit])
    ray, sr, sc = table.cells(flat, bins, table.seen(code, n_in, hit))
    np.testing.assert_array_equal(ray, want.seen_ray)
    np.testing.assert_array_equal(sr, want.seen_rows)
    np.testing.assert_array_equal(sc, want.seen_cols)
    # The one-range fast path (a per-range look-up table) answers the same.
    one = float(r_m[0])
    lut = table.lut(one / cs)
    if lut is not None:
        n_one = table.n_within(one / cs)[bins]
        code1, t1, hit1 = table.look_lut(flat * n_bins + bins, bins, lut)
        code2, t2, hit2 = table.look(flat * n_bins + bins, bins, n_one, one / cs)
        np.testing.assert_array_equal(code1, code2)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(hit1, hit2)


def test_equals_the_exact_caster_on_a_generated_world() -> None:
    w = generate_world(size_m=9.6, obstacle_density=0.10, seed=4)
    _table_vs_caster(w.occupied, 180, 4.0, seed=0)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    density=st.floats(0.0, 0.4),
    n_bins=st.sampled_from([8, 36, 90, 180, 360]),
    range_m=st.floats(0.05, 3.0),
)
def test_equals_the_exact_caster_on_random_grids(
    seed: int, density: float, n_bins: int, range_m: float
) -> None:
    rng = np.random.default_rng(seed)
    occ = rng.random((int(rng.integers(3, 40)), int(rng.integers(3, 40)))) < density
    occ[0, 0] = False  # at least one free start cell
    _table_vs_caster(occ, n_bins, range_m, seed)


def test_template_is_a_prefix_whatever_the_range() -> None:
    long, short = build_template(0.3, 50.0), build_template(0.3, 7.5)
    k = short.t.size
    assert (long.dr[:k] == short.dr).all() and (long.dc[:k] == short.dc).all()
    assert short.t[-1] <= 7.5 < long.t[k]


@pytest.mark.parametrize("n_bins", [180, 72, 7])
def test_shared_counts_the_cells_a_bin_has_in_common_with_the_last(n_bins: int) -> None:
    """``shared[b]``: the leading cells of bin ``b``'s template equal to bin ``b - 1``'s,
    stopping at the first that differs or where either template ends."""
    table = ScanTable(np.zeros((60, 60), dtype=np.bool_), 0.1, n_bins, 2.5)
    for b in range(n_bins):
        a = table.templates[b - 1]
        t = table.templates[b]
        k = int(table.shared[b])
        assert k <= min(a.t.size, t.t.size)
        assert (a.dr[:k] == t.dr[:k]).all() and (a.dc[:k] == t.dc[:k]).all()
        if k < min(a.t.size, t.t.size):
            assert (a.dr[k], a.dc[k]) != (t.dr[k], t.dc[k])
    assert table.shared.min() >= 1  # every template starts in the ray's own cell
    assert table.shared.max() < table.length.min()  # no two bins alike


def test_table_refuses_a_range_beyond_its_own_and_huge_grids() -> None:
    table = ScanTable(np.zeros((5, 5), dtype=np.bool_), 0.1, 36, 1.0)
    with pytest.raises(ValueError, match="beyond"):
        table.n_within(11.0)
    with pytest.raises(ValueError, match="scan_model='exact'"):
        ScanTable(np.zeros((20_000, 20_000), dtype=np.bool_), 0.1, 180, 4.0)


def _world(seed: int) -> World:
    return generate_world(size_m=12.8, obstacle_density=0.08, seed=seed)


def test_sim_scan_is_the_exact_scan_from_the_cell_centre() -> None:
    w = _world(1)
    grid = Sim(w, SimConfig(scan_model="grid"))
    exact = Sim(w, SimConfig(scan_model="exact"))
    spec = RobotSpec("a", sensor_range_m=3.0)
    pose = grid.add_robot(spec)
    cs = w.cell_size
    r, c = int(pose.y // cs), int(pose.x // cs)
    step = 2 * math.pi / 180
    th = round(pose.theta / step) * step
    exact.add_robot(spec, Pose((c + 0.5) * cs, (r + 0.5) * cs, th))
    g, e = grid.scan("a"), exact.scan("a")
    np.testing.assert_allclose(np.cos(g.angles), np.cos(e.angles), atol=1e-9)
    np.testing.assert_allclose(g.ranges, e.ranges, atol=1e-9)
    np.testing.assert_array_equal(g.hit, e.hit)
    np.testing.assert_array_equal(g.cells_seen[0], e.cells_seen[0])
    np.testing.assert_array_equal(g.cells_seen[1], e.cells_seen[1])
    assert g.pose == pose  # the scan reports the body's true pose


def test_lazy_coverage_equals_marking_every_scan() -> None:
    w = _world(2)
    sim = Sim(w)
    names = ["a", "b", "c"]
    for n in names:
        sim.add_robot(RobotSpec(n, sensor_range_m=2.5 if n == "b" else 3.5))
    marked = np.zeros_like(w.occupied)
    sim.sensor_fault("c")
    for k in range(6):
        for n in names[:2]:
            p = sim.pose(n)
            sim.command(n, __import__("worldsim.robots", fromlist=["SetVelocity"]).SetVelocity(
                0.3 * math.cos(p.theta + k), 0.3 * math.sin(p.theta + k)))
        res = sim.advance_until(sim.now + 1.0, scan_period=0.25)
        marked[res.scans.seen_rows, res.scans.seen_cols] = True
        assert (sim.seen_mask() == marked).all()
    assert sim.coverage().seen_m2 == pytest.approx(
        float((marked & w.explorable).sum()) * w.cell_area_m2
    )


def test_a_cached_table_is_the_table_and_other_worlds_miss(tmp_path: Path) -> None:
    w = generate_world(size_m=4.0, obstacle_density=0.1, bog_fraction=0.0, seed=3)
    built = ScanTable(w.occupied, w.cell_size, 36, 1.5)
    built.build_all()
    cache = tmp_path / "cache"
    fresh = ScanTable(w.occupied, w.cell_size, 36, 1.5)
    assert not fresh.load(cache)  # nothing there yet
    path = fresh.save(cache)
    assert path.is_file() and not list(cache.glob("*.tmp.npy"))
    again = ScanTable(w.occupied, w.cell_size, 36, 1.5)
    assert again.load(cache)
    assert np.array_equal(again._first, built._first)
    # Cut short after its header: a miss.
    data = path.read_bytes()
    short = cache / "short"
    short.mkdir()
    (short / path.name).write_bytes(data[: len(data) // 2])
    assert not ScanTable(w.occupied, w.cell_size, 36, 1.5).load(short)
    # Another grid, range or bin count is another table.
    other = w.occupied.copy()
    other[0, 0] = not other[0, 0]
    assert not ScanTable(other, w.cell_size, 36, 1.5).load(cache)
    assert not ScanTable(w.occupied, w.cell_size, 36, 2.0).load(cache)
    assert not ScanTable(w.occupied, w.cell_size, 72, 1.5).load(cache)
    # A damaged file is a miss, not an error.
    path.write_bytes(b"not a table")
    assert not ScanTable(w.occupied, w.cell_size, 36, 1.5).load(cache)


def test_sim_prepare_with_a_cache_scans_as_without(tmp_path: Path) -> None:
    w = generate_world(size_m=4.0, obstacle_density=0.1, bog_fraction=0.0, seed=4)
    spec = RobotSpec("r", speed_mps=0.3, sensor_range_m=1.5, fov_rad=2 * math.pi)
    out = []
    for cache in (None, tmp_path, tmp_path):  # built, then stored, then loaded
        sim = Sim(w)
        sim.add_robot(spec, Pose(2.05, 2.05, 0.3))
        sim.prepare(cache=cache)
        out.append(sim.scan("r").ranges)
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])
