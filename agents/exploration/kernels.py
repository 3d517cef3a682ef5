"""Compiled kernels for the robots' grid searches and map updates (numba).

:func:`apply_scan` is :meth:`OccupancyMap.update_scan
<agents.exploration.occupancy.OccupancyMap.update_scan>`'s work.  For the searches, one
implementation per kernel: :class:`~agents.exploration.astar.GridPlanner` calls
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
_b1 = numba.types.Array(numba.types.boolean, 1, "C")
_i16 = numba.types.Array(numba.types.int16, 1, "C")
_i32 = numba.types.Array(numba.types.int32, 1, "C")
_i8 = numba.types.Array(numba.types.int8, 1, "C")


_K = SQRT2 - 2.0  # octile: h = dr + dc + (sqrt2 - 2) * min(dr, dc)

U8Array = npt.NDArray[np.uint8]
I64Array = npt.NDArray[np.int64]
F64Array = npt.NDArray[np.float64]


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
    are scratch of the grid's size, left as found (``parent`` and ``touched`` need no
    initial values).  Returns ``(path, expanded,
    diagonals)``: the padded indices from ``s`` to the cell found (empty if none is
    reachable), the cells expanded, and how many of the path's steps are diagonal.

    The open set is a binary heap of ``(key, cell)`` with each cell at most once (``pos``:
    its slot), so a better path lowers the cell's key in place.  That pops the cells in the
    order a heap of ``(key, cell)`` tuples with stale entries skipped does (the order of the
    pure-Python search this replaced), with a heap as small as the open set.  The heap's
    offer and pop are written out in the loop: as separate functions (even inlined by
    numba) the search ran three times slower.
    """
    off = np.array([-wp, wp, -1, 1, -wp - 1, -wp + 1, wp - 1, wp + 1], dtype=np.int64)
    orth_r = np.array([0, 0, 0, 0, -wp, -wp, wp, wp], dtype=np.int64)
    orth_c = np.array([0, 0, 0, 0, -1, 1, -1, 1], dtype=np.int64)
    cost = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])
    # Each cell is in the heap at most once: room for all of them, allocated (not filled).
    hk = np.empty(free.size, dtype=np.float64)
    hi = np.empty(free.size, dtype=np.int64)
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
                    pk = ng  # what goes into the heap: Dijkstra's key g
                    pn = n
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
                            if bn < 0:
                                bk = nk
                                bn = n
                                continue
                            pk = bk  # the child it beats goes into the heap instead
                            pn = bn
                            bk = nk
                            bn = n
                        else:
                            pk = nk
                    # Offer (pk, pn): insert it, or lower its key in place; then sift up.
                    j = pos[pn]
                    if j < 0:
                        j = n_heap
                        n_heap += 1
                        hi[j] = pn
                        pos[pn] = j
                    hk[j] = pk
                    while j > 0:
                        q = (j - 1) >> 1
                        if hk[j] < hk[q] or (hk[j] == hk[q] and hi[j] < hi[q]):
                            hk[j], hk[q] = hk[q], hk[j]
                            hi[j], hi[q] = hi[q], hi[j]
                            pos[hi[j]] = j
                            pos[hi[q]] = q
                            j = q
                        else:
                            break
            if bn >= 0:
                key = bk
                i = bn
                continue
        if n_heap == 0:
            break
        # Pop the root (key, i); the last entry moves to the root and sifts down.
        key = hk[0]
        i = hi[0]
        pos[i] = -1
        n_heap -= 1
        if n_heap > 0:
            hk[0] = hk[n_heap]
            hi[0] = hi[n_heap]
            pos[hi[0]] = 0
        j = 0
        while True:
            a = 2 * j + 1
            if a >= n_heap:
                break
            b = a + 1
            c = a
            if b < n_heap and (hk[b] < hk[a] or (hk[b] == hk[a] and hi[b] < hi[a])):
                c = b
            if hk[c] < hk[j] or (hk[c] == hk[j] and hi[c] < hi[j]):
                hk[j], hk[c] = hk[c], hk[j]
                hi[j], hi[c] = hi[c], hi[j]
                pos[hi[j]] = j
                pos[hi[c]] = c
                j = c
            else:
                break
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


@_jit(inline="always")
def _add_evidence(logodds: npt.NDArray[np.int16], observed: npt.NDArray[np.bool_],
                  states: npt.NDArray[np.int8], c: int, d: int, clamp: int) -> None:
    """Cell ``c`` gets log-odds change ``d`` (clamped to ``±clamp``), is marked observed and
    its state set: 100 occupied where the log-odds are positive, else 0 free."""
    v = int(logodds[c]) + d  # (a machine integer in numba: no int16 wrap before the clamp)
    if v > clamp:
        v = clamp
    elif v < -clamp:
        v = -clamp
    logodds[c] = v
    observed[c] = True
    states[c] = 100 if v > 0 else 0


@_jit(
    numba.types.int64(
        _i16, _b1, _i8, _i32, _b1, _u8, _i64, _i64, numba.types.int64, numba.types.int64,
        numba.types.int64,
    )
)  # fmt: skip
def apply_scan(
    logodds: npt.NDArray[np.int16],
    observed: npt.NDArray[np.bool_],
    states: npt.NDArray[np.int8],
    pending: npt.NDArray[np.int32],
    pending_mask: npt.NDArray[np.bool_],
    scratch: U8Array,
    free: I64Array,
    hit: I64Array,
    free_step: int,
    hit_step: int,
    clamp: int,
) -> int:
    """One line scan into an occupancy map's flat arrays: every distinct ``hit`` cell gets
    ``+hit_step``, every distinct ``free`` cell that is not also hit ``-free_step`` (log-odds
    clamped to ``±clamp``; both marked observed, their ``states`` set — 100 occupied where
    the log-odds are positive, else 0 free — and added to the pending patch).  Returns
    the number of distinct cells updated.  ``scratch`` (all 0, the map's size) is left as
    found: it marks the cells done, so duplicates cost one look-up and no sort."""
    n = 0
    for k in range(hit.size + free.size):
        if k < hit.size:
            c = hit[k]
            d = hit_step
        else:
            c = free[k - hit.size]
            d = -free_step
        if scratch[c]:
            continue
        scratch[c] = 1
        n += 1
        _add_evidence(logodds, observed, states, c, d, clamp)
        pending[c] += d
        pending_mask[c] = True
    for k in range(hit.size):
        scratch[hit[k]] = 0
    for k in range(free.size):
        scratch[free[k]] = 0
    return n


# A patch's arrays are read-only (numba types those apart from writable ones).
_ro_i64 = numba.types.Array(numba.types.int64, 1, "C", readonly=True)
_ro_i32 = numba.types.Array(numba.types.int32, 1, "C", readonly=True)


@_jit(
    numba.types.void(_i16, _b1, _i8, _i64, _i32, numba.types.int64),
    numba.types.void(_i16, _b1, _i8, _ro_i64, _ro_i32, numba.types.int64),
)  # fmt: skip
def merge_cells(
    logodds: npt.NDArray[np.int16],
    observed: npt.NDArray[np.bool_],
    states: npt.NDArray[np.int8],
    cells: I64Array,
    deltas: npt.NDArray[np.int32],
    clamp: int,
) -> None:
    """A patch into an occupancy map's flat arrays: each cell (distinct) gets its delta as
    a scan's cells do (:func:`_add_evidence`) — :meth:`OccupancyMap.merge
    <agents.exploration.occupancy.OccupancyMap.merge>`'s work, in one pass."""
    for k in range(cells.size):
        _add_evidence(logodds, observed, states, cells[k], deltas[k], clamp)


@_jit(numba.types.int64(_b1, _b1, _b1, numba.types.int64, numba.types.int64,
                        numba.types.int64, _b1))  # fmt: skip
def fill4(passable: npt.NDArray[np.bool_], seeds: npt.NDArray[np.bool_],
          target: npt.NDArray[np.bool_], rows: int, cols: int, limit: int,
          out: npt.NDArray[np.bool_]) -> int:  # fmt: skip
    """Breadth-first fill of a ``rows`` × ``cols`` grid (flat, C order) from the passable
    ``seeds`` cells through ``passable`` cells, marking ``out`` (all False on entry); returns
    how many ``target`` cells it reached.  With ``limit`` >= 0 it stops as soon as that count
    exceeds ``limit`` (``out`` is then partial): enough for "more than ``limit``?"."""
    n = rows * cols
    queue = np.empty(n, np.int64)
    tail = 0
    count = 0
    for i in range(n):
        if seeds[i] and passable[i]:
            out[i] = True
            queue[tail] = i
            tail += 1
            if target[i]:
                count += 1
    if 0 <= limit < count:
        return count
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        r = i // cols
        c = i - r * cols
        for k in range(4):
            if k == 0:
                if r == 0:
                    continue
                j = i - cols
            elif k == 1:
                if r == rows - 1:
                    continue
                j = i + cols
            elif k == 2:
                if c == 0:
                    continue
                j = i - 1
            else:
                if c == cols - 1:
                    continue
                j = i + 1
            if passable[j] and not out[j]:
                out[j] = True
                queue[tail] = j
                tail += 1
                if target[j]:
                    count += 1
                    if 0 <= limit < count:
                        return count
    return count


@_jit(_b1(_b1, _b1, numba.types.int64, numba.types.int64))
def flood4(passable: npt.NDArray[np.bool_], seeds: npt.NDArray[np.bool_], rows: int,
           cols: int) -> npt.NDArray[np.bool_]:  # fmt: skip
    """The cells of a ``rows`` × ``cols`` grid (flat, C order) 4-connected through
    ``passable`` cells to a passable ``seeds`` cell: :func:`fill4` to the end.  It touches
    only the cells it reaches, where labelling every component of the window
    (``scipy.ndimage.label``) touched all of them, twice, and allocated their labels."""
    out = np.zeros(rows * cols, np.bool_)
    fill4(passable, seeds, seeds, rows, cols, -1, out)
    return out


@_jit(_b1(_i8, numba.types.int64, numba.types.int64, _i64, _i64))
def reachable_unknown_cells(
    states: npt.NDArray[np.int8], rows: int, cols: int, seed_r: I64Array, seed_c: I64Array
) -> npt.NDArray[np.bool_]:
    """The unknown cells (state -1) of a ``rows`` × ``cols`` grid of cell states (flat, C
    order; 0 free, 100 occupied) 4-connected through unknown cells to one next to a free
    cell or to a seed ``(seed_r[k], seed_c[k])`` on the grid that is not occupied; every
    unknown cell if there is no free cell and no such seed
    (:func:`agents.exploration.occupancy.reachable_unknown` says why this is the set).

    One pass finds the unknown cells beside free ones; a scanline fill goes on from them:
    it marks a cell's whole row run of unknown cells at once and looks for new runs only
    in the rows above and below it.  The cells are those of the breadth-first fill
    (:func:`flood4`) from the masks this replaced (free and unknown, shifted four ways):
    on the 279 fills of a Table 1 run (c06) 137 ms instead of 174."""
    n = rows * cols
    out = np.zeros(n, np.bool_)
    # Starts: at most one per cell plus the seeds; each run filled pushes at most one
    # start per run of the rows beside it, and a cell is beside two rows: 2n more.
    stack = np.empty(3 * n + seed_r.size + 1, np.int64)
    top = 0
    known = False
    for r in range(rows):
        base = r * cols
        for c in range(cols):
            i = base + c
            if states[i] != -1:
                if states[i] == 0:
                    known = True
                continue
            if ((r > 0 and states[i - cols] == 0) or (r < rows - 1 and states[i + cols] == 0)
                    or (c > 0 and states[i - 1] == 0) or (c < cols - 1 and states[i + 1] == 0)):
                stack[top] = i
                top += 1
    for k in range(seed_r.size):
        r = seed_r[k]
        c = seed_c[k]
        if 0 <= r < rows and 0 <= c < cols:
            i = r * cols + c
            if states[i] != 100:
                known = True
                if states[i] == -1:
                    stack[top] = i
                    top += 1
    if not known:
        for i in range(n):
            out[i] = states[i] == -1
        return out
    while top > 0:
        top -= 1
        i = stack[top]
        if out[i]:
            continue
        r = i // cols
        base = r * cols
        lo = i - base
        while lo > 0 and states[base + lo - 1] == -1 and not out[base + lo - 1]:
            lo -= 1
        hi = i - base
        while hi < cols - 1 and states[base + hi + 1] == -1 and not out[base + hi + 1]:
            hi += 1
        for x in range(lo, hi + 1):
            out[base + x] = True
        for side in range(2):
            if side == 0:
                if r == 0:
                    continue
                nb = base - cols
            else:
                if r == rows - 1:
                    continue
                nb = base + cols
            in_run = False
            for x in range(lo, hi + 1):
                j = nb + x
                if states[j] == -1 and not out[j]:
                    if not in_run:
                        stack[top] = j
                        top += 1
                        in_run = True
                else:
                    in_run = False
    return out


@_jit(_b1(_b1, numba.types.int64, numba.types.int64, _i64, _i64, numba.types.boolean))
def dilate(occupied: npt.NDArray[np.bool_], rows: int, cols: int, dr: I64Array, dc: I64Array,
           edge: bool) -> npt.NDArray[np.bool_]:  # fmt: skip
    """Cells ``(r, c)`` of a ``rows`` × ``cols`` grid (flat, C order) with some offset ``k``
    putting ``(r + dr[k], c + dc[k])`` on an ``occupied`` cell — or, with ``edge``, off the
    grid.  Stamped from the occupied cells (a few per cent of a map) instead of one
    whole-grid OR per offset."""
    n = rows * cols
    out = np.zeros(n, np.bool_)
    m = dr.size
    for i in range(n):
        if not occupied[i]:
            continue
        r = i // cols
        c = i - r * cols
        for k in range(m):
            rr = r - dr[k]
            cc = c - dc[k]
            if 0 <= rr < rows and 0 <= cc < cols:
                out[rr * cols + cc] = True
    if edge and m:
        reach = 0
        for k in range(m):
            reach = max(reach, abs(dr[k]), abs(dc[k]))
        for r in range(rows):
            near_r = r < reach or r >= rows - reach
            for c in range(cols):
                if not near_r and reach <= c < cols - reach:
                    continue
                i = r * cols + c
                if out[i]:
                    continue
                for k in range(m):
                    rr = r + dr[k]
                    cc = c + dc[k]
                    if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
                        out[i] = True
                        break
    return out


def warm() -> None:
    """Nothing left to do: the kernels were compiled, or loaded from the cache, when this
    module was imported (set-up calls it to say so)."""
