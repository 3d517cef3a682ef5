"""Frontier-driven coverage: an explorer with a toy line scanner covers its local world."""

from __future__ import annotations

import numpy as np
import pytest

from agents.exploration.astar import first_blocked_step
from agents.exploration.coverage import CoverageDone, CoverageGoal, next_goal
from agents.exploration.local_worlds import LocalWorlds
from agents.exploration.occupancy import CellState, OccupancyMap, connected_to
from tests.exploration.helpers import line_scan


def _truth() -> np.ndarray:
    t = np.zeros((30, 30), dtype=bool)
    t[12:17, 3:8] = True  # a solid block: its inside is never seen
    t[4, 0:7] = True  # a wall with a way round
    t[20:30, 15] = True
    t[2:6, 12:14] = True
    return t


def _explore(truth: np.ndarray, worlds: LocalWorlds, world: int, pose: tuple[int, int],
             occ: OccupancyMap, range_cells: int = 6) -> tuple[CoverageDone, int]:
    steps = 0
    occ.update_scan(*line_scan(truth, pose, range_cells))
    for _ in range(500):
        step = next_goal(occ.states(), worlds, world, pose)
        if isinstance(step, CoverageDone):
            return step, steps
        assert isinstance(step, CoverageGoal)
        assert worlds.worlds[world].contains(step.cell)
        assert occ.state(step.cell) is CellState.UNKNOWN
        for k, cell in enumerate(step.path.cells[1:], start=1):
            if truth[cell]:  # bumped into an obstacle the map did not show yet
                occ.update_scan([], [], [cell[0]], [cell[1]])
                break
            pose = cell
            steps += 1
            occ.update_scan(*line_scan(truth, pose, range_cells))
            if occ.state(step.cell) is not CellState.UNKNOWN:
                break
            if first_blocked_step(occ.blocked_mask(), step.path, k) >= 0:
                break  # replan: the unknown-cell policy
    raise AssertionError("coverage did not finish")


def test_covers_its_local_world_and_finishes() -> None:
    truth = _truth()
    worlds = LocalWorlds.with_side((30, 30), 0.1, 15)  # 2 x 2 local worlds
    occ = OccupancyMap((30, 30), 0.1, source="d1")
    done, steps = _explore(truth, worlds, world=2, pose=(25, 2), occ=occ)
    assert done.world == 2
    assert steps > 0
    tile = worlds.worlds[2]
    states = occ.states()
    # every cell of the tile reachable in the truth is now observed ...
    seed = np.zeros_like(truth)
    seed[25, 2] = True
    reach = connected_to(~truth, seed)
    view = (slice(tile.row0, tile.row1), slice(tile.col0, tile.col1))
    assert not (reach[view] & (states[view] == CellState.UNKNOWN)).any()
    # ... and only the inside of the solid block stays unknown (counted as unreachable)
    left = states[view] == CellState.UNKNOWN
    assert left.sum() == done.unreachable
    assert truth[view][left].all()
    assert worlds.unexplored_area_m2(states)[2] == 0.0
    # the mapping never marked a truly free cell occupied (noise-free scanner)
    assert not (occ.occupied_mask() & ~truth).any()


def test_done_at_once_when_nothing_unknown() -> None:
    worlds = LocalWorlds.with_side((10, 10), 0.1, 5)
    states = np.full((10, 10), CellState.FREE, dtype=np.int8)
    assert next_goal(states, worlds, 0, (1, 1)) == CoverageDone(world=0, unreachable=0)


def test_goal_is_the_nearest_unknown_cell() -> None:
    worlds = LocalWorlds.with_side((10, 10), 0.1, 5)
    states = np.full((10, 10), CellState.FREE, dtype=np.int8)
    states[0, 4] = states[4, 4] = CellState.UNKNOWN
    step = next_goal(states, worlds, 0, (3, 0))
    assert isinstance(step, CoverageGoal)
    assert step.cell == (4, 4) and step.path.cells[0] == (3, 0)
    assert step.path.length == pytest.approx(3 + np.sqrt(2))


def test_extra_blocked_cells_are_avoided() -> None:
    worlds = LocalWorlds.with_side((6, 6), 0.1, 6)
    states = np.full((6, 6), CellState.FREE, dtype=np.int8)
    states[0, 5] = CellState.UNKNOWN
    bog = np.zeros((6, 6), dtype=bool)
    bog[:, 3] = True  # no special drive: cannot cross the bog column
    step = next_goal(states, worlds, 0, (5, 0), extra_blocked=bog)
    assert step == CoverageDone(world=0, unreachable=1)
    with pytest.raises(ValueError, match="world"):
        next_goal(states, worlds, 3, (5, 0))
