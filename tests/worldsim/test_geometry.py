"""Exact clearance of discs swept along segments (worldsim.geometry.Clearance) and the
scanner's ray layout for mixed bodies: the compiled kernels against the numpy they replaced;
clearance by hand too."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from tests.worldsim.helpers import bit_equal
from worldsim.geometry import Clearance


def _numpy_exact(c: Clearance, a: np.ndarray, b: np.ndarray, radius_m: float) -> np.ndarray:
    """The vectorised exact test as it was before it was compiled (the reference)."""
    n, cs = a.shape[0], c.cell_size
    lo, hi = np.minimum(a, b) - radius_m, np.maximum(a, b) + radius_m
    k = math.ceil(float(np.max(hi - lo)) / cs) + 2
    c._ensure_pad(k + 2)
    pad = c.pad
    c_lo = np.clip(np.floor(lo[:, 0] / cs).astype(np.intp), -pad, c.cols + pad - k)
    r_lo = np.clip(np.floor(lo[:, 1] / cs).astype(np.intp), -pad, c.rows + pad - k)
    off = np.arange(k, dtype=np.intp)
    occ = c._grid[r_lo[:, None, None] + off[None, :, None] + pad,
                  c_lo[:, None, None] + off[None, None, :] + pad]  # fmt: skip
    seg, wi, wj = np.nonzero(occ)
    clear = np.ones(n, dtype=np.bool_)
    if seg.size == 0:
        return clear
    h = cs / 2.0
    sq_x, sq_y = (c_lo[seg] + wj + 0.5) * cs, (r_lo[seg] + wi + 0.5) * cs
    ax, ay, bx, by = a[seg, 0], a[seg, 1], b[seg, 0], b[seg, 1]

    def point_square(px: npt.NDArray[np.float64], py: npt.NDArray[np.float64]) -> np.ndarray:
        ex = np.maximum(np.abs(px - sq_x) - h, 0.0)
        ey = np.maximum(np.abs(py - sq_y) - h, 0.0)
        return ex * ex + ey * ey

    best = np.minimum(point_square(ax, ay), point_square(bx, by))
    vx, vy = bx - ax, by - ay
    vv = vx * vx + vy * vy
    safe_vv = np.where(vv > 0, vv, 1.0)
    for sx in (-h, h):
        for sy in (-h, h):
            qx, qy = sq_x + sx, sq_y + sy
            t = np.clip(((qx - ax) * vx + (qy - ay) * vy) / safe_vv, 0.0, 1.0)
            t = np.where(vv > 0, t, 0.0)
            dx, dy = ax + t * vx - qx, ay + t * vy - qy
            best = np.minimum(best, dx * dx + dy * dy)
    clear[seg[best < radius_m * radius_m]] = False
    return clear


def test_compiled_exact_test_is_the_numpy_one_segment_by_segment() -> None:
    rng = np.random.default_rng(23)
    answers = set()
    for trial in range(60):
        rows, cols = int(rng.integers(8, 40)), int(rng.integers(8, 40))
        occupied = rng.random((rows, cols)) < float(rng.choice([0.02, 0.1, 0.3]))
        c = Clearance(occupied, 0.1)
        n = 400
        a = rng.uniform(-0.2, [cols * 0.1 + 0.2, rows * 0.1 + 0.2], size=(n, 2))
        step = rng.normal(0, 0.12, size=(n, 2))
        step[rng.random(n) < 0.1] = 0.0  # standing still: a point
        b = a + step
        radius = float(rng.choice([0.05, 0.2, 0.35]))
        got = c._exact(a, b, radius)
        want = _numpy_exact(c, a, b, radius)
        assert np.array_equal(got, want), trial
        answers |= set(got.tolist())
        # segments_clear (quick accept, then the exact test) agrees with it everywhere
        assert not (c.segments_clear(a, b, radius) & ~want).any()
    assert answers == {True, False}


def test_clearance_by_hand() -> None:
    occupied = np.zeros((10, 10), np.bool_)
    occupied[5, 5] = True  # the square [0.5, 0.6] × [0.5, 0.6]
    c = Clearance(occupied, 0.1)
    # passing 0.2 m below the square's lower edge: clear for 0.15, not for 0.25
    a, b = np.array([[0.2, 0.3]]), np.array([[0.8, 0.3]])  # (0.8 + 0.15 < 1: off the edge)
    assert c.segments_clear(a, b, 0.15).tolist() == [True]
    assert c.segments_clear(a, b, 0.25).tolist() == [False]
    # through the square (a radius above h√2, where the test is exact): blocked; near the
    # grid's edge: blocked (outside is occupied)
    assert c.segments_clear(np.array([[0.2, 0.55]]), np.array([[0.8, 0.55]]), 0.08).tolist() \
        == [False]  # fmt: skip
    assert not c.point_clear(0.05, 0.3, 0.1)
    assert c.point_clear(0.3, 0.3, 0.1)


def _numpy_lay_out(theta: np.ndarray, body: np.ndarray, per_body: np.ndarray,
                   offsets: np.ndarray, range_of_body: np.ndarray
                   ) -> tuple[np.ndarray, ...]:  # fmt: skip
    """The scanner's ray layout for mixed bodies as it was before it was compiled."""
    counts = per_body[body]
    ray_start = np.zeros(theta.size + 1, dtype=np.intp)
    np.cumsum(counts, out=ray_start[1:])
    scan_of_ray = np.repeat(np.arange(theta.size), counts)
    j = np.arange(scan_of_ray.size) - ray_start[scan_of_ray]
    body_of_ray = body[scan_of_ray]
    laid_out = theta[scan_of_ray] + offsets[body_of_ray, j]
    return (ray_start, np.diff(ray_start), body_of_ray, laid_out,
            np.repeat(range_of_body[body], counts))


def test_mixed_ray_layout_is_the_numpy_layout_bit_for_bit() -> None:
    """worldsim.kernels.lay_out_rays against the numpy layout it replaced: random batches of
    scans by bodies with different ray counts (some none: a failed sensor), headings and
    offsets of every magnitude — every array equal, bit for bit, with its dtype."""
    from worldsim.kernels import lay_out_rays

    rng = np.random.default_rng(17)
    for _ in range(500):
        n_bodies = int(rng.integers(1, 6))
        per_body = rng.integers(0, 40, n_bodies).astype(np.intp)
        offsets = np.zeros((n_bodies, max(int(per_body.max()), 1)))
        for b in range(n_bodies):
            offsets[b, : per_body[b]] = rng.uniform(-math.pi, math.pi, per_body[b])
        n = int(rng.integers(0, 30))
        theta = rng.uniform(-1e3, 1e3, n) * 10.0 ** rng.integers(-8, 1, n)
        body = rng.integers(0, n_bodies, n).astype(np.intp)
        ranges = rng.uniform(0.5, 8.0, n_bodies)
        for table in (per_body, offsets, ranges):
            table.flags.writeable = False  # as the scanner keeps them
        got = lay_out_rays(theta, body, per_body, offsets, ranges)
        want = _numpy_lay_out(theta, body, per_body, offsets, ranges)
        for g, w in zip(got, want, strict=True):
            assert bit_equal(g, w)
