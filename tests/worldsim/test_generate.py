"""Generated worlds: density, bog, start area, connectivity, seeds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.worldsim.helpers import bfs_reachable
from worldsim.generate import generate_world
from worldsim.world import reachable_from, start_area_mask


@pytest.mark.parametrize("density", [0.05, 0.10])
@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_density_within_half_a_percent(density: float, seed: int) -> None:
    w = generate_world(obstacle_density=density, bog_fraction=0.05, seed=seed)
    assert w.rows == w.cols == 384 and w.cell_size == 0.1
    assert abs(w.obstacle_fraction - density) <= 0.005
    assert abs(w.bog_fraction - 0.05) <= 0.005


def test_bog_only_on_free_cells_and_start_area_clear() -> None:
    w = generate_world(seed=3)
    assert not (w.bog & w.occupied).any()
    clear = start_area_mask(w.occupied.shape, w.cell_size, w.start, w.start_radius_m)
    assert clear.any()
    assert not (w.occupied & clear).any() and not (w.bog & clear).any()
    assert w.explorable[clear].all()


def test_no_bog_and_no_obstacles() -> None:
    w = generate_world(obstacle_density=0.0, bog_fraction=0.0, seed=1)
    assert not w.occupied.any() and not w.bog.any()
    assert w.explorable.all()
    assert w.explorable_area_m2 == pytest.approx(38.4 * 38.4)


def test_explorable_is_exactly_what_is_reachable_from_the_start() -> None:
    w = generate_world(size_m=12.0, obstacle_density=0.3, bog_fraction=0.0, seed=5)
    free = ~w.occupied
    seeds = start_area_mask(w.occupied.shape, w.cell_size, w.start, w.start_radius_m)
    ref = bfs_reachable(free, [(int(r), int(c)) for r, c in np.argwhere(seeds & free)])
    assert np.array_equal(w.explorable, ref)
    assert not (w.explorable & w.occupied).any()
    # at 30 % some free pockets are cut off, and they are excluded consistently
    assert w.free_area_m2 > w.explorable_area_m2


@settings(max_examples=60, deadline=None)
@given(
    grid=st.integers(2, 14).flatmap(
        lambda n: st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=1, max_size=9)
    ),
    seed_rc=st.tuples(st.integers(0, 8), st.integers(0, 13)),
)
def test_vectorised_flood_fill_matches_bfs(
    grid: list[list[bool]], seed_rc: tuple[int, int]
) -> None:
    free = np.array(grid, dtype=np.bool_)
    r, c = seed_rc[0] % free.shape[0], seed_rc[1] % free.shape[1]
    seeds = np.zeros_like(free)
    seeds[r, c] = True
    assert np.array_equal(reachable_from(free, seeds), bfs_reachable(free, [(r, c)]))


def test_same_seed_same_world_different_seed_different_world() -> None:
    a = generate_world(seed=11)
    b = generate_world(seed=11)
    c = generate_world(seed=12)
    assert np.array_equal(a.occupied, b.occupied) and np.array_equal(a.bog, b.bog)
    assert not np.array_equal(a.occupied, c.occupied)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"obstacle_density": -0.1},
        {"obstacle_density": 0.95},
        {"bog_fraction": 1.5},
        {"size_m": 0.0},
        {"size_m": 10.05, "cell_size": 0.1},
        {"cell_size": -1.0},
        {"obstacle_block_m": (1.0, 0.5)},
    ],
)
def test_bad_parameters_name_themselves(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError) as err:
        generate_world(seed=0, **kwargs)  # type: ignore[arg-type]
    assert any(k.split("_")[0] in str(err.value) for k in kwargs)


def test_coordinates_round_trip() -> None:
    w = generate_world(size_m=4.0, seed=0)
    assert w.world_to_cell(0.05, 0.05) == (0, 0)
    assert w.world_to_cell(0.15, 0.25) == (2, 1)  # (row from y, col from x)
    assert w.cell_to_world(2, 1) == pytest.approx((0.15, 0.25))
    for r, c in [(0, 0), (3, 7), (39, 39)]:
        assert w.world_to_cell(*w.cell_to_world(r, c)) == (r, c)
    assert w.width_m == pytest.approx(4.0) and w.height_m == pytest.approx(4.0)
    assert not w.in_bounds(-0.01, 1.0) and not w.in_bounds(1.0, 4.0)
