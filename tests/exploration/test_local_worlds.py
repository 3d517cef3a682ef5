"""Local worlds: the size rule, tiling, neighbourhood graph, unexplored area, bog flags."""

from __future__ import annotations

import numpy as np
import pytest

from agents.exploration.local_worlds import (
    LocalWorlds,
    WorkerCapabilities,
    local_world_side_cells,
)
from agents.exploration.occupancy import CellState

WORLD = (384, 384)  # 38.4 m x 38.4 m at 0.1 m


@pytest.mark.parametrize(
    ("range_m", "side", "tiles"),
    [
        # side_max = floor(sqrt2 * R / 0.1); snapped to the largest divisor of 384 below it
        (3.5, 48, 8),  # floor(49.5) = 49 -> 48: 8 x 8 local worlds of 4.8 m
        (4.0, 48, 8),  # floor(56.6) = 56 -> 48
        (5.0, 64, 6),  # floor(70.7) = 70 -> 64: 6 x 6 of 6.4 m
        (3.0, 32, 12),  # floor(42.4) = 42 -> 32 (>= 42 / 2)
    ],
)
def test_size_rule_sensor_bound(range_m: float, side: int, tiles: int) -> None:
    workers = [WorkerCapabilities(memory_kib=256, sensor_range_m=range_m)]
    assert local_world_side_cells(WORLD, 0.1, workers) == side
    lw = LocalWorlds.from_capabilities(WORLD, 0.1, workers)
    assert (lw.grid_rows, lw.grid_cols) == (tiles, tiles)
    assert len(lw) == tiles * tiles
    assert lw.side_m == pytest.approx(side * 0.1)


def test_size_rule_memory_bound_and_weakest_worker() -> None:
    # 2 KiB = 2048 cells -> isqrt 45 -> divisor 32; the 5 m laser would allow 70.
    workers = [
        WorkerCapabilities(memory_kib=300, sensor_range_m=5.0),
        WorkerCapabilities(memory_kib=2, sensor_range_m=5.0),
    ]
    assert local_world_side_cells(WORLD, 0.1, workers) == 32


def test_awkward_size_keeps_side_max_with_smaller_edge_tiles() -> None:
    # 49 x 49 (prime square): divisors 1, 7, 49; side_max 20 -> 7 < 10, so keep 20.
    workers = [WorkerCapabilities(memory_kib=1, sensor_range_m=2.0)]  # sqrt2*2/0.1 = 28.28
    assert local_world_side_cells((49, 49), 0.1, [WorkerCapabilities(1, 1.45)]) == 20
    lw = LocalWorlds.with_side((49, 49), 0.1, 20)
    assert (lw.grid_rows, lw.grid_cols) == (3, 3)
    assert lw.worlds[8].bounds == (40, 40, 49, 49)
    assert local_world_side_cells((49, 49), 0.1, workers) == 28


def test_neighbourhood_is_8_adjacent() -> None:
    lw = LocalWorlds.with_side((30, 30), 0.1, 10)  # 3 x 3 tiles, ids 0..8
    assert set(lw.neighbours[4]) == {0, 1, 2, 3, 5, 6, 7, 8}
    assert set(lw.neighbours[0]) == {1, 3, 4}
    assert lw.are_neighbours(2, 4) and not lw.are_neighbours(0, 8)
    assert lw.world_at((25, 11)) == 7
    assert lw.worlds[7].contains((25, 11))


def test_unexplored_area_counts_reachable_unknown_only() -> None:
    lw = LocalWorlds.with_side((4, 4), 0.5, 2)  # 4 tiles of 2 x 2 cells, 0.25 m² each
    s = np.full((4, 4), CellState.FREE, dtype=np.int8)
    s[0, 2:] = CellState.UNKNOWN  # tile 1: two open unknown cells -> 0.5 m²
    s[2:, 2:] = CellState.OCCUPIED
    s[3, 3] = CellState.UNKNOWN  # tile 3: a sealed pocket -> 0 m²
    assert lw.unexplored_area_m2(s) == (0.0, 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="shape"):
        lw.unexplored_area_m2(np.zeros((3, 3), dtype=np.int8))
    # Excluded cells are not counted, but unknown cells are still reached through them.
    s[1, :] = CellState.UNKNOWN  # a corridor of unknown from tile 0 into tile 1
    s[0, :2] = CellState.OCCUPIED
    excl = np.zeros((4, 4), dtype=np.bool_)
    excl[1, :] = True
    assert lw.unexplored_area_m2(s) == (0.5, 1.0, 0.0, 0.0)
    assert lw.unexplored_area_m2(s, exclude=excl) == (0.0, 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="exclude has shape"):
        lw.unexplored_area_m2(s, exclude=np.zeros((2, 2), dtype=np.bool_))


def test_needs_special_drive_from_bog_mask() -> None:
    lw = LocalWorlds.with_side((4, 4), 0.1, 2)
    bog = np.zeros((4, 4), dtype=bool)
    bog[3, 0] = True  # tile 2, 1 of 4 cells
    bog[0:2, 2:4] = True  # tile 1, all cells
    assert lw.needs_special_drive(bog) == (False, True, True, False)
    assert lw.needs_special_drive(bog, min_fraction=0.5) == (False, True, False, False)


def test_bad_capabilities() -> None:
    with pytest.raises(ValueError, match="sensor_range_m"):
        WorkerCapabilities(memory_kib=1, sensor_range_m=0)
    with pytest.raises(ValueError, match="workers"):
        local_world_side_cells(WORLD, 0.1, [])
