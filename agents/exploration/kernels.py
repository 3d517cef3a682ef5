"""Compiled kernels for the robots' grid searches (numba, ``njit(cache=True)``).

One implementation per kernel: :class:`~agents.exploration.astar.GridPlanner` calls
:func:`grid_search` for A* (``plan``, ``plan_to_region``) and for Dijkstra (``nearest``, so
also the explorer's coverage goal).  The search is the one the module
:mod:`agents.exploration.astar` describes, step for step: the same moves in the same order
(:data:`~agents.exploration.grid.MOVES_8`, a diagonal only when both orthogonal cells are
free), the same float sums for ``g``, the same heap key (``f + eps * h`` for A*, ``g`` for
Dijkstra), ties on the key broken by the smaller padded cell index (what a heap of
``(key, index)`` tuples does), and the same heap bypass in A*.  So it returns the very paths
the pure-Python search returned; ``tests/exploration`` checks them against hand-worked cases,
an independent Dijkstra and the MovingAI optima.

The compile cache
    numba compiles a kernel on its first call (about a second) and, with ``cache=True``,
    stores the machine code for the next process.  The cache goes in
    ``NUMBA_CACHE_DIR``; unless the environment names one, this module sets it (before
    importing numba) to ``numba-cache/`` inside the Python environment running it
    (``sys.prefix``: the project's ``.venv``), which set-up owns and can write, so every
    agent process of a run loads the same compiled code instead of compiling its own.
    ``scripts/setup-venv`` fills it once: :func:`warm` (and :func:`worldsim.kernels.warm`)
    calls every kernel with the argument types the planners use (set-up prints how long
    it took).  :mod:`worldsim.kernels` chooses the same directory the same way.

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

from agents.exploration.grid import SQRT2

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(*signatures: Any, **options: Any) -> Callable[[_F], _F]:
    """``numba.njit(*signatures, cache=True, **options)``, typed for mypy as keeping the
    function's signature.  With ``signatures`` the kernel is compiled, or loaded from the
    cache, when this module is imported (an agent's set-up), never in its first step."""
    if signatures:
        return cast(Callable[[_F], _F], numba.njit(list(signatures), cache=True, **options))
    return cast(Callable[[_F], _F], numba.njit(cache=True, **options))


_u8 = numba.types.Array(numba.types.uint8, 1, "C")
_i64 = numba.types.Array(numba.types.int64, 1, "C")
_f64 = numba.types.Array(numba.types.float64, 1, "C")


_K = SQRT2 - 2.0  # octile: h = dr + dc + (sqrt2 - 2) * min(dr, dc)

U8Array = npt.NDArray[np.uint8]
I64Array = npt.NDArray[np.int64]
F64Array = npt.NDArray[np.float64]


@_jit(inline="always")
def _less(hk: F64Array, hi: I64Array, a: int, b: int) -> bool:
    return bool(hk[a] < hk[b] or (hk[a] == hk[b] and hi[a] < hi[b]))


@_jit(inline="always")
def _swap(hk: F64Array, hi: I64Array, pos: I64Array, a: int, b: int) -> None:
    hk[a], hk[b] = hk[b], hk[a]
    hi[a], hi[b] = hi[b], hi[a]
    pos[hi[a]] = a
    pos[hi[b]] = b


@_jit(inline="always")
def _offer(hk: F64Array, hi: I64Array, pos: I64Array, n: int, key: float, idx: int) -> int:
    """Insert ``idx`` with ``key``, or lower its key if it is in the heap already (a cell's
    key only ever falls); returns the heap's new size (room is the caller's)."""
    j = pos[idx]
    if j < 0:
        j = n
        n += 1
        hi[j] = idx
        pos[idx] = j
    hk[j] = key
    while j > 0:
        p = (j - 1) >> 1
        if not _less(hk, hi, j, p):
            break
        _swap(hk, hi, pos, j, p)
        j = p
    return n


@_jit(inline="always")
def _pop(hk: F64Array, hi: I64Array, pos: I64Array, n: int) -> int:
    """Remove the root (read it first) of a heap of ``n >= 1`` entries; new size."""
    pos[hi[0]] = -1
    n -= 1
    if n > 0:
        hk[0] = hk[n]
        hi[0] = hi[n]
        pos[hi[0]] = 0
    j = 0
    while True:
        a = 2 * j + 1
        if a >= n:
            break
        b = a + 1
        c = b if b < n and _less(hk, hi, b, a) else a
        if not _less(hk, hi, c, j):
            break
        _swap(hk, hi, pos, j, c)
        j = c
    return n


@_jit(
    numba.types.Tuple((_i64, numba.types.int64, numba.types.int64))(  # type: ignore[no-untyped-call]
        _u8, numba.types.int64, numba.types.int64, _u8, numba.types.int64, numba.types.int64,
        numba.types.float64, numba.types.boolean, _f64, _i64, _u8, _i64, _i64,
    )
)  # fmt: skip
def grid_search(
    free: U8Array,
    wp: int,
    s: int,
    target: U8Array,
    gr: int,
    gc: int,
    eps: float,
    astar: bool,
    g: F64Array,
    parent: I64Array,
    closed: U8Array,
    touched: I64Array,
    pos: I64Array,
) -> tuple[I64Array, int, int]:
    """A* (``astar``, octile heuristic toward padded cell ``(gr, gc)``) or Dijkstra from
    padded flat index ``s`` to the first cell popped where ``target`` is set.

    ``free`` is the padded grid (1 = free, a blocked one-cell border), ``wp`` its width.
    ``g`` (all ``inf``), ``parent``, ``closed`` (all 0), ``touched`` and ``pos`` (all -1)
    are scratch of the grid's size, left as found.  Returns ``(path, expanded,
    diagonals)``: the padded indices from ``s`` to the cell found (empty if none is
    reachable), the cells expanded, and how many of the path's steps are diagonal.

    The open set is a binary heap of ``(key, cell)`` with each cell at most once (``pos``:
    its slot), so a better path lowers the cell's key in place.  That pops the cells in the
    order a heap of ``(key, cell)`` tuples with stale entries skipped does (the order of the
    pure-Python search this replaced), with a heap as small as the open set.
    """
    off = np.array([-wp, wp, -1, 1, -wp - 1, -wp + 1, wp - 1, wp + 1], dtype=np.int64)
    orth_r = np.array([0, 0, 0, 0, -wp, -wp, wp, wp], dtype=np.int64)
    orth_c = np.array([0, 0, 0, 0, -1, 1, -1, 1], dtype=np.int64)
    cost = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])
    cap = 1024
    hk = np.empty(cap, dtype=np.float64)
    hi = np.empty(cap, dtype=np.int64)
    n_heap = 0
    n_touched = 0
    one_eps = 1.0 + eps
    inf = np.inf
    g[s] = 0.0
    parent[s] = -1
    touched[n_touched] = s
    n_touched += 1
    expanded = 0
    found = -1
    i = s
    key = 0.0
    while True:
        if not closed[i]:
            if target[i]:
                found = i
                break
            closed[i] = 1
            expanded += 1
            gi = g[i]
            bn = -1
            bk = key
            if n_heap + 8 > cap:  # room for this expansion's inserts
                cap *= 2
                hk2 = np.empty(cap, dtype=np.float64)
                hi2 = np.empty(cap, dtype=np.int64)
                hk2[:n_heap] = hk[:n_heap]
                hi2[:n_heap] = hi[:n_heap]
                hk, hi = hk2, hi2
            for k in range(8):
                n = i + off[k]
                if not free[n]:
                    continue
                if k >= 4 and not (free[i + orth_r[k]] and free[i + orth_c[k]]):
                    continue
                ng = gi + cost[k]
                if ng < g[n]:
                    if g[n] == inf:
                        touched[n_touched] = n
                        n_touched += 1
                    g[n] = ng
                    parent[n] = i
                    if closed[n]:
                        continue  # a float-rounding "improvement": re-opening it is moot
                    if astar:
                        # the bypass: the best child, if its key beats the current one, is
                        # the cell the heap would pop next; expand it without the heap
                        dr = n // wp - gr
                        if dr < 0:
                            dr = -dr
                        dc = n % wp - gc
                        if dc < 0:
                            dc = -dc
                        nk = ng + (dr + dc + _K * (dr if dr < dc else dc)) * one_eps
                        if nk < bk:
                            if bn >= 0:
                                n_heap = _offer(hk, hi, pos, n_heap, bk, bn)
                            bk = nk
                            bn = n
                        else:
                            n_heap = _offer(hk, hi, pos, n_heap, nk, n)
                    else:
                        n_heap = _offer(hk, hi, pos, n_heap, ng, n)
            if bn >= 0:
                key = bk
                i = bn
                continue
        if n_heap == 0:
            break
        key = hk[0]
        i = hi[0]
        n_heap = _pop(hk, hi, pos, n_heap)
    length = 0
    diag = 0
    if found >= 0:
        j = found
        while j >= 0:
            length += 1
            j = parent[j]
    path = np.empty(length, dtype=np.int64)
    j = found
    for m in range(length - 1, -1, -1):
        path[m] = j
        p = parent[j]
        if p >= 0:
            d = j - p
            if d != 1 and d != -1 and d != wp and d != -wp:
                diag += 1
        j = p
    for m in range(n_heap):
        pos[hi[m]] = -1
    for m in range(n_touched):
        t = touched[m]
        g[t] = inf
        closed[t] = 0
    return path, expanded, diag


def warm() -> None:
    """Nothing left to do: the kernels were compiled, or loaded from the cache, when this
    module was imported (set-up calls it to say so)."""
