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


def _jit(**options: Any) -> Callable[[_F], _F]:
    """``numba.njit(cache=True, **options)``, typed for mypy as keeping the signature."""
    return cast(Callable[[_F], _F], numba.njit(cache=True, **options))


_K = SQRT2 - 2.0  # octile: h = dr + dc + (sqrt2 - 2) * min(dr, dc)

U8Array = npt.NDArray[np.uint8]
I64Array = npt.NDArray[np.int64]
F64Array = npt.NDArray[np.float64]


@_jit(inline="always")
def _less(hk: F64Array, hi: I64Array, a: int, b: int) -> bool:
    return bool(hk[a] < hk[b] or (hk[a] == hk[b] and hi[a] < hi[b]))


@_jit()
def _push(hk: F64Array, hi: I64Array, n: int, key: float, idx: int) -> int:
    """Push ``(key, idx)`` onto the heap of ``n`` entries (room is the caller's); new size."""
    j = n
    hk[j] = key
    hi[j] = idx
    while j > 0:
        p = (j - 1) >> 1
        if _less(hk, hi, j, p):
            hk[j], hk[p] = hk[p], hk[j]
            hi[j], hi[p] = hi[p], hi[j]
            j = p
        else:
            break
    return n + 1


@_jit()
def _pop(hk: F64Array, hi: I64Array, n: int) -> int:
    """Remove the root (read it first) of a heap of ``n >= 1`` entries; new size."""
    n -= 1
    hk[0] = hk[n]
    hi[0] = hi[n]
    j = 0
    while True:
        a = 2 * j + 1
        if a >= n:
            break
        b = a + 1
        c = b if b < n and _less(hk, hi, b, a) else a
        if _less(hk, hi, c, j):
            hk[j], hk[c] = hk[c], hk[j]
            hi[j], hi[c] = hi[c], hi[j]
            j = c
        else:
            break
    return n


@_jit()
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
) -> tuple[I64Array, int, int]:
    """A* (``astar``, octile heuristic toward padded cell ``(gr, gc)``) or Dijkstra from
    padded flat index ``s`` to the first cell popped where ``target`` is set.

    ``free`` is the padded grid (1 = free, a blocked one-cell border), ``wp`` its width.
    ``g`` (all ``inf``), ``parent``, ``closed`` (all 0) and ``touched`` are scratch of the
    grid's size, left as found.  Returns ``(path, expanded, diagonals)``: the padded indices
    from ``s`` to the cell found (empty if none is reachable), the cells expanded, and how
    many of the path's steps are diagonal.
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
            if n_heap + 8 > cap:  # room for this expansion's pushes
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
                                n_heap = _push(hk, hi, n_heap, bk, bn)
                            bk = nk
                            bn = n
                        else:
                            n_heap = _push(hk, hi, n_heap, nk, n)
                    else:
                        n_heap = _push(hk, hi, n_heap, ng, n)
            if bn >= 0:
                key = bk
                i = bn
                continue
        if n_heap == 0:
            break
        key = hk[0]
        i = hi[0]
        n_heap = _pop(hk, hi, n_heap)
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
    for m in range(n_touched):
        t = touched[m]
        g[t] = inf
        closed[t] = 0
    return path, expanded, diag


def warm() -> None:
    """Compile (or load from the cache) every kernel for the planners' argument types."""
    free = np.zeros((5, 6), dtype=np.uint8)
    free[1:-1, 1:-1] = 1
    n = free.size
    flat = free.ravel()
    target = np.zeros(n, dtype=np.uint8)
    target[3 * 6 + 4] = 1
    for a_star in (True, False):
        grid_search(flat, 6, 6 + 1, target, 3, 4, 1e-6, a_star, np.full(n, np.inf),
                    np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.uint8),
                    np.zeros(n, dtype=np.int64))  # fmt: skip
