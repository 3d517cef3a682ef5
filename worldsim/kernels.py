"""Compiled kernels of the world's grid scans (numba, ``njit(cache=True)``).

* :func:`first_stops` looks entries up in the grid scan model's first-stop table
  (:class:`~worldsim.scantable.ScanTable`: per cell and direction, the index of the first
  template cell that is occupied or off the grid), computing those not yet known, and
  :func:`build_first` fills the whole table;
* :func:`ray_cells` lists every cell rays saw (a prefix of each ray's template);
* :func:`mark_rays` marks the same cells in a seen mask without listing them.

The compile cache is placed as :mod:`agents.exploration.kernels` places it (the two
packages never import each other): ``NUMBA_CACHE_DIR``, unless the environment names one,
is ``numba-cache/`` in ``sys.prefix`` (the project's ``.venv``), set before numba is
imported; ``scripts/setup-venv`` fills it with :func:`warm`.

Pure: numpy and numba only; no clock.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt

if "NUMBA_CACHE_DIR" not in os.environ and os.access(sys.prefix, os.W_OK):
    os.environ["NUMBA_CACHE_DIR"] = str(Path(sys.prefix) / "numba-cache")

import numba  # after the cache directory is chosen

_F = TypeVar("_F", bound=Callable[..., Any])

IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


def _jit(**options: Any) -> Callable[[_F], _F]:
    """``numba.njit(cache=True, **options)``, typed for mypy as keeping the signature."""
    return cast(Callable[[_F], _F], numba.njit(cache=True, **options))


@_jit()
def build_first(
    blocked: BoolArray,
    occ: BoolArray,
    pflat_of_cell: IntArray,
    doff: IntArray,
    length: IntArray,
    bins: IntArray,
    edge: int,
    first: npt.NDArray[Any],
) -> None:
    """``first[cell, b]`` for every cell and every ``b`` in ``bins``.

    ``blocked``/``occ``: the padded grid, flat (blocked: occupied or off the grid; occ:
    occupied); ``pflat_of_cell``: each grid cell's padded flat index; ``doff[b, k]``: the
    padded flat offset of template cell ``k`` of bin ``b``, ``length[b]`` its cells.  The
    entry is the first ``k`` whose cell is blocked, plus ``edge`` when that cell is off the
    grid, or ``length[b]`` when none is ("no stop").
    """
    for cell in range(pflat_of_cell.size):
        p = pflat_of_cell[cell]
        for j in range(bins.size):
            b = bins[j]
            n = length[b]
            v = n
            for k in range(n):
                q = p + doff[b, k]
                if blocked[q]:
                    v = k if occ[q] else k | edge
                    break
            first[cell, b] = v


@_jit()
def first_stops(
    first: npt.NDArray[Any],
    index: IntArray,
    n_bins: int,
    blocked: BoolArray,
    occ: BoolArray,
    pflat_of_cell: IntArray,
    doff: IntArray,
    length: IntArray,
    edge: int,
    unset: int,
) -> npt.NDArray[Any]:
    """The entries ``first[index]`` (flat: ``cell * n_bins + bin``), each computed as
    :func:`build_first` does and stored on its first look-up (``unset`` until then)."""
    out = np.empty(index.size, dtype=first.dtype)
    for i in range(index.size):
        j = index[i]
        v = first[j]
        if v == unset:
            cell = j // n_bins
            b = j % n_bins
            p = pflat_of_cell[cell]
            n = length[b]
            w = n
            for k in range(n):
                q = p + doff[b, k]
                if blocked[q]:
                    w = k if occ[q] else k | edge
                    break
            first[j] = w
            v = first[j]
        out[i] = v
    return out


@_jit()
def ray_cells(
    seen: BoolArray,
    mark: bool,
    flat: IntArray,
    bins: IntArray,
    last: IntArray,
    cols: int,
    dr: IntArray,
    dc: IntArray,
) -> tuple[IntArray, IntArray, IntArray]:
    """Every cell rays saw, grouped by ray in ray order: ray ``i`` from grid cell
    ``flat[i]`` (``row * cols + col``) in bin ``bins[i]`` saw its template cells
    ``0..last[i]`` (none if ``last[i] < 0``); ``dr[b, k]``, ``dc[b, k]``: template offsets.

    Returns ``(start, rows, cols)``: ray ``i``'s cells are ``start[i]:start[i + 1]``.  With
    ``mark``, each cell listed is also set in ``seen[row, col]``.
    """
    start = np.empty(flat.size + 1, dtype=np.intp)
    total = 0
    for i in range(flat.size):
        start[i] = total
        if last[i] >= 0:
            total += last[i] + 1
    start[flat.size] = total
    rows = np.empty(total, dtype=np.intp)
    cs = np.empty(total, dtype=np.intp)
    m = 0
    for i in range(flat.size):
        r0 = flat[i] // cols
        c0 = flat[i] % cols
        b = bins[i]
        for k in range(last[i] + 1):
            r = r0 + dr[b, k]
            c = c0 + dc[b, k]
            rows[m] = r
            cs[m] = c
            if mark:
                seen[r, c] = True
            m += 1
    return start, rows, cs


@_jit()
def mark_rays(
    seen: BoolArray,
    flat: IntArray,
    bins: IntArray,
    last: IntArray,
    cols: int,
    dr: IntArray,
    dc: IntArray,
) -> None:
    """Set ``seen[row, col]`` for every cell :func:`ray_cells` would list."""
    for i in range(flat.size):
        r0 = flat[i] // cols
        c0 = flat[i] % cols
        b = bins[i]
        for k in range(last[i] + 1):
            seen[r0 + dr[b, k], c0 + dc[b, k]] = True


def warm() -> None:
    """Compile (or load from the cache) every kernel for the world's argument types."""
    i = np.zeros(1, dtype=np.intp)
    d = np.zeros((1, 2), dtype=np.intp)
    b = np.zeros(4, dtype=np.bool_)
    for dtype in (np.uint8, np.uint16):
        t = np.zeros((1, 1), dtype=dtype)
        build_first(b, b, i, d, np.ones(1, np.intp), i, 128, t)
        first_stops(t.reshape(-1), i, 1, b, b, i, d, np.ones(1, np.intp), 128, 255)
    for mark in (True, False):
        ray_cells(np.zeros((1, 1), np.bool_), mark, i, i, i, 1, d, d)
    mark_rays(np.zeros((1, 1), np.bool_), i, i, i, 1, d, d)
