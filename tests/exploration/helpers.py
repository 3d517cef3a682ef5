"""Shared test helpers: the shared MovingAI data, a reference Dijkstra, a toy line scanner."""

from __future__ import annotations

import heapq
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "movingai"
ARENA_MAP = DATA / "arena.map"
ARENA_SCEN = DATA / "arena.map.scen"

needs_arena = pytest.mark.skipif(
    not (ARENA_MAP.exists() and ARENA_SCEN.exists()),
    reason=f"shared MovingAI arena files not found in {DATA}",
)


def reference_distance(blocked: npt.NDArray[np.bool_], start: tuple[int, int],
                       goal: tuple[int, int]) -> float:
    """Plain Dijkstra over (row, col) tuples, written independently of the library."""
    h, w = blocked.shape
    if blocked[start] or blocked[goal]:
        return math.inf
    dist = {start: 0.0}
    heap = [(0.0, start)]
    done: set[tuple[int, int]] = set()
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) in done:
            continue
        if (r, c) == goal:
            return d
        done.add((r, c))
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if not (dr or dc):
                    continue
                rr, cc = r + dr, c + dc
                if not (0 <= rr < h and 0 <= cc < w) or blocked[rr, cc]:
                    continue
                if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                    continue
                nd = d + (math.sqrt(2) if dr and dc else 1.0)
                if nd < dist.get((rr, cc), math.inf):
                    dist[(rr, cc)] = nd
                    heapq.heappush(heap, (nd, (rr, cc)))
    return math.inf


def bresenham(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int]]:
    """Cells on the line from (r0, c0) to (r1, c1), both ends included."""
    cells = []
    dr, dc = abs(r1 - r0), abs(c1 - c0)
    sr, sc = (1 if r1 > r0 else -1), (1 if c1 > c0 else -1)
    err = dc - dr
    r, c = r0, c0
    while True:
        cells.append((r, c))
        if (r, c) == (r1, c1):
            return cells
        e2 = 2 * err
        if e2 > -dr:
            err -= dr
            c += sc
        if e2 < dc:
            err += dc
            r += sr


def line_scan(
    truth: npt.NDArray[np.bool_], pose: tuple[int, int], range_cells: int, n_rays: int = 72
) -> tuple[list[int], list[int], list[int], list[int]]:
    """A toy line scanner on the ground truth: (free_rows, free_cols, hit_rows, hit_cols)."""
    h, w = truth.shape
    fr: list[int] = []
    fc: list[int] = []
    hr: list[int] = []
    hc: list[int] = []
    for k in range(n_rays):
        a = 2 * math.pi * k / n_rays
        r1 = round(pose[0] + range_cells * math.sin(a))
        c1 = round(pose[1] + range_cells * math.cos(a))
        for r, c in bresenham(pose[0], pose[1], r1, c1):
            if not (0 <= r < h and 0 <= c < w):
                break
            if truth[r, c]:
                hr.append(r)
                hc.append(c)
                break
            fr.append(r)
            fc.append(c)
    return fr, fc, hr, hc
