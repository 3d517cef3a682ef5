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


def _jit(*signatures: Any, **options: Any) -> Callable[[_F], _F]:
    """``numba.njit(*signatures, cache=True, **options)``, typed for mypy as keeping the
    function's signature.  With ``signatures`` the kernel is compiled, or loaded from the
    cache, when this module is imported (the world's set-up), never during a run."""
    if signatures:
        return cast(Callable[[_F], _F], numba.njit(list(signatures), cache=True, **options))
    return cast(Callable[[_F], _F], numba.njit(cache=True, **options))


_t = numba.types
_b1 = _t.Array(_t.boolean, 1, "C")
_b2 = _t.Array(_t.boolean, 2, "C")
_i1 = _t.Array(_t.intp, 1, "C")
_i2 = _t.Array(_t.intp, 2, "C")
_u8_1, _u8_2 = _t.Array(_t.uint8, 1, "C"), _t.Array(_t.uint8, 2, "C")
_u16_1, _u16_2 = _t.Array(_t.uint16, 1, "C"), _t.Array(_t.uint16, 2, "C")
_int = _t.intp


@_jit(inline="always")
def _first_stop(p: int, b: int, blocked: BoolArray, occ: BoolArray, doff: IntArray,
                length: IntArray, edge: int) -> int:
    """The walk of template ``b`` from padded cell ``p``: the first ``k`` whose cell is
    blocked (``| edge`` when it is off the grid), or ``length[b]`` when none is."""
    n: int = length[b]
    for k in range(n):
        q = p + doff[b, k]
        if blocked[q]:
            return k if occ[q] else k | edge
    return n


@_jit(
    _t.void(_b1, _b1, _i1, _i2, _i1, _i1, _int, _u8_2),
    _t.void(_b1, _b1, _i1, _i2, _i1, _i1, _int, _u16_2),
)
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
            first[cell, b] = _first_stop(p, b, blocked, occ, doff, length, edge)


@_jit(
    _u8_1(_u8_1, _i1, _int, _b1, _b1, _i1, _i2, _i1, _int, _int),
    _u16_1(_u16_1, _i1, _int, _b1, _b1, _i1, _i2, _i1, _int, _int),
)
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
            b = j % n_bins
            first[j] = _first_stop(pflat_of_cell[j // n_bins], b, blocked, occ, doff, length,
                                   edge)
            v = first[j]
        out[i] = v
    return out


@_jit(_t.Tuple((_i1, _i1, _i1))(_b2, _t.boolean, _i1, _i1, _i1, _int, _i2, _i2))  # type: ignore[no-untyped-call]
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


@_jit(_t.void(_b2, _i1, _i1, _i1, _int, _i2, _i2))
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
    """Nothing left to do: the kernels were compiled, or loaded from the cache, when this
    module was imported (set-up calls it to say so)."""
