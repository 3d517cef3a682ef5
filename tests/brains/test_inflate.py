"""The footprint dilation the explorers and planners plan with (agents.brains.common.inflate),
against a hand-worked case and the whole-grid shift-and-OR it replaced; and the explorer's
incremental one (Inflater) against inflate on every grid of a changing map."""

from __future__ import annotations

import numpy as np
import pytest

from agents.brains.common import Inflater, clearance_cells, inflate


def _shifted_or(occupied: np.ndarray, offsets: tuple[tuple[int, int], ...],
                edge: bool) -> np.ndarray:  # fmt: skip
    h, w = occupied.shape
    k = max((max(abs(a), abs(b)) for a, b in offsets), default=0)
    pad = np.full((h + 2 * k, w + 2 * k), edge, dtype=bool)
    pad[k : k + h, k : k + w] = occupied
    out = np.zeros((h, w), dtype=bool)
    for dr, dc in offsets:
        out |= pad[k + dr : k + dr + h, k + dc : k + dc + w]
    return out


def test_a_cross_around_one_cell_and_the_border() -> None:
    occ = np.zeros((5, 6), dtype=bool)
    occ[2, 3] = True
    cross = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
    got = inflate(occ, cross, edge=False)
    want = np.zeros((5, 6), dtype=bool)
    want[[1, 2, 3, 2, 2], [3, 3, 3, 2, 4]] = True
    assert (got == want).all()
    with_edge = inflate(occ, cross)
    assert with_edge[0].all() and with_edge[-1].all()
    assert with_edge[:, 0].all() and with_edge[:, -1].all()
    assert not with_edge[1, 1]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("edge", [True, False])
def test_inflate_is_the_shifted_or(seed: int, edge: bool) -> None:
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 60)), int(rng.integers(1, 60))
    occ = rng.random((h, w)) < rng.uniform(0.0, 0.3)
    offsets = clearance_cells(float(rng.uniform(0.05, 0.4)), 0.1)
    assert (inflate(occ, offsets, edge=edge) == _shifted_or(occ, offsets, edge)).all()
    assert not inflate(occ, (), edge=edge).any()


@pytest.mark.parametrize("seed", range(4))
def test_the_incremental_inflation_equals_inflating_the_whole_grid_every_time(seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = 70, 90
    offsets = clearance_cells(0.2 + 0.1 * seed, 0.1)
    inflater = Inflater(offsets)
    occ = rng.random((h, w)) < 0.05
    for step in range(40):
        occ = occ.copy()
        kind = step % 4
        if kind == 0:  # a scan's worth of new obstacles in one spot
            r, c = rng.integers(0, h), rng.integers(0, w)
            occ[max(r - 4, 0):r + 4, max(c - 4, 0):c + 4] |= rng.random((8, 8))[
                : min(r + 4, h) - max(r - 4, 0), : min(c + 4, w) - max(c - 4, 0)] < 0.3
        elif kind == 1:  # obstacles cleared (seen free again), at the border too
            occ[rng.integers(0, h), :] = False
            occ[:, -1] = False
        elif kind == 2:  # two far-apart changes: a map merged from another robot
            occ[0, 0] = not occ[0, 0]
            occ[h - 1, w - 1] = not occ[h - 1, w - 1]
        # kind 3: nothing changed
        got = inflater(occ)
        assert (got == inflate(occ, offsets)).all(), f"step {step}"
        assert not got.flags.writeable
    with pytest.raises(ValueError):
        got[0, 0] = True  # the kept result cannot be written by a caller


def test_the_incremental_inflation_starts_afresh_on_another_shape() -> None:
    offsets = clearance_cells(0.2, 0.1)
    inflater = Inflater(offsets)
    a = np.zeros((20, 30), dtype=bool)
    a[5, 5] = True
    assert (inflater(a) == inflate(a, offsets)).all()
    b = np.zeros((31, 17), dtype=bool)
    b[30, 16] = True
    assert (inflater(b) == inflate(b, offsets)).all()
