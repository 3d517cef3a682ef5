"""Local worlds: the square tiles a planner cuts the global world into (paper §5).

Size rule (the paper leaves it open; DESIGN.md asks for it to be stated)
    A local world must fit the weakest explorer of the team:

    * memory — the explorer holds its local world's map at ``bytes_per_cell`` bytes per
      cell, so ``side <= isqrt(memory_kib * 1024 / bytes_per_cell)`` cells;
    * sensor — from the centre of its local world the explorer's line scanner reaches every
      corner, i.e. the half-diagonal ``side / sqrt 2 <= sensor_range_m``, so
      ``side <= sqrt 2 * sensor_range_m / cell_size_m`` cells.

    ``side_max`` is the smaller of the two (over all workers).  It is then snapped so the
    world tiles evenly: the largest divisor of ``gcd(rows, cols)`` not above ``side_max``;
    if that divisor is below ``side_max / 2`` (awkward map sizes) we keep ``side_max`` and
    the last row/column of tiles is smaller.  For the default 38.4 m world at 0.1 m
    (384 x 384 cells): a 3.5 m laser gives side 48 (4.8 m, 8 x 8 local worlds), a 5 m laser
    side 64 (6.4 m, 6 x 6), a 3 m laser side 32 (3.2 m, 12 x 12).

Neighbourhood graph
    8-adjacent (tiles sharing an edge or a corner), matching 8-connected motion.

Ids
    Row-major over tiles: ``id = tile_row * grid_cols + tile_col``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.exploration.grid import Cell, check_cell
from agents.exploration.occupancy import reachable_unknown


@dataclass(frozen=True, slots=True)
class WorkerCapabilities:
    """What bounds a local world's size: memory (KiB) and line-scanner range (metres)."""

    memory_kib: float
    sensor_range_m: float

    def __post_init__(self) -> None:
        if not self.memory_kib > 0:
            raise ValueError(f"memory_kib must be positive, got {self.memory_kib!r}")
        if not self.sensor_range_m > 0:
            raise ValueError(f"sensor_range_m must be positive, got {self.sensor_range_m!r}")


@dataclass(frozen=True, slots=True)
class LocalWorld:
    """One tile: cells ``[row0, row1) x [col0, col1)`` of the global grid."""

    id: int
    row0: int
    col0: int
    row1: int
    col1: int

    @property
    def n_cells(self) -> int:
        return (self.row1 - self.row0) * (self.col1 - self.col0)

    @property
    def centre(self) -> tuple[float, float]:
        """Centre in fractional cell coordinates ``(row, col)``."""
        return ((self.row0 + self.row1 - 1) / 2.0, (self.col0 + self.col1 - 1) / 2.0)

    @property
    def bounds(self) -> tuple[int, int, int, int]:
        """``(row0, col0, row1, col1)``, ends exclusive."""
        return (self.row0, self.col0, self.row1, self.col1)

    def contains(self, cell: Cell) -> bool:
        return self.row0 <= cell[0] < self.row1 and self.col0 <= cell[1] < self.col1

    def area_m2(self, cell_size_m: float) -> float:
        return self.n_cells * cell_size_m**2


def local_world_side_cells(
    shape: tuple[int, int],
    cell_size_m: float,
    workers: Sequence[WorkerCapabilities],
    *,
    bytes_per_cell: int = 1,
) -> int:
    """Side of a local world in cells from the workers' capabilities (module docstring)."""
    if not workers:
        raise ValueError("workers must not be empty")
    if cell_size_m <= 0:
        raise ValueError(f"cell_size_m must be positive, got {cell_size_m!r}")
    if bytes_per_cell <= 0:
        raise ValueError(f"bytes_per_cell must be positive, got {bytes_per_cell!r}")
    memory_cells = min(int(w.memory_kib * 1024) // bytes_per_cell for w in workers)
    side_memory = math.isqrt(memory_cells)
    side_sensor = math.floor(math.sqrt(2.0) * min(w.sensor_range_m for w in workers) / cell_size_m)
    side_max = max(1, min(side_memory, side_sensor, max(shape)))
    g = math.gcd(shape[0], shape[1])
    divisor = max(d for d in range(1, min(g, side_max) + 1) if g % d == 0)
    return divisor if 2 * divisor >= side_max else side_max


@dataclass(frozen=True, slots=True)
class LocalWorlds:
    """The tiling of a ``shape`` grid into square local worlds of ``side_cells`` cells."""

    shape: tuple[int, int]
    cell_size_m: float
    side_cells: int
    grid_rows: int
    grid_cols: int
    worlds: tuple[LocalWorld, ...]
    neighbours: tuple[tuple[int, ...], ...]

    @classmethod
    def with_side(cls, shape: tuple[int, int], cell_size_m: float, side_cells: int) -> LocalWorlds:
        """Tile ``shape`` into squares of ``side_cells`` (edge tiles may be smaller)."""
        rows, cols = shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"shape must be positive, got {shape!r}")
        if side_cells <= 0:
            raise ValueError(f"side_cells must be positive, got {side_cells!r}")
        gr, gc = -(-rows // side_cells), -(-cols // side_cells)
        worlds = tuple(
            LocalWorld(
                id=tr * gc + tc,
                row0=tr * side_cells,
                col0=tc * side_cells,
                row1=min((tr + 1) * side_cells, rows),
                col1=min((tc + 1) * side_cells, cols),
            )
            for tr in range(gr)
            for tc in range(gc)
        )
        neighbours = tuple(
            tuple(
                (tr + dr) * gc + (tc + dc)
                for dr in (-1, 0, 1)
                for dc in (-1, 0, 1)
                if (dr or dc) and 0 <= tr + dr < gr and 0 <= tc + dc < gc
            )
            for tr in range(gr)
            for tc in range(gc)
        )
        return cls(
            shape=(rows, cols),
            cell_size_m=float(cell_size_m),
            side_cells=side_cells,
            grid_rows=gr,
            grid_cols=gc,
            worlds=worlds,
            neighbours=neighbours,
        )

    @classmethod
    def from_capabilities(
        cls,
        shape: tuple[int, int],
        cell_size_m: float,
        workers: Sequence[WorkerCapabilities],
        *,
        bytes_per_cell: int = 1,
    ) -> LocalWorlds:
        """Tile by the size rule of :func:`local_world_side_cells`."""
        side = local_world_side_cells(shape, cell_size_m, workers, bytes_per_cell=bytes_per_cell)
        return cls.with_side(shape, cell_size_m, side)

    def __len__(self) -> int:
        return len(self.worlds)

    @property
    def side_m(self) -> float:
        return self.side_cells * self.cell_size_m

    def world_at(self, cell: Cell) -> int:
        """Id of the local world containing ``cell``."""
        check_cell(cell, self.shape, "cell")
        return (cell[0] // self.side_cells) * self.grid_cols + cell[1] // self.side_cells

    def are_neighbours(self, a: int, b: int) -> bool:
        return b in self.neighbours[a]

    def unexplored_area_m2(
        self,
        states: npt.ArrayLike,
        seeds: tuple[Cell, ...] = (),
        exclude: npt.NDArray[np.bool_] | None = None,
    ) -> tuple[float, ...]:
        """Per local world, the unexplored area in m²: reachable unknown cells × cell area.

        ``states`` are :class:`~agents.exploration.occupancy.CellState` values for the whole
        grid; "reachable" is :func:`~agents.exploration.occupancy.reachable_unknown`
        (``seeds``: robot poses), so sealed pockets count as explored.  Cells set in
        ``exclude`` (whole grid) are not counted, though unknown cells beyond them may be
        reached through them.
        """
        s = np.asarray(states)
        if s.shape != self.shape:
            raise ValueError(f"states has shape {s.shape}, expected {self.shape}")
        mask = reachable_unknown(s, seeds)
        if exclude is not None:
            if exclude.shape != self.shape:
                raise ValueError(f"exclude has shape {exclude.shape}, expected {self.shape}")
            mask = mask & ~exclude
        return self._per_world_m2(mask)

    def needs_special_drive(
        self, bog: npt.ArrayLike, *, min_fraction: float = 0.0
    ) -> tuple[bool, ...]:
        """Per local world: does it hold terrain needing a special drive (reallocation rule 5)?

        ``bog`` is the planner's bog mask for the whole grid.  A local world needs a special
        drive if its bog fraction exceeds ``min_fraction`` (default: any bog cell).
        """
        b = np.asarray(bog, dtype=np.bool_)
        if b.shape != self.shape:
            raise ValueError(f"bog has shape {b.shape}, expected {self.shape}")
        if not 0.0 <= min_fraction < 1.0:
            raise ValueError(f"min_fraction must be in [0, 1), got {min_fraction!r}")
        return tuple(
            float(np.count_nonzero(b[w.row0 : w.row1, w.col0 : w.col1])) > min_fraction * w.n_cells
            for w in self.worlds
        )

    def _per_world_m2(self, mask: npt.NDArray[np.bool_]) -> tuple[float, ...]:
        a = self.cell_size_m**2
        return tuple(
            float(np.count_nonzero(mask[w.row0 : w.row1, w.col0 : w.col1])) * a
            for w in self.worlds
        )
