"""Exact clearance of disc-shaped bodies swept along segments, against grid obstacles.

A body of radius ``R`` moving along segment ``AB`` is clear when no occupied cell's square (and
nothing outside the grid) comes closer than ``R`` to the segment.  The distance between a
segment and a square that it does not cross is the least of: each endpoint's distance to the
square and each square corner's distance to the segment.  If the segment crosses the square,
that least value is at most ``h√2`` (``h`` the half cell), so for ``R > h√2`` the test
"least value < R" is exact either way.  Smaller bodies are checked with radius
``effective_radius`` (0.75 cell), i.e. conservatively.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from worldsim.kernels import longest_segment, not_quickly_clear, segments_exact_clear

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def effective_radius(radius_m: float, cell_size: float) -> float:
    """The collision radius used for a body of ``radius_m`` on ``cell_size`` cells (metres)."""
    return max(radius_m, 0.75 * cell_size)


class Clearance:
    """Clearance queries against one occupancy grid (outside the grid counts as occupied)."""

    def __init__(self, occupied: npt.NDArray[np.bool_], cell_size: float, max_radius: float = 2.0):
        self.cell_size = float(cell_size)
        self.rows, self.cols = (int(v) for v in occupied.shape)
        self._occupied = np.asarray(occupied, dtype=np.bool_)
        self._pad = -1
        self._grid = np.zeros((0, 0), dtype=np.bool_)
        self._far: dict[float, npt.NDArray[np.bool_]] = {}
        self._ensure_pad(math.ceil(max_radius / cell_size) + 4)

    @property
    def pad(self) -> int:
        """Cells of padding around the grid in the frame of :meth:`far_mask`."""
        return self._pad

    def far_mask(self, dist_m: float) -> npt.NDArray[np.bool_]:
        """Cells (in the padded frame) whose centre is at least ``dist_m`` metres from every
        occupied square and from outside the grid (cached per distance)."""
        got = self._far.get(dist_m)
        if got is not None:
            return got
        cs = self.cell_size
        k = math.ceil(dist_m / cs + 0.5)
        self._ensure_pad(k + 4)
        g = self._grid
        near = np.zeros_like(g)
        for di in range(-k, k + 1):
            for dj in range(-k, k + 1):
                ex, ey = max(abs(dj) - 0.5, 0.0), max(abs(di) - 0.5, 0.0)
                if math.hypot(ex, ey) * cs >= dist_m:
                    continue
                # near[r, c] |= g[r + di, c + dj]
                src = g[max(di, 0) : g.shape[0] + min(di, 0), max(dj, 0) : g.shape[1] + min(dj, 0)]
                near[
                    max(-di, 0) : g.shape[0] + min(-di, 0), max(-dj, 0) : g.shape[1] + min(-dj, 0)
                ] |= src
        far: npt.NDArray[np.bool_] = ~near
        self._far[dist_m] = far
        return far

    def _ensure_pad(self, pad: int) -> None:
        if pad <= self._pad:
            return
        grid = np.ones((self.rows + 2 * pad, self.cols + 2 * pad), dtype=np.bool_)
        grid[pad:-pad, pad:-pad] = self._occupied
        self._grid = grid
        self._pad = pad
        self._far.clear()  # masks live in the padded frame

    def _quick_key(self, radius_m: float, seg_m: float) -> float:
        """The far-mask distance the quick accept uses for segments up to ``seg_m`` long."""
        cs = self.cell_size
        seg = math.ceil(seg_m / (cs / 2) - 1e-9) * (cs / 2)  # quantised: few cached masks
        return round(radius_m + cs * math.sqrt(0.5) + seg + 1e-9, 9)

    def warm(self, radius_m: float, seg_m: float) -> None:
        """Build the quick-accept mask for discs of ``radius_m`` on segments up to ``seg_m``
        now (per-world set-up) rather than on the first motion command."""
        self.far_mask(self._quick_key(radius_m, seg_m))

    def segments_clear(self, a: FloatArray, b: FloatArray, radius_m: float) -> BoolArray:
        """For segments ``a[i] → b[i]`` ((n, 2) arrays of (x, y) metres): is each one clear for
        a disc of ``radius_m`` metres?  Segments should be at most a few cells long."""
        a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
        b = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 2)
        n = a.shape[0]
        if n == 0:
            return np.zeros(0, dtype=np.bool_)
        clear = np.ones(n, dtype=np.bool_)
        # Quick accept: a segment no longer than ``seg`` whose start cell is far from everything
        # cannot come within radius_m of an obstacle (the start is within h√2 of its centre).
        far = self.far_mask(self._quick_key(radius_m, longest_segment(a, b)))
        todo = not_quickly_clear(a, far, self._pad, self.cell_size)
        if todo.size == 0:
            return clear
        clear[todo] = self._exact(a[todo], b[todo], radius_m)
        return clear

    def _exact(self, a: FloatArray, b: FloatArray, radius_m: float) -> BoolArray:
        """The exact test (module docstring) of each segment against the occupied squares
        in its window of cells (:func:`worldsim.kernels.segments_exact_clear`)."""
        lo = np.minimum(a, b) - radius_m
        hi = np.maximum(a, b) + radius_m
        k = math.ceil(float(np.max(hi - lo)) / self.cell_size) + 2
        self._ensure_pad(k + 2)
        return segments_exact_clear(self._grid, self._pad, self.rows, self.cols, k,
                                    self.cell_size, np.ascontiguousarray(a),
                                    np.ascontiguousarray(b), float(radius_m))  # fmt: skip

    def point_clear(self, x: float, y: float, radius_m: float) -> bool:
        """Is a disc of ``radius_m`` metres at ``(x, y)`` clear of obstacles and the grid edge?"""
        p = np.array([[x, y]], dtype=np.float64)
        return bool(self.segments_clear(p, p, radius_m)[0])
