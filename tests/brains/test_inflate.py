"""The footprint dilation the explorers and planners plan with (agents.brains.common.inflate),
against a hand-worked case and the whole-grid shift-and-OR it replaced."""

from __future__ import annotations

import numpy as np
import pytest

from agents.brains.common import clearance_cells, inflate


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
