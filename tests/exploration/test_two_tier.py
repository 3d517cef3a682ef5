"""Two-tier A*: valid paths, never shorter than flat A*, found exactly when flat finds one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.exploration.astar import GridPath, NoPath, astar, step_error
from agents.exploration.local_worlds import LocalWorlds
from agents.exploration.two_tier import TwoTierPath, TwoTierPlanner
from tests.exploration.helpers import ARENA_MAP, ARENA_SCEN, needs_arena
from worldsim.formats import read_movingai_map, read_movingai_scen


def test_open_grid_route_and_length() -> None:
    blocked = np.zeros((30, 30), dtype=bool)
    planner = TwoTierPlanner(blocked, LocalWorlds.with_side((30, 30), 0.1, 10))
    res = planner.plan((1, 1), (28, 28))
    assert isinstance(res, TwoTierPath)
    assert res.route == (0, 4, 8)  # diagonal through the tiles
    assert not res.fell_back
    assert res.length == pytest.approx(27 * np.sqrt(2))  # optimal on open ground


def test_wall_forces_a_detour_through_the_gap() -> None:
    blocked = np.zeros((20, 20), dtype=bool)
    blocked[:, 10] = True
    blocked[18, 10] = False  # a gap at the bottom
    planner = TwoTierPlanner(blocked, LocalWorlds.with_side((20, 20), 0.1, 10))
    res = planner.plan((1, 1), (1, 18))
    assert isinstance(res, TwoTierPath)
    assert step_error(blocked, res.path.cells) is None
    assert (18, 10) in res.path.cells
    assert planner.compare_with_flat((1, 1), (1, 18)).ratio >= 1.0  # type: ignore[union-attr]


def test_unreachable_goal_is_no_path() -> None:
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[:, 5] = True
    planner = TwoTierPlanner(blocked, LocalWorlds.with_side((10, 10), 0.1, 5))
    assert isinstance(planner.plan((0, 0), (0, 9)), NoPath)
    assert isinstance(planner.compare_with_flat((0, 0), (0, 9)), NoPath)


@needs_arena
def test_arena_two_tier_vs_flat() -> None:
    grid = read_movingai_map(ARENA_MAP)
    planner = TwoTierPlanner(grid.blocked, LocalWorlds.with_side(grid.blocked.shape, 0.1, 7))
    ratios = []
    for s in read_movingai_scen(ARENA_SCEN):
        res = planner.plan(s.start, s.goal)
        assert isinstance(res, TwoTierPath)
        assert step_error(grid.blocked, res.path.cells) is None
        assert res.length >= s.optimal - 1e-4
        if s.optimal > 0:
            ratios.append(res.length / s.optimal)
    assert np.mean(ratios) < 1.05  # measured about 1.005 with 7-cell local worlds


@settings(max_examples=120, deadline=None)
@given(
    st.integers(4, 28), st.integers(4, 28), st.integers(2, 9),
    st.sampled_from([0.0, 0.1, 0.25, 0.4]), st.integers(0, 2**31), st.data(),
)
def test_two_tier_is_valid_and_never_shorter_than_flat(
    h: int, w: int, side: int, density: float, seed: int, data: st.DataObject
) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    start = (data.draw(st.integers(0, h - 1)), data.draw(st.integers(0, w - 1)))
    goal = (data.draw(st.integers(0, h - 1)), data.draw(st.integers(0, w - 1)))
    blocked[start] = blocked[goal] = False
    flat = astar(blocked, start, goal)
    two = TwoTierPlanner(blocked, LocalWorlds.with_side((h, w), 0.1, side)).plan(start, goal)
    if isinstance(flat, NoPath):
        assert isinstance(two, NoPath)
        return
    assert isinstance(flat, GridPath) and isinstance(two, TwoTierPath)
    assert step_error(blocked, two.path.cells) is None
    assert two.path.cells[0] == start and two.path.cells[-1] == goal
    assert two.length >= flat.length - 1e-9


def _crossable_by_moves(blocked: np.ndarray, worlds: LocalWorlds, a: int, b: int) -> bool:
    """The high level's edge by its definition: some legal grid move (a diagonal only
    with both orthogonal cells free) from a free cell of tile ``a`` into one of tile ``b``."""
    h, w = blocked.shape
    ta, tb = worlds.worlds[a], worlds.worlds[b]
    for r in range(ta.row0, ta.row1):
        for c in range(ta.col0, ta.col1):
            if blocked[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    r2, c2 = r + dr, c + dc
                    if not (dr or dc) or not (0 <= r2 < h and 0 <= c2 < w):
                        continue
                    if not tb.contains((r2, c2)) or blocked[r2, c2]:
                        continue
                    if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                        continue
                    return True
    return False


@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 30), st.integers(1, 30), st.integers(1, 9),
    st.sampled_from([0.0, 0.3, 0.6, 0.85, 1.0]), st.integers(0, 2**31),
)
def test_high_level_edges_are_the_crossable_borders(
    h: int, w: int, side: int, density: float, seed: int
) -> None:
    # the whole-row decision against the definition, move by move, on every pair of
    # neighbouring tiles (the last row and column of tiles often smaller)
    blocked = np.random.default_rng(seed).random((h, w)) < density
    worlds = LocalWorlds.with_side((h, w), 0.1, side)
    edges = TwoTierPlanner(blocked, worlds)._edges
    for a in range(len(worlds.worlds)):
        expected = tuple(b for b in worlds.neighbours[a]
                         if _crossable_by_moves(blocked, worlds, a, b))  # fmt: skip
        assert edges[a] == expected, (a, worlds.worlds[a])


def test_a_diagonal_border_needs_the_four_cells_at_the_corner() -> None:
    # 2 x 2 tiles of 3 cells: only the four cells around the grid point (3, 3) are free
    blocked = np.ones((6, 6), dtype=bool)
    blocked[2:4, 2:4] = False
    worlds = LocalWorlds.with_side((6, 6), 0.1, 3)
    edges = TwoTierPlanner(blocked, worlds)._edges
    assert edges == ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
    blocked[2, 3] = True  # one cell of the four blocked (tile 1's only free cell): the
    edges = TwoTierPlanner(blocked, worlds)._edges  # diagonals would cut its corner
    assert edges == ((2,), (), (0, 3), (2,))
