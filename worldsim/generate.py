"""Random worlds as in the paper (§7): square worlds with obstacles at a given density and
rectangular bog patches, all from a seed.

Decisions (the paper gives only "randomly positioned obstacles at 5 % and 10 % density" and
"rectangular sections of boggy terrain that covered approximately 5 %"):

* Obstacles are axis-aligned blocks with sides drawn uniformly from ``obstacle_block_m``
  (default 0.2–0.8 m), placed uniformly until the occupied cells reach
  ``round(obstacle_density * cells)``; the last block is trimmed (row-major) so the density
  is exact to one cell over the whole grid.
* Bog patches are rectangles with sides from ``bog_patch_m`` (default 1–4 m), laid only on free
  cells until ``round(bog_fraction * cells)`` cells are bog (the last one trimmed the same way).
  Both fractions are over the whole grid.
* The start area (a disc of ``start_radius_m`` around ``start``, default the world centre) is
  kept clear of obstacles and bog.
* Connectivity: free pockets that obstacles cut off from the start area are left free but are
  not part of ``World.explorable`` (see :mod:`worldsim.world`).
"""

from __future__ import annotations

import math

import numpy as np

from worldsim.world import BoolGrid, World, make_world, start_area_mask


def _fill_rects(
    grid: BoolGrid,
    allowed: BoolGrid,
    target: int,
    side_cells: tuple[int, int],
    rng: np.random.Generator,
) -> None:
    """Set random rectangles of ``grid`` (only where ``allowed``) until ``target`` cells are set."""
    rows, cols = grid.shape
    count = int(np.count_nonzero(grid))
    lo, hi = side_cells
    if target > count + int(np.count_nonzero(allowed & ~grid)):
        raise ValueError(f"cannot place {target} cells: not enough room")
    stale = 0
    while count < target:
        h, w = (int(v) for v in rng.integers(lo, hi + 1, size=2))
        r = int(rng.integers(0, max(1, rows - h + 1)))
        c = int(rng.integers(0, max(1, cols - w + 1)))
        window = grid[r : r + h, c : c + w]
        new = allowed[r : r + h, c : c + w] & ~window
        n = int(np.count_nonzero(new))
        if n == 0:
            stale += 1
            if stale > 10_000:  # nearly full: fall back to single cells
                lo = hi = 1
            continue
        deficit = target - count
        if n > deficit:
            flat = new.ravel()
            keep = np.flatnonzero(flat)[:deficit]
            flat[:] = False
            flat[keep] = True
            n = deficit
        window |= new
        count += n


def generate_world(
    size_m: float = 38.4,
    cell_size: float = 0.1,
    obstacle_density: float = 0.10,
    bog_fraction: float = 0.05,
    seed: int = 0,
    *,
    start: tuple[float, float] | None = None,
    start_radius_m: float = 1.0,
    obstacle_block_m: tuple[float, float] = (0.2, 0.8),
    bog_patch_m: tuple[float, float] = (1.0, 4.0),
) -> World:
    """A random square world of side ``size_m`` metres with ``cell_size``-metre cells.

    ``obstacle_density`` and ``bog_fraction`` are fractions (0..1) of all cells; ``seed`` seeds a
    :class:`numpy.random.Generator`, so the same arguments give the same world, bit for bit.
    ``start`` is the start-area centre ``(x, y)`` in metres (default: the world centre).
    """
    if not (size_m > 0 and math.isfinite(size_m)):
        raise ValueError(f"size_m must be positive metres, got {size_m}")
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell_size must be positive metres, got {cell_size}")
    n = round(size_m / cell_size)
    if n < 2 or abs(n * cell_size - size_m) > 1e-6 * size_m:
        raise ValueError(f"size_m={size_m} is not a whole number (≥ 2) of cells of {cell_size} m")
    if not 0.0 <= obstacle_density <= 0.9:
        raise ValueError(f"obstacle_density must be in [0, 0.9], got {obstacle_density}")
    if not 0.0 <= bog_fraction <= 0.9:
        raise ValueError(f"bog_fraction must be in [0, 0.9], got {bog_fraction}")
    lo_b, hi_b = obstacle_block_m
    lo_p, hi_p = bog_patch_m
    if not (0 < lo_b <= hi_b and 0 < lo_p <= hi_p):
        raise ValueError(
            f"obstacle_block_m={obstacle_block_m} and bog_patch_m={bog_patch_m} need 0 < lo <= hi"
        )
    if start is None:
        start = (n * cell_size / 2.0, n * cell_size / 2.0)
    rng = np.random.default_rng(seed)
    shape = (n, n)
    clear = start_area_mask(shape, cell_size, start, start_radius_m)
    total = n * n

    def cells(m: float) -> int:
        return max(1, round(m / cell_size))

    occupied = np.zeros(shape, dtype=np.bool_)
    _fill_rects(occupied, ~clear, round(obstacle_density * total), (cells(lo_b), cells(hi_b)), rng)
    bog = np.zeros(shape, dtype=np.bool_)
    bog_target = round(bog_fraction * total)
    _fill_rects(bog, ~clear & ~occupied, bog_target, (cells(lo_p), cells(hi_p)), rng)
    return make_world(occupied, bog, cell_size, start=start, start_radius_m=start_radius_m)
