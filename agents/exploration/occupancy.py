"""Occupancy mapping from line scans, mergeable patches, explored area, ROS export.

Update rule (integer log-odds, per cell)
    Each cell holds an integer log-odds ``L`` (0 = no evidence) and an ``observed`` flag.
    One scan adds ``+hit_step`` to every cell a ray *ended in* (a hit) and ``-free_step``
    to every cell a ray passed through, once per cell per scan (a cell both hit and passed
    through in one scan counts as hit only).  ``L`` is clamped to ``[-clamp, +clamp]`` so a
    cell can change its mind after a bounded number of contrary scans.  State:

    * unknown  — never observed;
    * occupied — ``L > 0`` (so only a cell some ray ended in can be occupied);
    * free     — observed and ``L <= 0``.

    Integers make merging exact and deterministic; the default steps (+2 / -1, clamp 8)
    mean one hit outweighs one pass-through and a wrongly hit cell clears after a few scans.

Patches (what the live system sends over the network)
    A robot's map accumulates its *own* raw increments since the last patch;
    :meth:`OccupancyMap.take_patch` hands them out as a :class:`MapPatch` (flat row-major
    cell indices and integer log-odds deltas, read-only arrays) and starts a new one.  The manager
    :meth:`OccupancyMap.merge` s patches from all robots by adding the deltas (log-odds
    fusion of independent evidence) and clamping.  Each patch carries ``(source, seq)``; a
    map merges a given ``(source, seq)`` only once, so at-least-once delivery is safe.
    Merging is order-independent except where clamping saturates; the runtime merges in a
    fixed (sender, seq) order, which keeps runs deterministic.

Export
    :meth:`OccupancyMap.to_occupancy_grid` returns ROS ``nav_msgs/OccupancyGrid`` values
    (-1 unknown, 0 free, 100 occupied), row-major ``data[row * width + col]``: with the map
    origin at (0, 0) and ``x = (col + 0.5) * res``, ``y = (row + 0.5) * res`` this is ROS's
    ``data[y_index * width + x_index]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from agents.exploration.grid import Cell
from agents.exploration.kernels import (
    apply_scan,
    fill4,
    flood4,
    merge_cells,
    reachable_unknown_cells,
)


class CellState(IntEnum):
    """Cell states, numerically equal to ROS OccupancyGrid values."""

    UNKNOWN = -1
    FREE = 0
    OCCUPIED = 100


# The states as int8 scalars, for comparing whole grids of them: numpy takes an IntEnum
# member for an int64 value (not a Python int, whose type yields to the array's), so
# ``grid == CellState.OCCUPIED`` casts an int8 grid to int64 before comparing — 60 µs for
# 384² cells against 6.5 µs with these; the booleans are the same.
GRID_UNKNOWN = np.int8(CellState.UNKNOWN)
GRID_FREE = np.int8(CellState.FREE)
GRID_OCCUPIED = np.int8(CellState.OCCUPIED)


@dataclass(frozen=True, slots=True, eq=False)
class MapPatch:
    """A compact set of cell updates from one robot (read-only numpy arrays).

    ``indices`` are flat row-major indices into a grid of ``shape`` (``row * cols + col``,
    ``int64``), unique; ``deltas`` the integer log-odds change of each (``int32``; see the
    module docstring; a delta of 0 still marks the cell observed).  Any integer sequence is
    taken and copied into read-only arrays.  ``(source, seq)`` identifies the patch for
    duplicate suppression; ``seq`` counts from 1 per source.

    Arrays, not tuples of ints: a patch is made from arrays and merged as arrays, and the
    round trip through Python ints (with a ``set`` for the uniqueness check) was a tenth
    of an explorer's step.
    """

    source: str
    seq: int
    shape: tuple[int, int]
    indices: npt.NDArray[np.int64]
    deltas: npt.NDArray[np.int32]

    def __post_init__(self) -> None:
        idx = np.array(self.indices, dtype=np.int64).reshape(-1)
        delta = np.array(self.deltas, dtype=np.int32).reshape(-1)
        if idx.size != delta.size:
            raise ValueError(f"indices and deltas differ in length: {idx.size} != {delta.size}")
        if self.seq < 0:
            raise ValueError(f"seq must be >= 0, got {self.seq}")
        rows, cols = self.shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"shape must be positive, got {self.shape}")
        n = rows * cols
        if idx.size and (int(idx.min()) < 0 or int(idx.max()) >= n):
            raise ValueError(f"indices must lie in [0, {n}) for shape {self.shape}")
        if idx.size > 1 and not bool(np.all(idx[1:] > idx[:-1])):  # sorted: distinct
            ordered = np.sort(idx)
            if not bool(np.all(ordered[1:] != ordered[:-1])):
                raise ValueError("indices must be unique")
        idx.flags.writeable = False
        delta.flags.writeable = False
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "deltas", delta)

    def __len__(self) -> int:
        return int(self.indices.size)

    @property
    def is_empty(self) -> bool:
        return self.indices.size == 0


_NO_CELLS = np.zeros(0, np.int64)
_NO_DELTAS = np.zeros(0, np.int32)


class OccupancyMap:
    """A grid of integer log-odds built from line scans (see the module docstring).

    Mutable by design (it is an accumulator, like a sans-IO connection object); the values
    it hands out — states, patches, exports — are copies or frozen.
    """

    __slots__ = (
        "_clamp",
        "_free_step",
        "_has_pending",
        "_hit_step",
        "_logodds",
        "_merged",
        "_observed",
        "_pending",
        "_pending_mask",
        "_revision",
        "_scratch",
        "_seq",
        "_states",
        "cell_size_m",
        "shape",
        "source",
    )

    def __init__(
        self,
        shape: tuple[int, int],
        cell_size_m: float,
        *,
        source: str = "",
        hit_step: int = 2,
        free_step: int = 1,
        clamp: int = 8,
    ) -> None:
        rows, cols = shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"shape must be positive, got {shape!r}")
        if cell_size_m <= 0:
            raise ValueError(f"cell_size_m must be positive, got {cell_size_m!r}")
        if hit_step <= 0 or free_step <= 0 or clamp < max(hit_step, free_step):
            raise ValueError(
                f"need hit_step > 0, free_step > 0, clamp >= both; got "
                f"hit_step={hit_step}, free_step={free_step}, clamp={clamp}"
            )
        self.shape = (int(rows), int(cols))
        self.cell_size_m = float(cell_size_m)
        self.source = source
        self._hit_step = hit_step
        self._free_step = free_step
        self._clamp = clamp
        self._logodds = np.zeros(self.shape, dtype=np.int16)
        self._observed = np.zeros(self.shape, dtype=np.bool_)
        # The cell states, kept up to date cell by cell as scans and patches touch cells:
        # every brain reads them whole at each new revision, and deriving them from the
        # log-odds each time was a pass over the grid (0.17 ms on a Table 1 map, 2.6 % of
        # a run); the tests compare them with that derivation after every change.
        self._states = np.full(self.shape, CellState.UNKNOWN, dtype=np.int8)
        self._pending = np.zeros(self.shape, dtype=np.int32)
        self._pending_mask = np.zeros(self.shape, dtype=np.bool_)
        self._has_pending = False  # an explorer takes a patch every step, most of them empty
        self._scratch = np.zeros(rows * cols, dtype=np.uint8)  # apply_scan's, left all 0
        self._seq = 0
        self._revision = 0
        self._merged: dict[str, set[int]] = {}

    @property
    def revision(self) -> int:
        """Counts the changes to the map's cells: equal revisions, equal :meth:`states`."""
        return self._revision

    # -- sensing ------------------------------------------------------------------------

    def update_scan(
        self,
        free_rows: npt.ArrayLike,
        free_cols: npt.ArrayLike,
        hit_rows: npt.ArrayLike,
        hit_cols: npt.ArrayLike,
    ) -> int:
        """Apply one line scan: cells rays passed through, and cells rays ended in (hits).

        Returns the number of distinct cells updated.  Raises ``ValueError`` naming the
        argument for mismatched lengths or cells outside the grid.
        """
        free = self._flat(free_rows, free_cols, "free")
        hit = self._flat(hit_rows, hit_cols, "hit")
        n = apply_scan(
            self._logodds.reshape(-1), self._observed.reshape(-1), self._states.reshape(-1),
            self._pending.reshape(-1),
            self._pending_mask.reshape(-1), self._scratch, free, hit, self._free_step,
            self._hit_step, self._clamp,
        )  # fmt: skip
        if n:
            self._revision += 1
            self._has_pending = True
        return int(n)

    def _flat(self, rows: npt.ArrayLike, cols: npt.ArrayLike, name: str) -> npt.NDArray[np.int64]:
        """Flat indices (duplicates kept) of cells given as rows and columns, checked."""
        r = np.asarray(rows, dtype=np.int64).reshape(-1)
        c = np.asarray(cols, dtype=np.int64).reshape(-1)
        if r.shape != c.shape:
            raise ValueError(f"{name}_rows and {name}_cols differ in length: {r.size} != {c.size}")
        h, w = self.shape
        if r.size and (r.min() < 0 or r.max() >= h or c.min() < 0 or c.max() >= w):
            raise ValueError(f"{name} cells lie outside the {h}x{w} grid")
        out: npt.NDArray[np.int64] = r * w + c
        return out

    def _apply(self, idx: npt.NDArray[np.int64], delta: npt.NDArray[np.int32]) -> None:
        merge_cells(self._logodds.reshape(-1), self._observed.reshape(-1),
                    self._states.reshape(-1), idx, delta, self._clamp)  # fmt: skip
        if idx.size:
            self._revision += 1

    # -- patches ------------------------------------------------------------------------

    def take_patch(self) -> MapPatch:
        """The cells this map observed itself since the last patch, as a :class:`MapPatch`.

        Resets the pending set; the patch gets the next ``seq`` of this map's ``source``.
        Cells learnt through :meth:`merge` are never re-sent.
        """
        self._seq += 1
        if not self._has_pending:
            return MapPatch(source=self.source, seq=self._seq, shape=self.shape,
                            indices=_NO_CELLS, deltas=_NO_DELTAS)  # fmt: skip
        idx = np.flatnonzero(self._pending_mask)
        flat = self._pending.reshape(-1)
        deltas = flat[idx]
        patch = MapPatch(
            source=self.source,
            seq=self._seq,
            shape=self.shape,
            indices=idx,
            deltas=deltas,
        )
        flat[idx] = 0  # only what was written: cheaper than clearing the grid
        self._pending_mask.reshape(-1)[idx] = False
        self._has_pending = False
        return patch

    def merge(self, patch: MapPatch) -> bool:
        """Add a patch's log-odds deltas (clamped); ``False`` if this ``(source, seq)`` was
        merged before (then nothing changes).  Raises ``ValueError`` on a shape mismatch."""
        if patch.shape != self.shape:
            raise ValueError(f"patch shape {patch.shape} does not match map shape {self.shape}")
        seen = self._merged.setdefault(patch.source, set())
        if patch.seq in seen:
            return False
        seen.add(patch.seq)
        if patch.indices.size:
            self._apply(patch.indices, patch.deltas)
        return True

    # -- reading ------------------------------------------------------------------------

    def states(self) -> npt.NDArray[np.int8]:
        """A copy of the cell states as ``int8`` :class:`CellState` values (-1 / 0 / 100)."""
        return self._states.copy()

    def state(self, cell: Cell) -> CellState:
        r, c = cell
        if not self._observed[r, c]:
            return CellState.UNKNOWN
        return CellState.OCCUPIED if self._logodds[r, c] > 0 else CellState.FREE

    def logodds(self) -> npt.NDArray[np.int16]:
        """A copy of the integer log-odds grid."""
        return self._logodds.copy()

    def occupied_mask(self) -> npt.NDArray[np.bool_]:
        return self._logodds > 0

    def unknown_mask(self) -> npt.NDArray[np.bool_]:
        return ~self._observed

    def free_mask(self) -> npt.NDArray[np.bool_]:
        return self._observed & (self._logodds <= 0)

    def blocked_mask(self, *, unknown_blocked: bool = False) -> npt.NDArray[np.bool_]:
        """Planning mask: known-occupied cells, plus unknown ones if ``unknown_blocked``.

        The default is the planners' optimistic policy (unknown cells are free; replan on
        discovery, see :mod:`agents.exploration.astar`).
        """
        blocked = self.occupied_mask()
        if unknown_blocked:
            blocked |= ~self._observed
        return blocked

    def explored_area_m2(self) -> float:
        """Observed area in m² (free + occupied cells times the cell area)."""
        return float(np.count_nonzero(self._observed)) * self.cell_size_m**2

    def to_occupancy_grid(self) -> OccupancyGridExport:
        """ROS OccupancyGrid semantics (-1 / 0 / 100), row-major (see module docstring)."""
        return OccupancyGridExport(
            width=self.shape[1],
            height=self.shape[0],
            resolution_m=self.cell_size_m,
            data=tuple(int(v) for v in self.states().reshape(-1)),
        )


@dataclass(frozen=True, slots=True)
class OccupancyGridExport:
    """ROS ``nav_msgs/OccupancyGrid`` content: ``data[row * width + col]`` in {-1, 0, 100}."""

    width: int
    height: int
    resolution_m: float
    data: tuple[int, ...]


def reachable_unknown(states: npt.ArrayLike, seeds: tuple[Cell, ...] = ()) -> npt.NDArray[np.bool_]:
    """Unknown cells that could still be observed: the unknown-cell policy for "unexplored".

    A cell counts if it is unknown and 4-connected through non-occupied cells (free or
    unknown) to a known-free cell or to a ``seeds`` cell (robot poses).  Unknown pockets
    sealed off by occupied cells — e.g. the inside of an obstacle, which a line scanner
    never sees — are not counted.  4-connectivity matches the 8-connected, no-corner-
    cutting motion model (both reach the same cells) and cannot leak through a diagonal
    staircase of occupied cells.  If nothing is known and no seeds are given, every
    unknown cell counts (nothing can be ruled out yet).
    """
    s = np.asarray(states)
    if s.ndim != 2:
        raise ValueError(f"states must be a 2-D grid, got shape {s.shape}")
    if s.dtype != np.int8:
        # Another integer dtype holding -1 / 0 / 100 compares as the int8 values do.
        s = np.where(s == GRID_UNKNOWN, -1, np.where(s == GRID_FREE, 0, 100))
    # The fill runs through unknown cells only, from those next to a free cell and the
    # unknown seeds: the same cells as a fill through every non-occupied cell from the
    # free ones and the seeds (a path from an unknown cell to a free one or a seed first
    # leaves the unknown cells onto a free one, or reaches an unknown seed), but it visits
    # the unknown cells left, not the whole explored map (the planner's fill was a
    # twentieth of a Table 1 run's CPU).  One compiled pass (:func:`~agents.exploration.
    # kernels.reachable_unknown_cells`) finds those starts and fills from them.
    rows, cols = s.shape
    seed_r = np.fromiter((int(r) for r, _ in seeds), np.int64, len(seeds))
    seed_c = np.fromiter((int(c) for _, c in seeds), np.int64, len(seeds))
    flat = np.ascontiguousarray(s, dtype=np.int8).reshape(-1)
    return reachable_unknown_cells(flat, rows, cols, seed_r, seed_c).reshape(rows, cols)


def reaches_more_than(
    passable: npt.NDArray[np.bool_], seeds: npt.NDArray[np.bool_],
    target: npt.NDArray[np.bool_], limit: int,
) -> bool:  # fmt: skip
    """Whether more than ``limit`` cells of ``target`` are in ``connected_to(passable,
    seeds)`` — found by the same fill, stopped as soon as the answer is yes."""
    (p, sd, tg), rows, cols = _flat_grids(passable=passable, seeds=seeds, target=target)
    if limit < 0:
        return True  # no cells at all are already more
    out = np.zeros(rows * cols, np.bool_)
    return bool(fill4(p, sd, tg, rows, cols, int(limit), out) > limit)


def _flat_grids(**grids: npt.ArrayLike) -> tuple[list[npt.NDArray[np.bool_]], int, int]:
    """The boolean grids flattened (C order) for a fill kernel, with their rows and
    columns; a ValueError naming each shape unless all are one 2-D shape."""
    arrays = {k: np.ascontiguousarray(v, dtype=np.bool_) for k, v in grids.items()}
    first = next(iter(arrays.values()))
    if first.ndim != 2 or any(a.shape != first.shape for a in arrays.values()):
        named = [f"{k} {a.shape}" for k, a in arrays.items()]
        raise ValueError(f"{', '.join(named[:-1])} and {named[-1]} must be one 2-D shape")
    rows, cols = first.shape
    return [a.reshape(-1) for a in arrays.values()], rows, cols


def connected_to(
    passable: npt.NDArray[np.bool_], seeds: npt.NDArray[np.bool_]
) -> npt.NDArray[np.bool_]:
    """Cells of ``passable`` 4-connected (through ``passable``) to a ``seeds & passable`` cell.

    A compiled breadth-first fill from the seeds (:func:`~agents.exploration.kernels.flood4`);
    it was connected-component labelling (``scipy.ndimage.label``) and the components
    holding a seed — the same cells (the tests compare the two), at a third of the cost.
    """
    (p, sd), rows, cols = _flat_grids(passable=passable, seeds=seeds)
    return flood4(p, sd, rows, cols).reshape(rows, cols)
