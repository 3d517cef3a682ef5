"""The world: a static occupancy grid with bog terrain, its coordinate frame and explorable area.

Coordinate convention (stated once, used everywhere in ``worldsim``)
-----------------------------------------------------------------------
* Cell space: ``(row, col)``; row 0 is the **top** row of the grid, rows grow downward,
  columns grow to the right.  Arrays are indexed ``grid[row, col]``.
* World space: metres, origin at the **top-left corner** of cell ``(0, 0)``; ``x`` grows with
  the column (east), ``y`` grows with the row (downward, "y-down", like an image).
  Cell ``(r, c)`` covers ``[c*s, (c+1)*s) x [r*s, (r+1)*s)`` with ``s = cell_size``.
* Headings are radians measured from ``+x`` toward ``+y`` (on screen: clockwise), so a
  unit step at heading ``theta`` is ``(cos theta, sin theta)`` in ``(x, y)``.

ROS map_server files use a y-up frame whose origin is the lower-left pixel; the conversion
is done only in :mod:`worldsim.formats` / :mod:`worldsim.files`.

Explorable area: the free cells 4-connected to a free cell of the start area.  Pockets of free
cells that cannot be reached are excluded from it (they stay free; nobody is expected to
explore them).  The same rule applies to generated and loaded worlds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

BoolGrid = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """A static world.

    ``occupied[row, col]`` and ``bog[row, col]`` are boolean grids of the same shape; bog is only
    ever set on free cells.  ``cell_size`` is the side of a square cell in metres.
    ``explorable`` marks free cells reachable from the start area (see module docstring).
    ``start`` is the start-area centre ``(x, y)`` in metres and ``start_radius_m`` its radius.
    """

    occupied: BoolGrid
    bog: BoolGrid
    cell_size: float
    explorable: BoolGrid
    start: tuple[float, float]
    start_radius_m: float = 1.0

    def __post_init__(self) -> None:
        if self.occupied.ndim != 2 or self.occupied.size == 0:
            raise ValueError(f"occupied must be a non-empty 2-D grid, got {self.occupied.shape}")
        for name in ("bog", "explorable"):
            arr = getattr(self, name)
            if arr.shape != self.occupied.shape:
                raise ValueError(f"{name} has shape {arr.shape}, occupied {self.occupied.shape}")
        if not (self.cell_size > 0 and math.isfinite(self.cell_size)):
            raise ValueError(f"cell_size must be positive metres, got {self.cell_size}")
        for arr in (self.occupied, self.bog, self.explorable):
            arr.setflags(write=False)

    # -- sizes -------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        """Number of grid rows (cells along y)."""
        return int(self.occupied.shape[0])

    @property
    def cols(self) -> int:
        """Number of grid columns (cells along x)."""
        return int(self.occupied.shape[1])

    @property
    def width_m(self) -> float:
        """Extent along x in metres."""
        return self.cols * self.cell_size

    @property
    def height_m(self) -> float:
        """Extent along y in metres."""
        return self.rows * self.cell_size

    @property
    def cell_area_m2(self) -> float:
        """Area of one cell in m²."""
        return self.cell_size * self.cell_size

    @property
    def free_area_m2(self) -> float:
        """Area of all free (not occupied) cells in m²."""
        return float(np.count_nonzero(~self.occupied)) * self.cell_area_m2

    @property
    def explorable_area_m2(self) -> float:
        """Area of the explorable cells in m²."""
        return float(np.count_nonzero(self.explorable)) * self.cell_area_m2

    @property
    def obstacle_fraction(self) -> float:
        """Occupied cells over all cells (0..1)."""
        return float(np.count_nonzero(self.occupied)) / self.occupied.size

    @property
    def bog_fraction(self) -> float:
        """Bog cells over all cells (0..1)."""
        return float(np.count_nonzero(self.bog)) / self.bog.size

    # -- coordinates -------------------------------------------------------------------
    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """The ``(row, col)`` of the cell holding point ``(x, y)`` metres (may be off the grid)."""
        return math.floor(y / self.cell_size), math.floor(x / self.cell_size)

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """The centre ``(x, y)`` in metres of cell ``(row, col)``."""
        return (col + 0.5) * self.cell_size, (row + 0.5) * self.cell_size

    def in_bounds(self, x: float, y: float) -> bool:
        """Whether the point ``(x, y)`` metres lies inside the grid."""
        return 0.0 <= x < self.width_m and 0.0 <= y < self.height_m

    def is_free(self, x: float, y: float) -> bool:
        """Whether the point ``(x, y)`` metres lies in a free cell inside the grid."""
        if not self.in_bounds(x, y):
            return False
        r, c = self.world_to_cell(x, y)
        return not bool(self.occupied[r, c])


def start_area_mask(
    shape: tuple[int, int], cell_size: float, start: tuple[float, float], radius_m: float
) -> BoolGrid:
    """Cells whose centres lie within ``radius_m`` metres of ``start`` ``(x, y)``."""
    rows, cols = shape
    yc = (np.arange(rows) + 0.5) * cell_size
    xc = (np.arange(cols) + 0.5) * cell_size
    d2 = (yc[:, None] - start[1]) ** 2 + (xc[None, :] - start[0]) ** 2
    mask: BoolGrid = d2 <= radius_m * radius_m
    return mask


def _run_labels(free: BoolGrid) -> npt.NDArray[np.intp]:
    """Label maximal horizontal runs of free cells (row by row); blocked cells get -1."""
    rows, cols = free.shape
    starts = free.copy()
    starts[:, 1:] &= ~free[:, :-1]
    labels = np.cumsum(starts.ravel()).reshape(rows, cols) - 1
    labels[~free] = -1
    return labels


def reachable_from(free: BoolGrid, seeds: BoolGrid) -> BoolGrid:
    """Free cells 4-connected to any free seed cell.

    Vectorised flood fill: reachability spreads along whole horizontal runs, then whole
    vertical runs, until nothing changes (iterations ≈ number of turns, not path length).
    """
    reach = seeds & free
    if not reach.any():
        return reach
    h_lab = _run_labels(free)
    v_lab = _run_labels(free.T).T
    h_n = int(h_lab.max()) + 1
    v_n = int(v_lab.max()) + 1
    hf, vf = h_lab[free], v_lab[free]
    count = int(np.count_nonzero(reach))
    while True:
        for flat, n in ((hf, h_n), (vf, v_n)):
            hit = np.bincount(flat, weights=reach[free], minlength=n) > 0
            reach = np.zeros_like(free)
            reach[free] = hit[flat]
        new_count = int(np.count_nonzero(reach))
        if new_count == count:
            return reach
        count = new_count


def make_world(
    occupied: BoolGrid,
    bog: BoolGrid,
    cell_size: float,
    start: tuple[float, float] | None = None,
    start_radius_m: float = 1.0,
) -> World:
    """Build a :class:`World`, computing the explorable area.

    ``start`` defaults to the centre of the free cell nearest the grid centre that belongs to the
    largest 4-connected free region (so loaded maps get a sensible start).  Bog on occupied
    cells is dropped.
    """
    occ = np.ascontiguousarray(occupied, dtype=np.bool_).copy()
    free = ~occ
    bog_clean = np.ascontiguousarray(bog, dtype=np.bool_) & free
    if not free.any():
        raise ValueError("world has no free cell")
    if start is None:
        start = _default_start(free, cell_size)
    seeds = start_area_mask(occ.shape, cell_size, start, start_radius_m)
    if not (seeds & free).any():
        # Always seed with at least the cell containing the start point if it is free.
        r, c = int(start[1] // cell_size), int(start[0] // cell_size)
        if 0 <= r < occ.shape[0] and 0 <= c < occ.shape[1]:
            seeds[r, c] = True
    explorable = reachable_from(free, seeds)
    return World(
        occupied=occ,
        bog=bog_clean,
        cell_size=float(cell_size),
        explorable=explorable,
        start=(float(start[0]), float(start[1])),
        start_radius_m=float(start_radius_m),
    )


def _default_start(free: BoolGrid, cell_size: float) -> tuple[float, float]:
    """Centre of the free cell nearest the grid centre within the largest free region."""
    rows, cols = free.shape
    remaining = free.copy()
    best: BoolGrid | None = None
    best_n = 0
    # Peel off regions largest-first; stop when what is left cannot beat the best.
    while remaining.any() and int(np.count_nonzero(remaining)) > best_n:
        r0, c0 = np.argwhere(remaining)[0]
        seed = np.zeros_like(free)
        seed[r0, c0] = True
        region = reachable_from(free, seed)
        n = int(np.count_nonzero(region))
        if n > best_n:
            best, best_n = region, n
        remaining &= ~region
    assert best is not None
    rr, cc = np.nonzero(best)
    d2 = (rr + 0.5 - rows / 2) ** 2 + (cc + 0.5 - cols / 2) ** 2
    i = int(np.argmin(d2))
    return (float(cc[i]) + 0.5) * cell_size, (float(rr[i]) + 0.5) * cell_size
