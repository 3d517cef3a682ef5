"""The grid scanner's per-ray kernels (worldsim.kernels.ray_bins, ray_ends behind
ScanTable.look) against the numpy expressions they replaced, bit for bit: random headings
of every magnitude the scanner hands them, random start cells, 8- and 16-bit tables, ranges
given per ray or as one number."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.worldsim.helpers import bit_equal
from worldsim.kernels import ray_bins
from worldsim.scantable import ScanTable


def test_ray_bins_match_the_numpy_expression() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        nb = int(rng.choice([180, 90, 360, 7]))
        n_scans = int(rng.integers(0, 12))
        per_scan = rng.integers(0, 100, n_scans).astype(np.intp)
        flat_scan = rng.integers(0, 384 * 384, n_scans).astype(np.intp)
        # headings plus offsets as the layout makes them: within a few turns, >= -2π
        raw = rng.uniform(-2 * math.pi, 4 * math.pi, int(per_scan.sum()))
        raw[rng.random(raw.size) < 0.1] = -2 * math.pi
        scale, shift = nb / (2 * math.pi), 2 * nb + 0.5
        bins, index = ray_bins(raw, scale, shift, nb, flat_scan, per_scan)
        want_bins = (raw * scale + shift).astype(np.intp) % nb
        want_index = np.repeat(flat_scan * nb, per_scan) + want_bins
        assert bit_equal(bins, want_bins) and bit_equal(index, want_index)


@pytest.mark.parametrize("range_m", [4.0, 15.0])  # 8-bit entries, then 16-bit ones
def test_look_matches_the_numpy_expression(range_m: float) -> None:
    rng = np.random.default_rng(int(range_m))
    occ = rng.random((120, 140)) < 0.12
    table = ScanTable(occ, 0.1, 180, range_m)
    assert table.edge == (128 if range_m == 4.0 else 1 << 15)
    for _ in range(60):
        n = int(rng.integers(0, 400))
        flat = rng.integers(0, occ.size, n).astype(np.intp)
        bins = rng.integers(0, 180, n).astype(np.intp)
        r_cells = rng.uniform(0.0, range_m / 0.1, n)
        n_in = np.array([table.n_within(float(r))[b] for r, b in zip(r_cells, bins, strict=True)],
                        dtype=np.intp)  # fmt: skip
        one = bool(rng.random() < 0.3)
        rc: np.ndarray | float = float(r_cells[0]) if one and n else r_cells
        code, t_end, hit = table.look(flat * 180 + bins, bins, n_in, rc)
        k = code & (table.edge - 1)
        stopped = k < n_in
        want_hit = stopped & (code < table.edge)
        want_t = np.where(stopped, table.t.ravel()[bins * (table.k_max + 1) + k], rc)
        assert bit_equal(t_end, want_t) and bit_equal(hit, want_hit)
