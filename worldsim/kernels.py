"""Compiled kernels of the world's grid scans (numba, ``njit(cache=True)``).

* :func:`first_stops` looks entries up in the grid scan model's first-stop table
  (:class:`~worldsim.scantable.ScanTable`: per cell and direction, the index of the first
  template cell that is occupied or off the grid), computing those not yet known, and
  :func:`build_first` fills the whole table;
* :func:`ray_cells` lists every cell rays saw (a prefix of each ray's template);
* :func:`mark_rays` marks the same cells in a seen mask without listing them;
* :func:`collect_rays` files the cells rays saw and hit under each scan's owner as distinct
  cells (per-owner masks and the cells newly set), never listing the duplicates,
  :func:`collect_listed` does the same from cells already listed, and
  :func:`release_cells` hands a body's cells out and clears its masks;
* :func:`may_meet` bounds whether bodies can touch during a physics chunk, and
  :func:`time_grid` lays out a chunk's time grid;
* :func:`segments_exact_clear` is the exact clearance test of short segments;
* :func:`lay_out_rays` lays out the rays of scans by bodies with different ray layouts.
* :func:`densify_path`, :func:`longest_segment`, :func:`not_quickly_clear` and
  :func:`plan_segments` build a motion command's plan (samples, the clearance test's quick
  accept, lengths and terrain of its segments) in a few passes instead of ~40 small numpy
  operations;
* :func:`ray_bins` and :func:`ray_ends` turn a batch's ray headings into scan-table
  indices and the table's entries into where each ray stopped.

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


@_jit()
def _take(cell: int, o: int, mask: BoolArray, out: IntArray, at: IntArray) -> None:
    """Set ``mask[o, cell]`` and list it at ``out[at[o]]`` (owner ``o``'s next free slot,
    then moved on) if it was not set.  Not ``inline="always"``: inlined by numba (before
    LLVM), it made :func:`collect_rays` 11 ms against 8.4 ms per 100 sim s of ``bench
    world``; as a plain kernel, LLVM inlines it, and once per ray (a hit) it costs nothing.
    The seen cells' walk, once per *cell*, keeps its own copy of it: there the owner's row
    and its write position stay in registers, where ``_take`` loads and stores ``at[o]`` and
    indexes two dimensions per cell — through ``_take`` the filing took 8.9 ms against 7.9
    per 100 sim s (measured twice each, alternating, with the old code on ``PYTHONPATH`` run
    from outside the checkout)."""
    if not mask[o, cell]:
        mask[o, cell] = True
        out[at[o]] = cell
        at[o] += 1


@_jit()
def _regions(room: IntArray) -> tuple[IntArray, IntArray]:
    """Per owner, where its region of an output of ``room[o]`` slots per owner starts:
    ``(base, at)`` (``at``: a copy, the write positions)."""
    base = np.zeros(room.size + 1, dtype=np.intp)
    for o in range(room.size):
        base[o + 1] = base[o] + room[o]
    return base, base[:-1].copy()


@_jit()
def _packed(out: IntArray, base: IntArray, at: IntArray) -> tuple[IntArray, IntArray]:
    """Close the gaps between the owners' regions of ``out`` (owner ``o`` wrote
    ``base[o]:at[o]``): ``(cells, start)``, owner ``o``'s cells ``start[o]:start[o + 1]``."""
    n = at.size
    start = np.zeros(n + 1, dtype=np.intp)
    m = 0
    for o in range(n):
        start[o] = m
        for j in range(base[o], at[o]):  # m <= j: a forward move never overwrites unread
            out[m] = out[j]
            m += 1
    start[n] = m
    return out[:m], start


_COLLECTED = _t.Tuple((_i1, _i1, _i1, _i1))  # type: ignore[no-untyped-call]
_COLLECT_RAYS_ARGS = (_b1, _t.boolean, _b2, _b2, _i1, _i1, _i1, _i1, _b1, _i1, _int, _i2, _i1)


@_jit(
    _COLLECTED(*_COLLECT_RAYS_ARGS[:5], _u8_1, *_COLLECT_RAYS_ARGS[5:]),
    _COLLECTED(*_COLLECT_RAYS_ARGS[:5], _u16_1, *_COLLECT_RAYS_ARGS[5:]),
)
def collect_rays(
    cover: BoolArray,
    mark: bool,
    seen: BoolArray,
    hits: BoolArray,
    owner: IntArray,
    code: npt.NDArray[Any],
    ray_start: IntArray,
    flat_scan: IntArray,
    bins: IntArray,
    hit: BoolArray,
    n_in: IntArray,
    edge: int,
    dflat: IntArray,
    shared: IntArray,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """The cells grid-model rays saw and hit, filed under their scan's owner as distinct
    cells, without listing the duplicates.

    Scan ``k`` (rays ``ray_start[k]:ray_start[k + 1]``) was taken from grid cell
    ``flat_scan[k]`` (``row * cols + col``) for owner ``owner[k]`` (a row of ``seen`` and
    ``hits``; ``-1``: nobody's).  Ray ``i`` has bin ``bins[i]``, table entry ``code[i]``
    (the first stop ``k``, ``| edge`` at the grid edge), ``n_in[i]`` template cells in range
    and ``hit[i]``; it saw its template cells ``0..last`` (``last`` as
    :meth:`~worldsim.scantable.ScanTable.seen` computes it) and, if it hit, stopped in cell
    ``last``.  ``dflat[b, k]``: template cell ``k`` of bin ``b`` as a flat offset
    (``dr * cols + dc``: a seen cell is on the grid, so the sum never wraps a row);
    ``shared[b]``: how many leading cells bin ``b``'s template has in common with bin
    ``b - 1``'s (:attr:`~worldsim.scantable.ScanTable.shared`).

    Each seen cell not yet set in ``seen[owner]`` is set there and listed, each hit cell not
    yet set in ``hits[owner]`` likewise; with ``mark`` every seen cell (any owner's) is also
    set in ``cover`` (flat).  Returns ``(seen_cells, seen_start, hit_cells, hit_start)``:
    the newly set flat cells grouped by owner (owner ``o``'s are
    ``seen_cells[seen_start[o]:seen_start[o + 1]]``, in ray order), and the same for hits.
    """
    n_scans = flat_scan.size
    n_bins = dflat.shape[0]
    n_owners = seen.shape[0]
    low = edge - 1
    # Where each ray's walk starts (``-1``: no walk) and ends.  Two cheap rules skip cells
    # already set by this call, exactly (a walk sets cells 0..last of its ray, and a
    # skipped ray's cells were set by the walk that let it skip):
    # * a ray from the cell and in the bin of one its owner already filed in this batch, no
    #   longer than that one, sees only cells set already: no walk.  A robot at 10 Hz takes
    #   several scans per cell (standing, or turning: a turn shifts the bins, most of which
    #   the last scans had);
    # * the scan's previous ray, one bin back (the scanner's rays go up in whole bins), set
    #   the cells its template shares with this one's up to its own end: the walk starts
    #   after them.  Neighbouring 2° rays share about 8 of their ~35 cells near the robot.
    # On the world benchmark the walks then touch 0.32 of the rays' cells (0.41 with the
    # first rule alone).  Each owner's output gets as many slots as its walks have cells.
    last = np.empty(bins.size, dtype=np.intp)
    first = np.full(bins.size, -1, dtype=np.intp)
    from_cell = np.full((n_owners, n_bins), -1, dtype=np.intp)
    reach = np.empty((n_owners, n_bins), dtype=np.intp)
    room = np.zeros(n_owners, dtype=np.intp)
    room_hit = np.zeros(n_owners, dtype=np.intp)
    for s in range(n_scans):
        o = owner[s]
        p = flat_scan[s]
        for i in range(ray_start[s], ray_start[s + 1]):
            k = code[i] & low
            n = n_in[i]
            li = k - 1 + (1 if hit[i] else 0) if k < n else n - 1
            last[i] = li
            b = bins[i]
            if o >= 0:
                if hit[i]:
                    room_hit[o] += 1
                if from_cell[o, b] == p and reach[o, b] >= li:
                    continue
                from_cell[o, b] = p
                reach[o, b] = li
            elif not mark:
                continue
            k0 = 0
            if i > ray_start[s]:
                bp = bins[i - 1]
                if b == bp:
                    k0 = last[i - 1] + 1
                elif b == bp + 1 or (b == 0 and bp == n_bins - 1):
                    k0 = min(shared[b], last[i - 1] + 1)
            first[i] = k0
            if o >= 0 and li >= k0:
                room[o] += li + 1 - k0
    base, at = _regions(room)
    base_hit, at_hit = _regions(room_hit)
    out = np.empty(base[n_owners], dtype=np.intp)
    out_hit = np.empty(base_hit[n_owners], dtype=np.intp)
    for s in range(n_scans):
        o = owner[s]
        if o < 0 and not mark:
            continue
        p = flat_scan[s]
        row = seen[o] if o >= 0 else cover  # (cover: unused, for a type; see _take)
        for i in range(ray_start[s], ray_start[s + 1]):
            b = bins[i]
            li = last[i]
            k0 = first[i]
            if k0 >= 0:
                d = dflat[b]
                if o >= 0:
                    m = at[o]
                    # ``cover`` only under the row's test: a cell already set in an
                    # owner's row was covered when it was set (here, or by the batch's
                    # listing or coverage read that took its ``mark``), and ``cover`` is
                    # never cleared.  One store a cell fewer: the kernel 8.3–8.9 against
                    # 9.3–9.6 ms per 100 sim s of ``bench world`` (3 pairs alternating).
                    for k in range(k0, li + 1):
                        cell = p + d[k]
                        if not row[cell]:
                            row[cell] = True
                            if mark:
                                cover[cell] = True
                            out[m] = cell
                            m += 1
                    at[o] = m
                else:
                    for k in range(k0, li + 1):
                        cover[p + d[k]] = True
            if o >= 0 and hit[i]:
                _take(p + dflat[b, li], o, hits, out_hit, at_hit)
    cells, start = _packed(out, base, at)
    cells_hit, start_hit = _packed(out_hit, base_hit, at_hit)
    return cells, start, cells_hit, start_hit


@_jit(_COLLECTED(_b2, _b2, _i1, _i1, _i1, _i1, _i1, _b1, _i1, _i1, _int))
def collect_listed(
    seen: BoolArray,
    hits: BoolArray,
    owner: IntArray,
    seen_start: IntArray,
    seen_rows: IntArray,
    seen_cols: IntArray,
    ray_start: IntArray,
    hit: BoolArray,
    hit_rows: IntArray,
    hit_cols: IntArray,
    cols: int,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """:func:`collect_rays` for cells already listed (a batch's cell lists: scan ``k``'s
    seen cells ``seen_start[k]:seen_start[k + 1]``, ray ``i``'s hit cell ``hit_rows[i],
    hit_cols[i]`` where ``hit[i]``); marks no coverage."""
    n_scans = owner.size
    n_owners = seen.shape[0]
    room = np.zeros(n_owners, dtype=np.intp)
    room_hit = np.zeros(n_owners, dtype=np.intp)
    for s in range(n_scans):
        o = owner[s]
        if o >= 0:
            room[o] += seen_start[s + 1] - seen_start[s]
            for i in range(ray_start[s], ray_start[s + 1]):
                if hit[i]:
                    room_hit[o] += 1
    base, at = _regions(room)
    base_hit, at_hit = _regions(room_hit)
    out = np.empty(base[n_owners], dtype=np.intp)
    out_hit = np.empty(base_hit[n_owners], dtype=np.intp)
    for s in range(n_scans):
        o = owner[s]
        if o < 0:
            continue
        for j in range(seen_start[s], seen_start[s + 1]):
            _take(seen_rows[j] * cols + seen_cols[j], o, seen, out, at)
        for i in range(ray_start[s], ray_start[s + 1]):
            if hit[i]:
                _take(hit_rows[i] * cols + hit_cols[i], o, hits, out_hit, at_hit)
    cells, start = _packed(out, base, at)
    cells_hit, start_hit = _packed(out_hit, base_hit, at_hit)
    return cells, start, cells_hit, start_hit


@_jit(_i1(_b1, _b1, _i1, _i1))
def release_cells(seen: BoolArray, hits: BoolArray, seen_cells: IntArray,
                  hit_cells: IntArray) -> IntArray:
    """A body's seen cells that are not hit cells, in the order given, and its mask rows
    cleared (``seen`` at ``seen_cells``, ``hits`` at ``hit_cells``): one pass instead of
    the five numpy calls it replaced (at a few thousand cells, mostly call overhead)."""
    free = np.empty(seen_cells.size, dtype=np.intp)
    n = 0
    for c in seen_cells:
        if not hits[c]:
            free[n] = c
            n += 1
        seen[c] = False
    for c in hit_cells:
        hits[c] = False
    return free[:n]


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


_f1 = _t.Array(_t.float64, 1, "C")
_f2 = _t.Array(_t.float64, 2, "C")


@_jit(_t.boolean(_f2, _f2, _f1))
def may_meet(px: npt.NDArray[np.float64], py: npt.NDArray[np.float64],
             reach: npt.NDArray[np.float64]) -> bool:  # fmt: skip
    """Whether the boxes around bodies' positions (column ``i`` of ``px``, ``py``: body
    ``i`` at each time of a chunk) come closer, for some pair, than the sum of the two
    bodies' ``reach`` (:meth:`Sim._may_meet <worldsim.sim.Sim._may_meet>`'s bound): the
    per-body minima and maxima, then each pair, in the same float operations as the
    Python loop it replaces (a third of the world's chunk bookkeeping)."""
    k, n = px.shape
    x0 = px[0].copy()
    x1 = px[0].copy()
    y0 = py[0].copy()
    y1 = py[0].copy()
    for r in range(1, k):
        for i in range(n):
            x = px[r, i]
            y = py[r, i]
            if x < x0[i]:
                x0[i] = x
            if x > x1[i]:
                x1[i] = x
            if y < y0[i]:
                y0[i] = y
            if y > y1[i]:
                y1[i] = y
    for i in range(n):
        for j in range(i + 1, n):
            sx = max(x0[j] - x1[i], x0[i] - x1[j], 0.0)
            sy = max(y0[j] - y1[i], y0[i] - y1[j], 0.0)
            d = reach[i] + reach[j]
            if sx * sx + sy * sy < d * d:
                return True
    return False


_TIME_GRID = _t.Tuple((_f1, _b1))  # type: ignore[no-untyped-call]


@_jit(_TIME_GRID(_t.float64, _t.float64, _t.float64, _int, _int, _int, _t.float64, _f1))
def time_grid(now: float, t_end: float, dt: float, k0: int, k1: int, max_chunk: int,
              eps: float, scan_times: npt.NDArray[np.float64]
              ) -> tuple[npt.NDArray[np.float64], BoolArray]:  # fmt: skip
    """A physics chunk's time grid after ``now`` (:meth:`Sim._grid
    <worldsim.sim.Sim._grid>`): the ticks ``k * dt`` for ``k`` in ``k0..k1`` strictly
    inside ``(now, t_end)`` (``eps`` apart), the scan times in ``(now, limit]`` (clipped to
    ``limit``) and ``limit`` — the last tick when ``max_chunk`` ticks fill the chunk, else
    ``t_end`` — merged in time order, equal times once; and which grid points are scan
    times.  The same values as the numpy expression it replaces, in one pass instead of a
    dozen small array operations."""
    ticks = np.empty(max(k1 - k0 + 1, 0))
    n_t = 0
    for k in range(k0, k1 + 1):
        t = float(k) * dt
        if t > now + eps and t < t_end - eps:
            ticks[n_t] = t
            n_t += 1
    limit = ticks[n_t - 1] if n_t == max_chunk else t_end
    sc = np.empty(scan_times.size)
    n_s = 0
    for i in range(scan_times.size):
        s = scan_times[i]
        if s > now + eps and s <= limit + eps:
            sc[n_s] = s if s < limit else limit
            n_s += 1
    n = n_t + n_s + 1
    times = np.empty(n)
    scan = np.zeros(n, np.bool_)
    times[:n_t] = ticks[:n_t]
    times[n_t : n_t + n_s] = sc[:n_s]
    scan[n_t : n_t + n_s] = True
    times[n - 1] = limit
    order = np.argsort(times, kind="mergesort")
    grid = np.empty(n)
    is_scan = np.zeros(n, np.bool_)
    m = 0
    for i in range(n):
        t = times[order[i]]
        if m == 0 or t != grid[m - 1]:
            grid[m] = t
            m += 1
        if scan[order[i]]:
            is_scan[m - 1] = True
    return grid[:m].copy(), is_scan[:m].copy()


@_jit(_b1(_b2, _int, _int, _int, _int, _t.float64, _f2, _f2, _t.float64))
def segments_exact_clear(grid: BoolArray, pad: int, rows: int, cols: int, k: int, cs: float,
                         a: npt.NDArray[np.float64], b: npt.NDArray[np.float64],
                         radius: float) -> BoolArray:  # fmt: skip
    """For segments ``a[i] → b[i]`` (metres): is each clear of every blocked square of
    ``grid`` (the occupancy padded by ``pad`` cells of blocked border) within its ``k × k``
    window of cells, for a disc of ``radius``?  A square is too close when the least of
    both endpoints' distances to it and its four corners' distances to the segment is
    below ``radius`` (:class:`~worldsim.geometry.Clearance`'s exact test), in the same float
    operations as the numpy version it replaces, stopping at a segment's first square too
    close."""
    n = a.shape[0]
    out = np.ones(n, np.bool_)
    h = cs / 2.0
    r2 = radius * radius
    for s in range(n):
        ax, ay, bx, by = a[s, 0], a[s, 1], b[s, 0], b[s, 1]
        c_lo = int(np.floor((min(ax, bx) - radius) / cs))
        r_lo = int(np.floor((min(ay, by) - radius) / cs))
        c_lo = min(max(c_lo, -pad), cols + pad - k)
        r_lo = min(max(r_lo, -pad), rows + pad - k)
        vx, vy = bx - ax, by - ay
        vv = vx * vx + vy * vy
        safe_vv = vv if vv > 0 else 1.0
        for wi in range(k):
            for wj in range(k):
                if not grid[r_lo + wi + pad, c_lo + wj + pad]:
                    continue
                sq_x = (c_lo + wj + 0.5) * cs
                sq_y = (r_lo + wi + 0.5) * cs
                ex = max(abs(ax - sq_x) - h, 0.0)
                ey = max(abs(ay - sq_y) - h, 0.0)
                best = ex * ex + ey * ey
                ex = max(abs(bx - sq_x) - h, 0.0)
                ey = max(abs(by - sq_y) - h, 0.0)
                best = min(best, ex * ex + ey * ey)
                for sx in (-h, h):
                    for sy in (-h, h):
                        qx, qy = sq_x + sx, sq_y + sy
                        t = ((qx - ax) * vx + (qy - ay) * vy) / safe_vv
                        t = min(max(t, 0.0), 1.0) if vv > 0 else 0.0
                        dx, dy = ax + t * vx - qx, ay + t * vy - qy
                        best = min(best, dx * dx + dy * dy)
                if best < r2:
                    out[s] = False
                    break
            if not out[s]:
                break
    return out


_LAID_OUT = _t.Tuple((_i1, _i1, _i1, _f1, _f1))  # type: ignore[no-untyped-call]


_ro_i1 = _t.Array(_t.intp, 1, "C", readonly=True)
_ro_f1 = _t.Array(_t.float64, 1, "C", readonly=True)
_ro_f2 = _t.Array(_t.float64, 2, "C", readonly=True)
_ro_b2 = _t.Array(_t.boolean, 2, "C", readonly=True)


@_jit(_LAID_OUT(_f1, _i1, _ro_i1, _ro_f2, _ro_f1))
def lay_out_rays(theta: npt.NDArray[np.float64], body: IntArray, per_body: IntArray,
                 offsets: npt.NDArray[np.float64], range_of_body: npt.NDArray[np.float64],
                 ) -> tuple[IntArray, IntArray, IntArray, npt.NDArray[np.float64],
                            npt.NDArray[np.float64]]:  # fmt: skip
    """The rays of scans whose bodies have different ray layouts: scan ``k`` (heading
    ``theta[k]``, body ``body[k]``) has ``per_body[body[k]]`` rays, ray ``j`` at heading
    ``theta[k] + offsets[body[k], j]``.  Returns ``(ray_start, per_scan, body_of_ray,
    laid_out, range_of_ray)``: scan ``k``'s ``per_scan[k]`` rays are ``ray_start[k]:
    ray_start[k + 1]``, each with its
    body, heading and the body's sensor range — the values the numpy layout (a cumulative
    sum, repeats and a gathered table added to repeated headings) gave, one addition per
    ray, without its eight whole-batch temporaries.  The per-body tables are read-only
    (the scanner keeps them for every batch of the same bodies)."""
    n = theta.size
    ray_start = np.empty(n + 1, np.intp)
    per_scan = np.empty(n, np.intp)
    ray_start[0] = 0
    for k in range(n):
        per_scan[k] = per_body[body[k]]
        ray_start[k + 1] = ray_start[k] + per_scan[k]
    total = ray_start[n]
    body_of_ray = np.empty(total, np.intp)
    laid_out = np.empty(total, np.float64)
    range_of_ray = np.empty(total, np.float64)
    for k in range(n):
        b = body[k]
        t = theta[k]
        r = range_of_body[b]
        at = ray_start[k]
        for j in range(per_body[b]):
            body_of_ray[at + j] = b
            laid_out[at + j] = t + offsets[b, j]
            range_of_ray[at + j] = r
    return ray_start, per_scan, body_of_ray, laid_out, range_of_ray


@_jit(_f2(_ro_f2, _t.float64))
def densify_path(corners: npt.NDArray[np.float64], ds: float) -> npt.NDArray[np.float64]:
    """Points along the polyline through ``corners`` ((m, 2), m >= 1) at most ``ds`` apart:
    leg ``i`` of length ``L`` gets ``n = max(1, ceil(L / ds))`` steps, its points
    ``corner_i + (j / n) · (corner_{i+1} - corner_i)`` for ``j < n`` and then the next corner
    itself (corners kept exactly).  The float operations of the numpy expression it
    replaces (repeats, a gathered fraction per point), one point at a time."""
    m = corners.shape[0]
    steps = np.empty(max(m - 1, 0), np.intp)
    total = 1
    for i in range(m - 1):
        length = np.hypot(corners[i + 1, 0] - corners[i, 0], corners[i + 1, 1] - corners[i, 1])
        n = int(max(1.0, np.ceil(length / ds)))
        steps[i] = n
        total += n
    out = np.empty((total, 2), np.float64)
    out[0, 0], out[0, 1] = corners[0, 0], corners[0, 1]
    k = 1
    for i in range(m - 1):
        x0, y0 = corners[i, 0], corners[i, 1]
        dx, dy = corners[i + 1, 0] - x0, corners[i + 1, 1] - y0
        n = steps[i]
        for j in range(1, n):
            f = j / n
            out[k, 0] = x0 + f * dx
            out[k, 1] = y0 + f * dy
            k += 1
        out[k, 0], out[k, 1] = corners[i + 1, 0], corners[i + 1, 1]
        k += 1
    return out


@_jit(_t.float64(_ro_f2, _ro_f2))
def longest_segment(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
    """The longest of segments ``a[i] → b[i]`` (``np.max(np.hypot(b - a))``; -inf for none)."""
    best = -np.inf
    for i in range(a.shape[0]):
        d = np.hypot(b[i, 0] - a[i, 0], b[i, 1] - a[i, 1])
        if d > best:
            best = d
    return best


@_jit(_i1(_ro_f2, _ro_b2, _int, _t.float64))
def not_quickly_clear(a: npt.NDArray[np.float64], far: BoolArray, pad: int,
                      cs: float) -> IntArray:  # fmt: skip
    """The segments (indices, ascending) whose start ``a[i]`` is not in a cell set in
    ``far`` (the padded frame: cell ``floor(y / cs) + pad, floor(x / cs) + pad``; off the
    mask counts as not set) — those :class:`~worldsim.geometry.Clearance` must test
    exactly."""
    n = a.shape[0]
    out = np.empty(n, np.intp)
    m = 0
    rows, cols = far.shape
    for i in range(n):
        r = int(np.floor(a[i, 1] / cs)) + pad
        c = int(np.floor(a[i, 0] / cs)) + pad
        if not (0 <= r < rows and 0 <= c < cols and far[r, c]):
            out[m] = i
            m += 1
    return out[:m].copy()


_PLAN_SEGMENTS = _t.Tuple((_f2, _f1, _f1, _f1, _f1))  # type: ignore[no-untyped-call]


@_jit(_PLAN_SEGMENTS(_ro_f2, _ro_b2, _t.float64, _t.float64, _t.boolean))
def plan_segments(xy: npt.NDArray[np.float64], bog: BoolArray, cs: float, bog_factor: float,
                  on_terrain: bool) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64],
                                             npt.NDArray[np.float64], npt.NDArray[np.float64],
                                             npt.NDArray[np.float64]]:  # fmt: skip
    """A plan's samples without its zero-length steps (the first point kept, then every
    point that differs from the one before it), and per remaining segment its length
    (``hypot``), ``dx``, ``dy`` and terrain factor: ``bog_factor`` where the segment's
    midpoint lies in a bog cell of ``bog`` (index ``trunc(v / cs)`` clamped to the grid)
    and ``on_terrain``, else 1."""
    n = xy.shape[0]
    keep = np.empty(n, np.intp)
    keep[0] = 0
    m = 1
    for i in range(1, n):
        if np.hypot(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1]) > 0:
            keep[m] = i
            m += 1
    pts = np.empty((m, 2), np.float64)
    for j in range(m):
        pts[j, 0], pts[j, 1] = xy[keep[j], 0], xy[keep[j], 1]
    rows, cols = bog.shape
    seg_len = np.empty(m - 1, np.float64)
    dx = np.empty(m - 1, np.float64)
    dy = np.empty(m - 1, np.float64)
    terrain = np.ones(m - 1, np.float64)
    for j in range(m - 1):
        dx[j] = pts[j + 1, 0] - pts[j, 0]
        dy[j] = pts[j + 1, 1] - pts[j, 1]
        seg_len[j] = np.hypot(dx[j], dy[j])
        if on_terrain:
            r = int((pts[j, 1] + pts[j + 1, 1]) / 2.0 / cs)
            c = int((pts[j, 0] + pts[j + 1, 0]) / 2.0 / cs)
            r = min(max(r, 0), rows - 1)
            c = min(max(c, 0), cols - 1)
            if bog[r, c]:
                terrain[j] = bog_factor
    return pts, seg_len, dx, dy, terrain


_BINS = _t.Tuple((_i1, _i1))  # type: ignore[no-untyped-call]


@_jit(_BINS(_ro_f1, _t.float64, _t.float64, _int, _ro_i1, _ro_i1))
def ray_bins(raw: npt.NDArray[np.float64], scale: float, shift: float, nb: int,
             flat_scan: IntArray, per_scan: IntArray) -> tuple[IntArray, IntArray]:  # fmt: skip
    """Each ray's heading bin and scan-table index: rays of scan ``k`` are the next
    ``per_scan[k]`` of ``raw`` (headings), taken from flat cell ``flat_scan[k]``; bin
    ``trunc(raw * scale + shift) % nb`` (``shift`` keeps the value positive, so truncation
    is floor), index ``flat_scan * nb + bin`` — the numpy expression's float operations,
    one ray at a time."""
    n = raw.size
    bins = np.empty(n, np.intp)
    index = np.empty(n, np.intp)
    i = 0
    for k in range(flat_scan.size):
        base = flat_scan[k] * nb
        for _ in range(per_scan[k]):
            b = int(raw[i] * scale + shift) % nb
            bins[i] = b
            index[i] = base + b
            i += 1
    return bins, index


_ENDS = _t.Tuple((_f1, _b1))  # type: ignore[no-untyped-call]
_RAY_ENDS_ARGS = (_ro_i1, _ro_i1, _ro_f1, _int, _ro_f1, _int)


@_jit(
    _ENDS(_t.Array(_t.uint8, 1, "C", readonly=True), *_RAY_ENDS_ARGS),
    _ENDS(_t.Array(_t.uint16, 1, "C", readonly=True), *_RAY_ENDS_ARGS),
)
def ray_ends(code: npt.NDArray[Any], bins: IntArray, n_in: IntArray,
             range_cells: npt.NDArray[np.float64], edge: int, t_flat: npt.NDArray[np.float64],
             k_max: int) -> tuple[npt.NDArray[np.float64], BoolArray]:  # fmt: skip
    """Where each grid-model ray stopped and whether an obstacle stopped it
    (:meth:`~worldsim.scantable.ScanTable.look`): its first stop ``k = code & (edge - 1)``
    stops it when ``k < n_in`` (its template cells in range), at ``t_flat[bin * (k_max + 1)
    + k]``, a hit unless the stop is the grid edge (``code >= edge``); else it runs its
    whole ``range_cells``."""
    n = code.size
    t_end = np.empty(n, np.float64)
    hit = np.empty(n, np.bool_)
    low = edge - 1
    for i in range(n):
        c = np.intp(code[i])
        k = c & low
        if k < n_in[i]:
            t_end[i] = t_flat[bins[i] * (k_max + 1) + k]
            hit[i] = c < edge
        else:
            t_end[i] = range_cells[i]
            hit[i] = False
    return t_end, hit


def warm() -> None:
    """Nothing left to do: the kernels were compiled, or loaded from the cache, when this
    module was imported (set-up calls it to say so)."""
