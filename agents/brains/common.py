"""Helpers the brains share: cell encodings, patches, clearance inflation, waypoints,
and the monitoring-interval clock.

Conventions (see :mod:`protocol.bodies`): cells travel as little-endian int32 flat indices
``row * cols + col``; cell states as int8 (−1 unknown, 0 free, 100 occupied); log-odds
deltas as int8 (clipped to ±127, which loses nothing: a map clamps at ±8).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from agents.exploration import MapPatch, OccupancyMap
from agents.exploration.grid import Cell
from agents.exploration.kernels import dilate
from agents.exploration.occupancy import GRID_OCCUPIED, GRID_UNKNOWN
from protocol.bodies import GroupTask, Patch, Point
from protocol.messages import FollowPath, Waypoint

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Log-odds deltas that turn an unknown cell into the given state when seeding a map from
#: someone else's states (a free cell: one pass-through; an occupied cell: one hit).
_SEED_FREE = -1
_SEED_HIT = 2


def encode_cells(flat: npt.ArrayLike) -> bytes:
    """Flat indices → little-endian int32 bytes."""
    return np.asarray(flat, dtype="<i4").tobytes()


def decode_cells(blob: bytes) -> IntArray:
    """Little-endian int32 bytes → flat indices (int64)."""
    return np.frombuffer(blob, dtype="<i4").astype(np.int64)


def encode_areas(areas: Iterable[tuple[int, int, int, int]]) -> bytes:
    """Grid rectangles ``(row0, row1, col0, col1)`` → little-endian int32 quadruples."""
    return np.asarray(list(areas), dtype="<i4").reshape(-1).tobytes()


def decode_areas(blob: bytes) -> list[tuple[int, int, int, int]]:
    """Inverse of :func:`encode_areas`; a length that is no whole quadruple is refused."""
    if len(blob) % 16:
        raise ValueError(f"areas of {len(blob)} bytes: not a whole number of quadruples")
    q = np.frombuffer(blob, dtype="<i4").reshape(-1, 4)
    return [(int(a), int(b), int(c), int(d)) for a, b, c, d in q]


def decode_int8(blob: bytes) -> npt.NDArray[np.int32]:
    return np.frombuffer(blob, dtype=np.int8).astype(np.int32)


def bog_mask(task: GroupTask) -> BoolArray:
    """The group task's bog layer as a ``rows × cols`` boolean mask (all False if absent)."""
    n = task.rows * task.cols
    if not task.bog_bits:
        return np.zeros((task.rows, task.cols), dtype=np.bool_)
    bits = np.unpackbits(np.frombuffer(task.bog_bits, dtype=np.uint8), count=n)
    return bits.astype(np.bool_).reshape(task.rows, task.cols)


def pack_bog(mask: npt.ArrayLike) -> bytes:
    """A boolean mask → ``numpy.packbits`` bytes (the :class:`GroupTask` ``bog_bits``)."""
    return np.packbits(np.asarray(mask, dtype=np.bool_).reshape(-1)).tobytes()


def _first_of_each(
    idx: IntArray, values: npt.NDArray[Any]
) -> tuple[IntArray, npt.NDArray[Any]]:
    """``idx`` sorted and distinct, each with the value of its first occurrence.  Patches
    arrive sorted and distinct (a map's own ``take_patch``): then as they are, without the
    sort ``np.unique`` makes (the largest single item in a profile of the team)."""
    if idx.size < 2 or bool(np.all(idx[1:] > idx[:-1])):
        return idx, values
    idx, first = np.unique(idx, return_index=True)
    return idx, values[first]


def patch_body(patch: MapPatch, states: npt.NDArray[np.int8]) -> Patch:
    """A :class:`MapPatch` (own log-odds increments) as a wire :class:`Patch`."""
    idx = patch.indices
    deltas = np.clip(patch.deltas, -127, 127).astype(np.int8)
    return Patch(
        seq=patch.seq,
        cells=encode_cells(idx),
        states=states.reshape(-1)[idx].astype(np.int8).tobytes(),
        deltas=deltas.tobytes(),
    )


def map_patch(sender: str, body: Patch, shape: tuple[int, int]) -> MapPatch:
    """A wire :class:`Patch` as a mergeable :class:`MapPatch` from ``sender``.

    Uses the log-odds ``deltas`` when present, else seeds from ``states`` (free → one
    pass-through, occupied → one hit, unknown cells skipped).  Raises ValueError for a
    malformed patch (lengths differ, cells outside the grid).
    """
    idx = decode_cells(body.cells)
    if body.deltas:
        d = decode_int8(body.deltas)
    else:
        st = np.frombuffer(body.states, dtype=np.int8)
        if st.size != idx.size:
            raise ValueError(f"patch {body.seq} from {sender!r}: {idx.size} cells, "
                             f"{st.size} states")
        keep = st != GRID_UNKNOWN
        idx = idx[keep]
        d = np.where(st[keep] == GRID_OCCUPIED, _SEED_HIT, _SEED_FREE).astype(np.int32)
    if d.size != idx.size:
        raise ValueError(f"patch {body.seq} from {sender!r}: {idx.size} cells, {d.size} deltas")
    idx, d = _first_of_each(idx, d)
    return MapPatch(sender, body.seq, shape, idx, d)


def seed_unknown(
    grid: OccupancyMap, cells: IntArray, states: npt.NDArray[np.int8], source: str, seq: int
) -> int:
    """Merge someone else's cell ``states`` into ``grid`` where ``grid`` knows nothing yet
    (the merged cells never enter ``grid``'s own patches).  Returns the cells seeded."""
    if cells.size == 0:
        return 0
    unknown = grid.unknown_mask().reshape(-1)
    ok = (states != GRID_UNKNOWN) & unknown[cells]
    idx = cells[ok]
    if idx.size == 0:
        return 0
    d = np.where(states[ok] == GRID_OCCUPIED, _SEED_HIT, _SEED_FREE)
    idx, d = _first_of_each(idx, d)
    grid.merge(MapPatch(source, seq, grid.shape, idx, d))
    return int(idx.size)


def clearance_cells(
    radius_m: float, cell_size_m: float, margin_m: float = 0.01
) -> tuple[Cell, ...]:
    """Offsets ``(dr, dc)`` of the cells a disc of ``radius_m`` centred on a cell centre
    overlaps: those whose square comes closer than ``radius_m + margin_m`` to the centre."""
    r = (radius_m + margin_m) / cell_size_m
    k = math.ceil(r + 0.5)
    out: list[Cell] = []
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            near = math.hypot(max(abs(dr) - 0.5, 0.0), max(abs(dc) - 0.5, 0.0))
            if near < r:
                out.append((dr, dc))
    return tuple(out)


def inflate(occupied: BoolArray, offsets: Sequence[Cell], *, edge: bool = True) -> BoolArray:
    """Cells where a disc (given by its :func:`clearance_cells` offsets) would touch an
    occupied cell (or, with ``edge``, the grid border, which the world treats as a wall):
    :func:`~agents.exploration.kernels.dilate`."""
    occ = np.ascontiguousarray(occupied, dtype=np.bool_)
    h, w = occ.shape
    off = np.asarray(offsets, dtype=np.int64).reshape(-1, 2)
    dr, dc = np.ascontiguousarray(off[:, 0]), np.ascontiguousarray(off[:, 1])
    out: BoolArray = dilate(occ.reshape(-1), h, w, dr, dc, edge).reshape(h, w)
    return out


class Inflater:
    """:func:`inflate` (``edge=True``) of a whole grid that changes a little from call to
    call — an explorer's obstacles between two releases: only the cells within reach of
    the cells that changed are dilated again; the result is the same array of cells.

    The explorer inflated its whole map at every release it planned in (0.6–0.8 ms for
    384², a twentieth of a Table 1 run's CPU); a release changes the cells of a few scans,
    so what it dilates now is a window around them (comparing the grid with the last one
    costs ~0.04 ms)."""

    __slots__ = ("_kept", "offsets", "reach")

    def __init__(self, offsets: Sequence[Cell]) -> None:
        self.offsets = tuple(offsets)
        self.reach = max((max(abs(dr), abs(dc)) for dr, dc in self.offsets), default=0)
        # (the last grid, its inflation, the inflation of the border alone)
        self._kept: tuple[BoolArray, BoolArray, BoolArray] | None = None

    def __call__(self, occupied: BoolArray) -> BoolArray:
        """``inflate(occupied, offsets)``; read-only (it is kept for the next call)."""
        occ = np.ascontiguousarray(occupied, dtype=np.bool_)
        if self._kept is None or self._kept[0].shape != occ.shape:
            out = inflate(occ, self.offsets)
            edge = inflate(np.zeros(occ.shape, np.bool_), self.offsets)
        else:
            last, before, edge = self._kept
            changed = occ != last
            rows = np.flatnonzero(changed.any(axis=1))
            if rows.size == 0:
                return before
            cols = np.flatnonzero(changed.any(axis=0))
            h, w, k = occ.shape[0], occ.shape[1], self.reach
            # Cells whose result may change: within reach of the changed box; what they
            # depend on: within reach of those (off the grid is the edge band's part).
            r0, r1 = max(int(rows[0]) - k, 0), min(int(rows[-1]) + k + 1, h)
            c0, c1 = max(int(cols[0]) - k, 0), min(int(cols[-1]) + k + 1, w)
            a0, a1 = max(r0 - k, 0), min(r1 + k, h)
            b0, b1 = max(c0 - k, 0), min(c1 + k, w)
            part = inflate(occ[a0:a1, b0:b1], self.offsets, edge=False)
            out = before.copy()
            out[r0:r1, c0:c1] = part[r0 - a0 : r1 - a0, c0 - b0 : c1 - b0] | edge[r0:r1, c0:c1]
        out.flags.writeable = False
        self._kept = (occ.copy(), out, edge)
        return out


def thin(cells: Sequence[Cell]) -> list[Cell]:
    """The cells of an 8-connected path where its direction changes (plus the last): the
    polyline through them is the path itself."""
    if len(cells) <= 2:
        return list(cells[1:]) if len(cells) == 2 else list(cells)
    out: list[Cell] = []
    for k in range(1, len(cells) - 1):
        a, b, c = cells[k - 1], cells[k], cells[k + 1]
        if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
            out.append(b)
    out.append(cells[-1])
    return out


def to_metres(cells: Sequence[Cell], cell_size_m: float) -> list[tuple[float, float]]:
    return [((c + 0.5) * cell_size_m, (r + 0.5) * cell_size_m) for r, c in cells]


def follow(points: Sequence[tuple[float, float]]) -> FollowPath:
    return FollowPath(waypoints=tuple(Waypoint(x=x, y=y) for x, y in points))


def route_points(points: Sequence[tuple[float, float]]) -> tuple[Point, ...]:
    return tuple(Point(x=x, y=y) for x, y in points)


def cell_of(x: float, y: float, cell_size_m: float, shape: tuple[int, int]) -> Cell:
    """The cell holding ``(x, y)`` metres, clipped into the grid."""
    r = min(max(math.floor(y / cell_size_m), 0), shape[0] - 1)
    c = min(max(math.floor(x / cell_size_m), 0), shape[1] - 1)
    return (r, c)


def next_boundary(now: float, period: float) -> float:
    """The first multiple of ``period`` strictly after ``now`` (sim seconds)."""
    k = math.floor(now / period + 1e-9) + 1
    return k * period


def interval_index(t: float, period: float) -> int:
    """The monitoring interval that ends at boundary ``t`` (1 for the first)."""
    return max(round(t / period), 0)
