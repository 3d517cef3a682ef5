"""``ScanBatch.collect`` files the same cells as the batch's cell lists, each once."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from worldsim.generate import generate_world
from worldsim.robots import FollowPath, Pose, RobotSpec, ScanBatch, hand_out
from worldsim.sim import Sim, SimConfig

Cells = npt.NDArray[np.intp]


def _listed(batch: ScanBatch, k: int, cols: int) -> tuple[Cells, Cells]:
    """Scan ``k``'s seen and hit cells from the cell lists (flat, with repeats)."""
    a, b = int(batch.seen_start[k]), int(batch.seen_start[k + 1])
    seen = batch.seen_rows[a:b] * cols + batch.seen_cols[a:b]
    r0, r1 = int(batch.ray_start[k]), int(batch.ray_start[k + 1])
    h = batch.hit[r0:r1]
    hit = batch.hit_rows[r0:r1][h] * cols + batch.hit_cols[r0:r1][h]
    return seen, hit


def _sims(model: str, mixed: bool) -> tuple[Sim, Sim]:
    world = generate_world(12.8, seed=3, start=(6.4, 6.4), start_radius_m=2.0)
    out = []
    for _ in range(2):
        sim = Sim(world, SimConfig(scan_model=model, range_noise_std_m=0.01), seed=5)  # type: ignore[arg-type]
        for i, (x, y) in enumerate([(6.0, 6.0), (6.8, 6.0), (6.4, 6.8)]):
            sim.add_robot(RobotSpec(f"r{i}", sensor_range_m=3.0 + i * mixed), Pose(x, y))
        sim.prepare()
        out.append(sim)
    return out[0], out[1]


@pytest.mark.parametrize("mixed", [False, True])
@pytest.mark.parametrize("model", ["grid", "exact"])
def test_collect_matches_the_cell_lists(model: str, mixed: bool) -> None:
    """With one sensor range for all (the grid model's look-up table path) or several."""
    listing, collecting = _sims(model, mixed)
    world = listing.world
    cols, n = world.cols, world.rows * world.cols
    goals = [(2.0, 2.0), (10.5, 3.0), (3.0, 10.5)]
    for sim in (listing, collecting):
        for i, g in enumerate(goals):
            sim.command(f"r{i}", FollowPath((g,)))
    # r0 and r2 are owned (rows 1 and 0), r1 is nobody's
    row = {"r0": 1, "r2": 0}
    seen_m = np.zeros((2, n), np.bool_)
    hit_m = np.zeros((2, n), np.bool_)
    ref_seen = np.zeros((2, n), np.bool_)
    ref_hit = np.zeros((2, n), np.bool_)
    t = 0.0
    for step in range(12):
        t += 0.7
        a = listing.advance_until(t, scan_period=0.25).scans
        b = collecting.advance_until(t, scan_period=0.25).scans
        assert a.robots == b.robots and len(b) > 0
        owner = np.array([row.get(r, -1) for r in b.robots], dtype=np.intp)
        sc, so, hc, ho = b.collect(owner, seen_m, hit_m)
        for o in (0, 1):
            new_seen = sc[so[o] : so[o + 1]]
            new_hit = hc[ho[o] : ho[o + 1]]
            listed = [_listed(a, k, cols) for k in range(len(a)) if owner[k] == o]
            seen = np.concatenate([s for s, _ in listed] or [np.zeros(0, np.intp)])
            hit = np.concatenate([h for _, h in listed] or [np.zeros(0, np.intp)])
            want_seen = np.setdiff1d(seen, np.flatnonzero(ref_seen[o]))
            want_hit = np.setdiff1d(hit, np.flatnonzero(ref_hit[o]))
            assert np.array_equal(np.sort(new_seen), want_seen)  # each new cell once
            assert np.array_equal(np.sort(new_hit), want_hit)
            ref_seen[o, seen] = True
            ref_hit[o, hit] = True
        assert np.array_equal(seen_m, ref_seen) and np.array_equal(hit_m, ref_hit)
        if step % 3 == 0:  # coverage read between batches, or only at the end
            assert np.array_equal(listing.seen_mask(), collecting.seen_mask())
        if step == 5:  # the lists stay readable after a collect, and agree
            assert np.array_equal(b.seen_rows, a.seen_rows)
            assert np.array_equal(b.hit_cols, a.hit_cols)
    assert np.array_equal(listing.seen_mask(), collecting.seen_mask())
    assert ref_hit.any() and ref_seen.sum() > 1000


def test_collect_skips_repeated_scans_of_a_standing_robot_exactly() -> None:
    """A robot standing still takes the same scan again and again (collect_rays skips a
    scan with its owner's previous one's cell and rays): still the listed cells, once."""
    listing, collecting = _sims("grid", False)
    world = listing.world
    cols, n = world.cols, world.rows * world.cols
    for sim in (listing, collecting):
        sim.command("r1", FollowPath(((10.5, 3.0),)))  # r0 and r2 stand still
    a = listing.advance_until(2.0, scan_period=0.1).scans
    b = collecting.advance_until(2.0, scan_period=0.1).scans
    assert sum(1 for r in b.robots if r == "r0") >= 15
    owner = np.array([{"r0": 0, "r1": 1, "r2": 2}[r] for r in b.robots], dtype=np.intp)
    seen_m = np.zeros((3, n), np.bool_)
    hit_m = np.zeros((3, n), np.bool_)
    sc, so, hc, ho = b.collect(owner, seen_m, hit_m)
    for o in range(3):
        listed = [_listed(a, k, cols) for k in range(len(a)) if owner[k] == o]
        seen = np.unique(np.concatenate([s for s, _ in listed]))
        hit = np.unique(np.concatenate([h for _, h in listed]))
        assert np.array_equal(np.sort(sc[so[o] : so[o + 1]]), seen)
        assert np.array_equal(np.sort(hc[ho[o] : ho[o + 1]]), hit)
    assert np.array_equal(listing.seen_mask(), collecting.seen_mask())


def test_hand_out_gives_sorted_free_and_hit_cells_and_clears_the_rows() -> None:
    """A release: the seen cells that are not hit cells, and the hit cells, each sorted;
    the body's rows of the masks are left clear for the next release."""
    n = 50
    seen = np.zeros(n, np.bool_)
    hits = np.zeros(n, np.bool_)
    seen_cells = np.array([31, 4, 17, 9, 40, 2], dtype=np.intp)
    hit_cells = np.array([40, 9], dtype=np.intp)
    seen[seen_cells] = True
    hits[hit_cells] = True
    free, hit = hand_out(seen, hits, seen_cells, hit_cells)
    assert free.tolist() == [2, 4, 17, 31] and hit.tolist() == [9, 40]
    assert not seen.any() and not hits.any()
    none = np.zeros(0, np.intp)
    free, hit = hand_out(seen, hits, none, none)
    assert free.size == 0 and hit.size == 0


@pytest.mark.parametrize("model", ["grid", "exact"])
def test_collect_groups_each_owners_cells_in_ray_order(model: str) -> None:
    """Owner ``o``'s new cells are one slice, ``start[o]:start[o + 1]``, in the order its
    scans' rays first saw them (the cell lists' order, first sightings kept)."""
    listing, collecting = _sims(model, False)
    world = listing.world
    cols, n = world.cols, world.rows * world.cols
    for sim in (listing, collecting):
        sim.command("r0", FollowPath(((2.0, 2.0),)))
        sim.command("r2", FollowPath(((3.0, 10.5),)))
    a = listing.advance_until(1.5, scan_period=0.25).scans
    b = collecting.advance_until(1.5, scan_period=0.25).scans
    owner = np.array([{"r0": 2, "r1": -1, "r2": 0}[r] for r in b.robots], dtype=np.intp)
    seen_m = np.zeros((3, n), np.bool_)
    hit_m = np.zeros((3, n), np.bool_)
    sc, ss, hc, hs = b.collect(owner, seen_m, hit_m)
    assert ss.tolist()[0] == 0 and ss[-1] == sc.size and hs[-1] == hc.size
    assert ss[2] == ss[1]  # owner 1 has no scans: an empty slice
    for o in (0, 2):
        listed = [_listed(a, k, cols) for k in range(len(a)) if owner[k] == o]
        seen = np.concatenate([s for s, _ in listed])
        _, first = np.unique(seen, return_index=True)
        assert np.array_equal(sc[ss[o] : ss[o + 1]], seen[np.sort(first)])
        hit = np.concatenate([h for _, h in listed])
        _, first = np.unique(hit, return_index=True)
        assert np.array_equal(hc[hs[o] : hs[o + 1]], hit[np.sort(first)])
