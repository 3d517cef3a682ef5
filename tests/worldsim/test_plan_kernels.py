"""A motion command's plan on compiled kernels (worldsim.kernels: densify_path,
longest_segment, not_quickly_clear, plan_segments) against the numpy they replaced, bit for
bit, on random polylines with the awkward cases in them (repeated points, one point, legs
shorter and much longer than the step, starts off the grid, bog under midpoints); and a
plan by hand."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from tests.worldsim.helpers import bit_equal
from worldsim.geometry import Clearance
from worldsim.kernels import longest_segment, not_quickly_clear, plan_segments
from worldsim.motion import densify
from worldsim.scanning import cell_index

F = npt.NDArray[np.float64]


def _numpy_densify(corners: F, ds: float) -> F:
    """densify as it was before it was compiled (the reference)."""
    d = corners[1:] - corners[:-1]
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / ds)).astype(np.intp)
    leg = np.repeat(np.arange(n.size), n)
    first = np.repeat(np.cumsum(n) - n, n)
    f = ((np.arange(leg.size) - first + 1) / n[leg])[:, None]
    pts = corners[leg] + f * d[leg]
    pts[np.cumsum(n) - 1] = corners[1:]
    out: F = np.concatenate([corners[:1], pts], axis=0)
    return out


def _numpy_quick_todo(c: Clearance, a: F, b: F, radius_m: float) -> npt.NDArray[np.intp]:
    """The segments Clearance.segments_clear tested exactly, as it chose them before."""
    cs = c.cell_size
    seg = float(np.max(np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])))
    far = c.far_mask(c._quick_key(radius_m, seg))
    pad = c.pad
    ra = np.floor(a[:, 1] / cs).astype(np.intp) + pad
    ca = np.floor(a[:, 0] / cs).astype(np.intp) + pad
    inside = (ra >= 0) & (ra < far.shape[0]) & (ca >= 0) & (ca < far.shape[1])
    quick = np.zeros(a.shape[0], dtype=np.bool_)
    quick[inside] = far[ra[inside], ca[inside]]
    return np.flatnonzero(~quick)


def _numpy_segments(xy: F, bog: npt.NDArray[np.bool_], cs: float, factor: float,
                    on_terrain: bool) -> tuple[F, F, F, F]:  # fmt: skip
    """Sim._start_plan's samples, lengths, headings and terrain as numpy computed them."""
    d = xy[1:] - xy[:-1]
    seg_len = np.hypot(d[:, 0], d[:, 1])
    keep = seg_len > 0
    if not keep.all():
        xy = np.concatenate([xy[:1], xy[1:][keep]], axis=0)
        d = xy[1:] - xy[:-1]
        seg_len = np.hypot(d[:, 0], d[:, 1])
    theta = np.arctan2(d[:, 1], d[:, 0])
    mid = (xy[:-1] + xy[1:]) / 2.0
    terrain = np.ones(seg_len.size, dtype=np.float64)
    if on_terrain and seg_len.size:
        r = cell_index(mid[:, 1] / cs, bog.shape[0])
        c = cell_index(mid[:, 0] / cs, bog.shape[1])
        terrain[bog[r, c]] = factor
    return xy, seg_len, theta, terrain


def _polyline(rng: np.random.Generator, size_m: float) -> F:
    """Random corners: some repeated, some legs tiny, some long; one corner sometimes."""
    m = int(rng.integers(1, 9))
    pts = rng.uniform(-0.5, size_m + 0.5, size=(m, 2))
    if rng.random() < 0.5:
        steps = rng.normal(0.0, rng.choice([0.001, 0.05, 0.4, 3.0]), size=(m, 2))
        pts = pts[0] + np.cumsum(steps, axis=0)
    for i in range(1, m):
        if rng.random() < 0.2:
            pts[i] = pts[i - 1]  # a repeated corner: a zero-length leg
    return np.ascontiguousarray(pts)



def test_densify_matches_the_numpy_it_replaced() -> None:
    rng = np.random.default_rng(5)
    for _ in range(3000):
        corners = _polyline(rng, 10.0)
        ds = float(rng.choice([0.05, 0.025, 0.1, 0.0333]))
        assert bit_equal(densify(corners, ds), _numpy_densify(corners, ds))


def test_densify_by_hand() -> None:
    """One leg of 0.25 m at steps of 0.1 m: three steps of a third each, the corner exact."""
    got = densify(np.array([[1.0, 2.0], [1.25, 2.0], [1.25, 2.0]]), 0.1)
    want = np.array([[1.0, 2.0], [1.0 + 0.25 / 3, 2.0], [1.0 + 2 / 3 * 0.25, 2.0],
                     [1.25, 2.0], [1.25, 2.0]])  # fmt: skip
    assert np.allclose(got, want, rtol=0, atol=1e-15)
    assert got[3].tolist() == [1.25, 2.0] and got.shape == (5, 2)
    assert densify(np.array([[3.0, 4.0]]), 0.1).tolist() == [[3.0, 4.0]]


def test_quick_accept_chooses_the_segments_it_chose_before() -> None:
    """Which segments go to the exact test, and the whole answer, as before: random worlds,
    segments from densified polylines (starts off the grid included) and random radii."""
    rng = np.random.default_rng(9)
    for trial in range(40):
        occ = rng.random((60, 80)) < rng.choice([0.0, 0.02, 0.1, 0.3])
        c = Clearance(occ, 0.1)
        for _ in range(40):
            xy = densify(_polyline(rng, 8.0), 0.05)
            if xy.shape[0] < 2:
                continue
            a, b = xy[:-1], xy[1:]
            radius = float(rng.choice([0.05, 0.15, 0.25, 0.4]))
            seg = longest_segment(a, b)
            assert seg == float(np.max(np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])))
            far = c.far_mask(c._quick_key(radius, seg))
            todo = not_quickly_clear(a, far, c.pad, c.cell_size)
            assert bit_equal(todo, _numpy_quick_todo(c, a, b, radius)), trial
            clear = c.segments_clear(a, b, radius)
            want = np.ones(a.shape[0], np.bool_)
            if todo.size:
                want[todo] = c._exact(a[todo], b[todo], radius)
            assert bit_equal(clear, want)


def test_plan_segments_match_the_numpy_they_replaced() -> None:
    rng = np.random.default_rng(13)
    bog = rng.random((50, 70)) < 0.3
    for _ in range(3000):
        xy = densify(_polyline(rng, 6.0), float(rng.choice([0.05, 0.1])))
        if rng.random() < 0.3:  # repeated samples inside a leg too
            xy = np.repeat(xy, rng.integers(1, 3, size=xy.shape[0]), axis=0)
        on = bool(rng.random() < 0.8)
        pts, seg_len, dx, dy, terrain = plan_segments(xy, bog, 0.1, 0.4, on)
        w_xy, w_len, w_theta, w_terrain = _numpy_segments(xy, bog, 0.1, 0.4, on)
        assert bit_equal(pts, w_xy) and bit_equal(seg_len, w_len) and bit_equal(terrain, w_terrain)
        assert bit_equal(np.arctan2(dy, dx), w_theta)


def test_plan_segments_by_hand() -> None:
    """Four samples, one repeated: two segments; the second's midpoint in a bog cell."""
    bog = np.zeros((10, 10), np.bool_)
    bog[0, 2] = True  # cell (row 0, col 2): x 0.2-0.3, y 0-0.1
    xy = np.array([[0.05, 0.05], [0.15, 0.05], [0.15, 0.05], [0.35, 0.05]])
    pts, seg_len, dx, dy, terrain = plan_segments(xy, bog, 0.1, 0.5, True)
    assert pts.tolist() == [[0.05, 0.05], [0.15, 0.05], [0.35, 0.05]]
    assert np.allclose(seg_len, [0.1, 0.2]) and np.allclose(dx, [0.1, 0.2])
    assert np.allclose(dy, 0.0)
    assert terrain.tolist() == [1.0, 0.5]  # midpoint x = 0.25: the bog cell
    assert plan_segments(xy, bog, 0.1, 0.5, False)[4].tolist() == [1.0, 1.0]  # tracked
    one = plan_segments(xy[:1], bog, 0.1, 0.5, True)
    assert one[0].shape == (1, 2) and one[1].size == 0
    assert math.isclose(float(seg_len.sum()), 0.3)
