"""Exact, vectorised ray casting on an occupancy grid (the line-scanning range sensor's core).

A ray from ``(x, y)`` metres at heading ``theta`` (see :mod:`worldsim.world` for the frame)
visits exactly the cells its segment passes through (Amanatides–Woo traversal).  Instead of
stepping cell by cell in a Python loop, every crossing of a vertical grid line and every
crossing of a horizontal grid line up to the maximum range is computed at once for all rays:
the ``i``-th vertical-line crossing happens at a parameter ``t`` that is an arithmetic
sequence, and the cell it enters is known in closed form (its row from ``y`` at ``t``).  A ray
stops at the first crossing that enters an occupied cell (a *hit*) or leaves the grid (no hit:
the grid edge is not an obstacle); the cells seen are the start cell plus every cell entered
before the stop, plus the hit cell.  Ties (a ray through a grid corner) check both cells that
touch the corner, so a ray never slips between two diagonal obstacle cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_FREE, _OBSTACLE, _OUTSIDE = 0, 1, 2
_HUGE = 1e30


@dataclass(frozen=True, slots=True, eq=False)
class RayHits:
    """Results for ``n`` rays.

    ``ranges`` are metres from the origin to the first obstacle, the grid edge or
    ``max_range``; ``hit`` is True where an obstacle stopped the ray, and ``hit_rows`` /
    ``hit_cols`` give that cell (−1 where no hit).  If cells were requested, ``seen_ray``,
    ``seen_rows`` and ``seen_cols`` list every cell each ray saw (free cells and its hit cell),
    ray by ray; a cell can appear for several rays.
    """

    ranges: FloatArray
    hit: BoolArray
    hit_rows: IntArray
    hit_cols: IntArray
    seen_ray: IntArray
    seen_rows: IntArray
    seen_cols: IntArray


class RayCaster:
    """Casts rays against one fixed occupancy grid with ``cell_size``-metre cells.

    Rays are processed in blocks of ``block`` crossings per axis; rays that have stopped drop
    out after each block, so short rays in cluttered worlds cost little.
    """

    def __init__(
        self, occupied: npt.NDArray[np.bool_], cell_size: float, *, block: int = 12
    ) -> None:
        if occupied.ndim != 2:
            raise ValueError(f"occupied must be 2-D, got shape {occupied.shape}")
        if not cell_size > 0:
            raise ValueError(f"cell_size must be positive metres, got {cell_size}")
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        self.rows, self.cols = (int(v) for v in occupied.shape)
        self.cell_size = float(cell_size)
        self.block = block
        self._occupied = np.asarray(occupied, dtype=np.bool_)
        self._pad = -1
        self._codes = np.zeros(0, dtype=np.uint8)
        self._stride = 0

    def _ensure_pad(self, pad: int) -> None:
        """Pad the code grid with ``pad`` outside cells per side so lookups need no clipping."""
        if pad <= self._pad:
            return
        pad = max(pad, 16)
        codes = np.full((self.rows + 2 * pad, self.cols + 2 * pad), _OUTSIDE, dtype=np.uint8)
        codes[pad:-pad, pad:-pad] = np.where(self._occupied, _OBSTACLE, _FREE)
        self._codes = codes.ravel()
        self._stride = self.cols + 2 * pad
        self._pad = pad

    def cast(
        self,
        x: FloatArray | float,
        y: FloatArray | float,
        theta: FloatArray | float,
        max_range: FloatArray | float,
        *,
        want_cells: bool = True,
        chunk: int = 32768,
    ) -> RayHits:
        """Cast ``n`` rays from ``(x[i], y[i])`` metres at headings ``theta[i]`` radians.

        ``max_range`` is metres (scalar or per ray).  All inputs broadcast to one length.
        Origins may lie anywhere (off the grid counts as outside: range 0, no hit).  Work is
        done ``chunk`` rays at a time (bounded memory, cache-friendly).
        """
        xa, ya, th, mr = (
            a.ravel()
            for a in np.broadcast_arrays(
                np.asarray(x, dtype=np.float64),
                np.asarray(y, dtype=np.float64),
                np.asarray(theta, dtype=np.float64),
                np.asarray(max_range, dtype=np.float64),
            )
        )
        n = xa.size
        if n and not (np.isfinite(xa).all() and np.isfinite(ya).all() and np.isfinite(th).all()):
            raise ValueError("ray origins and headings must be finite")
        if n and not (np.isfinite(mr).all() and (mr >= 0).all()):
            raise ValueError("max_range must be finite metres >= 0")
        if n <= chunk:
            return self._cast_chunk(xa, ya, th, mr, want_cells)
        parts = [
            self._cast_chunk(xa[i : i + chunk], ya[i : i + chunk], th[i : i + chunk],
                             mr[i : i + chunk], want_cells)
            for i in range(0, n, chunk)
        ]  # fmt: skip
        offs = np.repeat(np.arange(0, n, chunk), [p.seen_ray.size for p in parts])
        return RayHits(
            ranges=np.concatenate([p.ranges for p in parts]),
            hit=np.concatenate([p.hit for p in parts]),
            hit_rows=np.concatenate([p.hit_rows for p in parts]),
            hit_cols=np.concatenate([p.hit_cols for p in parts]),
            seen_ray=np.concatenate([p.seen_ray for p in parts]) + offs,
            seen_rows=np.concatenate([p.seen_rows for p in parts]),
            seen_cols=np.concatenate([p.seen_cols for p in parts]),
        )

    def _cast_chunk(
        self, xa: FloatArray, ya: FloatArray, th: FloatArray, mr: FloatArray, want_cells: bool
    ) -> RayHits:
        n = xa.size
        inv = 1.0 / self.cell_size
        gx, gy = xa * inv, ya * inv
        rng = mr * inv  # in cells
        m = math.ceil(float(rng.max(initial=0.0))) + 1
        # Origins far off the grid: clamp for indexing (they are outside anyway).
        gx = np.clip(gx, -1.0, self.cols + 0.5)
        gy = np.clip(gy, -1.0, self.rows + 0.5)
        # A ray takes at most ~2m steps, each one cell along one axis: pad for all of them.
        self._ensure_pad(2 * m + 4)
        pad, stride, codes = self._pad, self._stride, self._codes
        dx, dy = np.cos(th), np.sin(th)
        c0 = np.floor(gx).astype(np.intp)
        r0 = np.floor(gy).astype(np.intp)
        with np.errstate(divide="ignore", over="ignore"):
            # An axis-parallel ray never crosses the other lines: a huge finite step keeps the
            # arithmetic free of inf * 0 while putting those crossings beyond any range.
            tdx = np.minimum(1.0 / np.abs(dx), _HUGE)
            tdy = np.minimum(1.0 / np.abs(dy), _HUGE)
        fx, fy = gx - c0, gy - r0
        tx0 = np.where(dx >= 0, 1.0 - fx, fx) * tdx
        ty0 = np.where(dy >= 0, 1.0 - fy, fy) * tdy
        sx = np.where(dx >= 0, 1, -1).astype(np.intp)
        sy = np.where(dy >= 0, stride, -stride).astype(np.intp)
        # flat index of cell (r, c) is (r + pad) * stride + (c + pad)
        rowbase = (r0 + pad) * stride + pad  # + c + sy * (k + 1)
        start_flat = rowbase + c0
        start_code = codes[start_flat]

        t_end = np.where(start_code == _FREE, rng, 0.0)
        stop_flat = np.where(start_code == _FREE, -1, start_flat)
        stop_code = start_code.astype(np.intp)
        # Crossings within range per axis; the k-th crossing (merged order) is within range
        # iff k <= n_x + n_y, so the loop needs no time comparison.
        with np.errstate(invalid="ignore"):
            n_x = np.where(tx0 <= rng, np.floor((rng - tx0) / tdx) + 1, 0)
            n_y = np.where(ty0 <= rng, np.floor((rng - ty0) / tdy) + 1, 0)
        n_cross = (n_x + n_y).astype(np.intp)
        # rec[i, k]: flat index of the k-th cell ray i entered (column 0: its start), or -1.
        n_col = int(n_cross.max(initial=0)) + 1
        # Stored step-major (rec_t[k, i]) so each step writes one contiguous row.
        # Columns 0..last[i] of ray i are its cells (start, free cells, hit cell); the rest is
        # never read, so the array need not be initialised.
        rec_t = np.empty((n_col, n) if want_cells else (0, 0), dtype=np.int32)
        if want_cells:
            rec_t[0] = start_flat
        last = np.where(start_code == _FREE, n_cross, np.where(start_code == _OBSTACLE, 0, -1))
        step = 0
        # Iterative Amanatides-Woo over all live rays at once, compacting as rays stop.
        ids = np.flatnonzero((start_code == _FREE) & (n_cross > 0))
        flat = start_flat[ids]
        tmx, tmy = tx0[ids], ty0[ids]
        tdx_a, tdy_a = tdx[ids], tdy[ids]
        step_x_a, step_y_a = sx[ids], sy[ids]
        left = n_cross[ids]  # crossings still within range
        live = np.ones(ids.size, dtype=np.bool_)
        go_y = np.empty(ids.size, dtype=np.bool_)
        n_live = ids.size
        while n_live:
            go_x = tmx < tmy
            flat = flat + np.where(go_x, step_x_a, step_y_a)
            code = codes[flat]
            left -= 1
            step += 1
            free = code == _FREE
            if want_cells:
                rec_t[step, ids] = flat
            stop = ~free & live
            if stop.any():
                st = ids[stop]
                t_end[st] = np.minimum(tmx[stop], tmy[stop])
                stop_flat[st] = flat[stop]
                stop_code[st] = code[stop]
                last[st] = np.where(code[stop] == _OBSTACLE, step, step - 1)
            live &= free & (left > 0)
            np.add(tmx, tdx_a, out=tmx, where=go_x)
            np.logical_not(go_x, out=go_y)
            np.add(tmy, tdy_a, out=tmy, where=go_y)
            n_live = int(np.count_nonzero(live))
            if n_live < 0.75 * live.size:
                keep = np.flatnonzero(live)
                ids, flat, tmx, tmy = ids[keep], flat[keep], tmx[keep], tmy[keep]
                tdx_a, tdy_a, left = tdx_a[keep], tdy_a[keep], left[keep]
                step_x_a, step_y_a = step_x_a[keep], step_y_a[keep]
                live = np.ones(keep.size, dtype=np.bool_)
                go_y = np.empty(keep.size, dtype=np.bool_)

        hit = stop_code == _OBSTACLE
        ranges = t_end * self.cell_size
        hit_flat = np.where(hit, stop_flat, 0)
        hit_rows = np.where(hit, hit_flat // stride - pad, -1)
        hit_cols = np.where(hit, hit_flat % stride - pad, -1)
        empty = np.zeros(0, dtype=np.intp)
        if not want_cells:
            return RayHits(ranges, hit, hit_rows, hit_cols, empty, empty, empty)
        valid = np.arange(n_col)[None, :] <= last[:, None]
        seen_ray, col = np.nonzero(valid)  # row-major: grouped by ray, in ray order
        seen_flat = rec_t[col, seen_ray].astype(np.intp)
        return RayHits(
            ranges=ranges,
            hit=hit,
            hit_rows=hit_rows,
            hit_cols=hit_cols,
            seen_ray=seen_ray,
            seen_rows=seen_flat // stride - pad,
            seen_cols=seen_flat % stride - pad,
        )
