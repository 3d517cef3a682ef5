"""Occupancy mapping: update rule, patches and merge, explored area, ROS export, policy."""

from __future__ import annotations

from collections import deque

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.exploration.occupancy import (
    CellState,
    MapPatch,
    OccupancyMap,
    connected_to,
    reachable_unknown,
)

U, F, OCC = CellState.UNKNOWN, CellState.FREE, CellState.OCCUPIED


def test_update_rule_hit_and_free() -> None:
    m = OccupancyMap((3, 4), 0.1)
    assert (m.states() == U).all()
    n = m.update_scan([0, 0, 0], [0, 1, 2], [0], [3])
    assert n == 4
    assert m.state((0, 0)) is F and m.state((0, 3)) is OCC and m.state((1, 1)) is U
    # log-odds: free -1, hit +2
    assert m.logodds()[0, 0] == -1 and m.logodds()[0, 3] == 2


def test_revision_counts_changes_and_only_changes() -> None:
    m = OccupancyMap((3, 4), 0.1, source="a")
    r0 = m.revision
    m.states()
    m.take_patch()
    m.update_scan([], [], [], [])
    assert m.revision == r0  # reads, patches and empty scans change no cell
    m.update_scan([0], [0], [], [])
    assert m.revision > r0
    r1 = m.revision
    p = MapPatch("b", 1, (3, 4), (5,), (2,))
    assert m.merge(p) and m.revision > r1
    r2 = m.revision
    assert not m.merge(p) and m.revision == r2  # a duplicate merges nothing


def test_hit_wins_within_one_scan_and_duplicates_count_once() -> None:
    m = OccupancyMap((2, 2), 0.1)
    m.update_scan([0, 0, 0], [1, 1, 1], [0, 0], [1, 1])
    assert m.logodds()[0, 1] == 2  # one hit, the pass-throughs of the same scan ignored


def test_clamp_lets_a_wrong_hit_clear() -> None:
    m = OccupancyMap((1, 1), 0.1, clamp=8)
    for _ in range(10):
        m.update_scan([], [], [0], [0])
    assert m.logodds()[0, 0] == 8  # clamped
    for _ in range(8):
        m.update_scan([0], [0], [], [])
    assert m.state((0, 0)) is F  # 8 - 8 = 0: observed, not > 0


def test_explored_area_m2_and_ros_export() -> None:
    m = OccupancyMap((2, 3), 0.5)
    m.update_scan([0, 0], [0, 1], [1], [2])
    assert m.explored_area_m2() == pytest.approx(3 * 0.25)
    grid = m.to_occupancy_grid()
    assert (grid.width, grid.height, grid.resolution_m) == (3, 2, 0.5)
    assert grid.data == (0, 0, -1, -1, -1, 100)  # data[row * width + col]


def test_bad_scan_arguments_name_the_parameter() -> None:
    m = OccupancyMap((2, 2), 0.1)
    with pytest.raises(ValueError, match="hit"):
        m.update_scan([], [], [5], [0])
    with pytest.raises(ValueError, match="free_rows"):
        m.update_scan([0, 1], [0], [], [])
    with pytest.raises(ValueError, match="shape"):
        OccupancyMap((0, 2), 0.1)


def test_patch_round_trip_and_merge_is_idempotent() -> None:
    robot = OccupancyMap((3, 3), 0.1, source="daughter-1")
    robot.update_scan([1, 1], [0, 1], [1], [2])
    robot.update_scan([1], [1], [], [])
    patch = robot.take_patch()
    assert patch.source == "daughter-1" and patch.seq == 1
    assert dict(zip(patch.indices, patch.deltas, strict=True)) == {3: -1, 4: -2, 5: 2}
    assert (patch.indices.dtype, patch.deltas.dtype) == (np.int64, np.int32)
    assert not patch.indices.flags.writeable and not patch.deltas.flags.writeable
    assert robot.take_patch().is_empty  # nothing new since
    manager = OccupancyMap((3, 3), 0.1, source="manager")
    assert manager.merge(patch) is True
    assert manager.merge(patch) is False  # duplicate delivery: ignored
    assert (manager.states() == robot.states()).all()
    assert manager.take_patch().is_empty  # merged cells are not re-sent


def test_merge_fuses_two_robots() -> None:
    a = OccupancyMap((1, 2), 0.1, source="a")
    b = OccupancyMap((1, 2), 0.1, source="b")
    a.update_scan([], [], [0], [0])  # a saw a hit in (0,0): +2
    b.update_scan([0, 0], [0, 1], [], [])  # b passed through both: -1 each
    manager = OccupancyMap((1, 2), 0.1)
    manager.merge(a.take_patch())
    manager.merge(b.take_patch())
    assert manager.logodds().tolist() == [[1, -1]]  # +2 - 1, -1
    assert manager.states().tolist() == [[OCC, F]]
    with pytest.raises(ValueError, match="shape"):
        manager.merge(MapPatch("c", 1, (2, 2), (), ()))


def test_patch_validation() -> None:
    with pytest.raises(ValueError, match="length"):
        MapPatch("a", 1, (2, 2), (0, 1), (1,))
    with pytest.raises(ValueError, match="lie in"):
        MapPatch("a", 1, (2, 2), (4,), (1,))
    with pytest.raises(ValueError, match="unique"):
        MapPatch("a", 1, (2, 2), (1, 1), (1, 1))
    with pytest.raises(ValueError, match="unique"):
        MapPatch("a", 1, (2, 2), (3, 0, 3), (1, 1, 1))  # unsorted
    assert len(MapPatch("a", 1, (2, 2), (3, 0, 2), (1, 1, 1))) == 3  # unsorted, unique


def test_blocked_mask_policy() -> None:
    m = OccupancyMap((1, 3), 0.1)
    m.update_scan([0], [0], [0], [1])
    assert m.blocked_mask().tolist() == [[False, True, False]]  # unknown planned as free
    assert m.blocked_mask(unknown_blocked=True).tolist() == [[False, True, True]]


def test_reachable_unknown_skips_sealed_pockets() -> None:
    s = np.full((5, 5), F, dtype=np.int8)
    s[1:4, 1:4] = OCC
    s[2, 2] = U  # inside an obstacle: never observable
    s[0, 4] = U  # open unknown
    r = reachable_unknown(s)
    assert r[0, 4] and not r[2, 2]
    # nothing known and no seeds: everything unknown counts
    assert reachable_unknown(np.full((2, 2), U, dtype=np.int8)).all()


def test_diagonal_wall_does_not_leak() -> None:
    s = np.full((4, 4), U, dtype=np.int8)
    for k in range(4):
        s[k, 3 - k] = OCC  # an 8-connected diagonal wall of hits
    s[0, 0] = F
    r = reachable_unknown(s)
    assert r[1, 1] and not r[3, 3]


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 25), st.integers(1, 25), st.floats(0.0, 0.7), st.integers(0, 2**31))
def test_connected_to_matches_bfs(h: int, w: int, density: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    passable = rng.random((h, w)) >= density
    seeds = rng.random((h, w)) < 0.05
    ref = np.zeros((h, w), dtype=bool)
    q = deque((int(r), int(c)) for r, c in zip(*np.nonzero(seeds & passable), strict=True))
    for r, c in q:
        ref[r, c] = True
    while q:
        r, c = q.popleft()
        for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= rr < h and 0 <= cc < w and passable[rr, cc] and not ref[rr, cc]:
                ref[rr, cc] = True
                q.append((rr, cc))
    assert (connected_to(passable, seeds) == ref).all()


def test_connected_to_gives_the_components_scipy_labels() -> None:
    """The fill keeps what labelling the components (what it replaced) kept."""
    from scipy import ndimage

    rng = np.random.default_rng(5)
    passable = rng.random((384, 384)) >= 0.35
    seeds = rng.random((384, 384)) < 0.0005
    labels, n = ndimage.label(passable, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    keep = np.zeros(n + 1, dtype=bool)
    keep[labels[seeds & passable]] = True
    keep[0] = False
    assert (connected_to(passable, seeds) == keep[labels]).all()
    with pytest.raises(ValueError, match="one 2-D shape"):
        connected_to(passable, seeds[:3])


scan_cells = st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), max_size=20)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(scan_cells, scan_cells), min_size=1, max_size=6))
def test_never_occupied_unless_a_ray_ended_there(scans: list[tuple[list, list]]) -> None:
    m = OccupancyMap((8, 8), 0.1, source="r")
    ended: set[tuple[int, int]] = set()
    for free, hits in scans:
        m.update_scan([r for r, _ in free], [c for _, c in free],
                      [r for r, _ in hits], [c for _, c in hits])
        ended.update(hits)
    occupied = {(int(r), int(c)) for r, c in zip(*np.nonzero(m.occupied_mask()), strict=True)}
    assert occupied <= ended
    # and the same holds for a manager that merged the robot's patch
    manager = OccupancyMap((8, 8), 0.1)
    manager.merge(m.take_patch())
    occ2 = {(int(r), int(c)) for r, c in zip(*np.nonzero(manager.occupied_mask()), strict=True)}
    assert occ2 <= ended


def test_cell_states_follow_every_scan_and_patch_cell_by_cell() -> None:
    """The states the map keeps up to date as cells change are, after every scan and every
    merged patch, what the log-odds say: occupied where positive, else free where observed,
    else unknown (random scans with repeated and shared cells, on a robot's map and on a
    manager's merging two robots' patches with opposite evidence)."""
    rng = np.random.default_rng(3)
    shape = (30, 40)

    def derived(m: OccupancyMap) -> npt.NDArray[np.int8]:
        lo = m.logodds()
        return np.where(lo > 0, 100, np.where(m.unknown_mask(), -1, 0)).astype(np.int8)

    robots = [OccupancyMap(shape, 0.1, source=f"r{i}") for i in range(2)]
    manager = OccupancyMap(shape, 0.1, clamp=8)
    for _ in range(60):
        for m in robots:
            n_free, n_hit = int(rng.integers(0, 80)), int(rng.integers(0, 12))
            fr, fc = rng.integers(0, shape[0], n_free), rng.integers(0, shape[1], n_free)
            hr, hc = rng.integers(0, shape[0], n_hit), rng.integers(0, shape[1], n_hit)
            m.update_scan(fr, fc, hr, hc)
            assert (m.states() == derived(m)).all()
            if rng.random() < 0.3:
                patch = m.take_patch()
                want = manager.logodds().reshape(-1)
                want[patch.indices] = np.clip(want[patch.indices] + patch.deltas, -8, 8)
                manager.merge(patch)
                assert (manager.logodds().reshape(-1) == want).all()  # deltas, clamped
                assert (manager.states() == derived(manager)).all()
    assert {-1, 0, 100} <= set(np.unique(manager.states()).tolist())
    s = manager.states()
    s[:] = 100  # a copy: the map's own states are not changed through it
    assert (manager.states() == derived(manager)).all()

def test_states_of_a_scan_by_hand() -> None:
    m = OccupancyMap((40, 50), 0.1)
    m.update_scan([20, 20, 20], [30, 31, 32], [20], [40])
    s = m.states()
    assert s.shape == (40, 50) and s.dtype == np.int8
    assert s[20, 40] == OCC and s[20, 30] == F and s[0, 0] == U
    assert [m.state((r, c)) for r, c in ((20, 40), (20, 31), (0, 0))] == [OCC, F, U]


def _reachable_through_passable(s: np.ndarray, seeds: tuple[tuple[int, int], ...]) -> np.ndarray:
    """The definition: unknown cells joined through non-occupied cells to a free cell or a
    seed (the fill reachable_unknown used before it filled through unknown cells only)."""
    unknown, passable, reach = s == U, s != OCC, s == F
    for r, c in seeds:
        if 0 <= r < s.shape[0] and 0 <= c < s.shape[1] and passable[r, c]:
            reach[r, c] = True
    if not reach.any():
        return unknown.copy()
    out: np.ndarray = connected_to(passable, reach) & unknown
    return out


def test_reachable_unknown_is_the_fill_through_every_passable_cell() -> None:
    rng = np.random.default_rng(11)
    for _ in range(1500):
        h, w = (int(x) for x in rng.integers(1, 25, 2))
        s = rng.choice(np.array([U, F, OCC], np.int8), (h, w), p=rng.dirichlet([1, 1, 1]))
        seeds = tuple((int(rng.integers(-2, h + 2)), int(rng.integers(-2, w + 2)))
                      for _ in range(int(rng.integers(0, 3))))  # fmt: skip
        assert (reachable_unknown(s, seeds) == _reachable_through_passable(s, seeds)).all()


def test_reaches_more_than_is_the_count_of_the_whole_fill() -> None:
    from agents.exploration.occupancy import reaches_more_than

    rng = np.random.default_rng(5)
    for _ in range(400):
        h, w = (int(x) for x in rng.integers(1, 30, 2))
        passable = rng.random((h, w)) < rng.uniform(0.3, 1.0)
        seeds = rng.random((h, w)) < 0.02
        target = rng.random((h, w)) < rng.uniform(0.0, 0.8)
        n = int(np.count_nonzero(connected_to(passable, seeds) & target))
        for limit in (-3, -1, 0, n - 1, n, n + 1, n // 2):
            assert reaches_more_than(passable, seeds, target, limit) == (n > limit)
    with pytest.raises(ValueError, match="one 2-D shape"):
        reaches_more_than(np.ones((3, 3), bool), np.ones((3, 4), bool), np.ones((3, 3), bool), 1)


def test_grid_state_scalars_are_the_states_in_the_maps_dtype() -> None:
    """GRID_* (what whole-grid comparisons use instead of the enum's members, which numpy
    takes for int64 and so casts the grid first) are the same states as int8: comparing a
    map's grid with them gives the enum comparison's booleans, without promoting."""
    from agents.exploration.occupancy import GRID_FREE, GRID_OCCUPIED, GRID_UNKNOWN

    pairs = ((GRID_UNKNOWN, CellState.UNKNOWN), (GRID_FREE, CellState.FREE),
             (GRID_OCCUPIED, CellState.OCCUPIED))  # fmt: skip
    grid = np.random.default_rng(1).choice(np.array([-1, 0, 100], np.int8), size=(40, 50))
    for scalar, state in pairs:
        assert isinstance(scalar, np.int8) and int(scalar) == int(state)
        assert np.result_type(grid, scalar) == np.int8
        assert np.array_equal(grid == scalar, grid == state)
        assert np.array_equal(grid != scalar, grid != state)
