"""Shared helpers for the worldsim tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from worldsim.world import World, make_world

ARENA_MAP = (
    Path(__file__).resolve().parents[2].parent / "shared" / "data" / "movingai" / "arena.map"
)
needs_arena = pytest.mark.skipif(
    not ARENA_MAP.exists(), reason=f"MovingAI arena map not found at {ARENA_MAP}"
)


def grid_world(
    rows: list[str],
    cell: float = 0.1,
    start: tuple[float, float] | None = None,
    start_radius_m: float = 0.1,
) -> World:
    """A world from strings: ``#`` obstacle, ``~`` bog, anything else free."""
    occ = np.array([[ch == "#" for ch in r] for r in rows], dtype=np.bool_)
    bog = np.array([[ch == "~" for ch in r] for r in rows], dtype=np.bool_)
    return make_world(occ, bog, cell, start=start, start_radius_m=start_radius_m)


def open_world(side_cells: int = 100, cell: float = 0.1, bog: bool = False) -> World:
    """An obstacle-free square world (optionally all bog)."""
    occ = np.zeros((side_cells, side_cells), dtype=np.bool_)
    b = np.full_like(occ, bog)
    return make_world(occ, b, cell)


def min_clearance(world: World, x: float, y: float) -> float:
    """Brute force: distance (m) from ``(x, y)`` to the nearest occupied square or the edge."""
    cs = world.cell_size
    edge = min(x, y, world.width_m - x, world.height_m - y)
    rr, cc = np.nonzero(world.occupied)
    if rr.size == 0:
        return edge
    ex = np.maximum(np.abs(x - (cc + 0.5) * cs) - cs / 2, 0.0)
    ey = np.maximum(np.abs(y - (rr + 0.5) * cs) - cs / 2, 0.0)
    return min(edge, float(np.sqrt(ex * ex + ey * ey).min()))


def bfs_reachable(
    free: npt.NDArray[np.bool_], seeds: list[tuple[int, int]]
) -> npt.NDArray[np.bool_]:
    """Plain-Python 4-connected flood fill (the reference for the vectorised one)."""
    out = np.zeros_like(free)
    stack = [s for s in seeds if free[s]]
    for s in stack:
        out[s] = True
    while stack:
        r, c = stack.pop()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nr < free.shape[0] and 0 <= nc < free.shape[1]:
                if free[nr, nc] and not out[nr, nc]:
                    out[nr, nc] = True
                    stack.append((nr, nc))
    return out


def close(a: float, b: float, tol: float = 1e-9) -> bool:
    return math.isclose(a, b, rel_tol=0.0, abs_tol=tol)


def bit_equal(x: np.ndarray, y: np.ndarray) -> bool:
    """Same dtype, same shape and the same bytes (bit for bit: -0.0 and NaNs included)."""
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
