"""Grid conventions shared by every exploration algorithm.

Cells are ``(row, col)`` with row 0 at the top of the map and col 0 at the left.  A map of
``H x W`` cells with side ``cell_size_m`` metres covers ``W * cell_size_m`` by
``H * cell_size_m`` metres; the centre of cell ``(row, col)`` is at world coordinates
``x = (col + 0.5) * cell_size_m``, ``y = (row + 0.5) * cell_size_m`` (metres).  Flat indices
are row-major: ``index = row * W + col``.
"""

from __future__ import annotations

import math

Cell = tuple[int, int]
"""A grid cell ``(row, col)``."""

SQRT2 = math.sqrt(2.0)
"""Cost of one diagonal step, in cells."""

# The eight moves of an 8-connected grid as (d_row, d_col): orthogonal first.
MOVES_8: tuple[Cell, ...] = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def octile(a: Cell, b: Cell) -> float:
    """Octile distance between two cells in cells (diagonal step = sqrt 2).

    It is the exact shortest 8-connected distance on an empty grid, hence an admissible
    and consistent A* heuristic.
    """
    dr = abs(a[0] - b[0])
    dc = abs(a[1] - b[1])
    return float(dr + dc) + (SQRT2 - 2.0) * min(dr, dc)


def cell_centre_m(cell: Cell, cell_size_m: float) -> tuple[float, float]:
    """World coordinates ``(x, y)`` in metres of the centre of ``cell``."""
    return ((cell[1] + 0.5) * cell_size_m, (cell[0] + 0.5) * cell_size_m)


def cell_of_point(x_m: float, y_m: float, cell_size_m: float) -> Cell:
    """The cell ``(row, col)`` that contains the point ``(x, y)`` given in metres."""
    if cell_size_m <= 0:
        raise ValueError(f"cell_size_m must be positive, got {cell_size_m!r}")
    return (math.floor(y_m / cell_size_m), math.floor(x_m / cell_size_m))


def check_cell(cell: Cell, shape: tuple[int, int], name: str) -> None:
    """Raise ``ValueError`` naming ``name`` if ``cell`` lies outside a grid of ``shape``."""
    r, c = cell
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise ValueError(f"{name} {cell!r} is outside the {shape[0]}x{shape[1]} grid")
