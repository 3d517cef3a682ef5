"""Coverage of one local world by an explorer with a line scanner: frontier-driven.

Choice: frontier-driven, not sweeping lanes.
    A local world is sized so that a scan from its centre reaches its corners (see
    :mod:`agents.exploration.local_worlds`), so a handful of viewpoints covers it; lanes
    spaced by the sensor range would drive the whole tile regardless.  Lanes also assume an
    obstacle-free rectangle and must be re-cut around every obstacle found, while a
    frontier goal moves with what the map says: it only ever drives toward cells that are
    still unknown, skips parts the scanner already saw from afar, and stops by itself when
    nothing reachable is left.  It needs only the occupancy map — no lane bookkeeping to
    keep consistent after a reallocation hands the tile to another explorer.

Rule
    The next goal is the *nearest* (octile path cost) unknown cell of the local world,
    reached from the explorer's cell through cells not known to be occupied (the planners'
    optimistic unknown-cell policy), searched with Dijkstra inside the local world plus a
    margin (``margin_cells``, default one tile side, so a limited-memory explorer holds a
    small window).  The path's last known-free cell is a frontier cell; the explorer drives
    along the path, scanning, and asks again when the goal cell has been observed or a scan
    blocks the path.

Finishing
    :class:`CoverageDone` when no unknown cell of the local world is reachable — either
    none is left, or the rest is sealed off (e.g. obstacle interiors); ``unreachable``
    counts the latter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.exploration.astar import GridPath, GridPlanner, NoPath
from agents.exploration.grid import Cell, check_cell
from agents.exploration.local_worlds import LocalWorlds
from agents.exploration.occupancy import GRID_OCCUPIED, GRID_UNKNOWN


@dataclass(frozen=True, slots=True)
class CoverageGoal:
    """Drive along ``path`` toward ``cell``, an unknown cell of local world ``world``."""

    world: int
    cell: Cell
    path: GridPath


@dataclass(frozen=True, slots=True)
class CoverageDone:
    """Local world ``world`` is covered: no reachable unknown cell is left in it.

    ``unreachable`` is the number of its unknown cells no path reaches (sealed pockets);
    their area is not counted as unexplored.
    """

    world: int
    unreachable: int


CoverageStep = CoverageGoal | CoverageDone


def next_goal(
    states: npt.ArrayLike,
    worlds: LocalWorlds,
    world: int,
    pose: Cell,
    *,
    margin_cells: int | None = None,
    extra_blocked: npt.ArrayLike | None = None,
) -> CoverageStep:
    """The next coverage goal in local world ``world`` for an explorer at ``pose``.

    ``states`` are :class:`CellState` values of the whole grid; ``extra_blocked`` marks
    cells this explorer may not enter (e.g. bog without a special drive).  The explorer's
    own cell never counts as a goal (it is where the robot stands).
    """
    s = np.asarray(states)
    if s.shape != worlds.shape:
        raise ValueError(f"states has shape {s.shape}, expected {worlds.shape}")
    check_cell(pose, worlds.shape, "pose")
    if not 0 <= world < len(worlds.worlds):
        raise ValueError(f"world {world!r} is not a local-world id (0..{len(worlds.worlds) - 1})")
    tile = worlds.worlds[world]
    margin = worlds.side_cells if margin_cells is None else margin_cells
    if margin < 0:
        raise ValueError(f"margin_cells must be >= 0, got {margin_cells!r}")

    # Everything below looks at the search window only (the tile plus its margin, and the
    # robot's cell), never at the whole grid.
    h, w = worlds.shape
    r0 = max(min(tile.row0 - margin, pose[0]), 0)
    c0 = max(min(tile.col0 - margin, pose[1]), 0)
    r1 = min(max(tile.row1 + margin, pose[0] + 1), h)
    c1 = min(max(tile.col1 + margin, pose[1] + 1), w)
    win = s[r0:r1, c0:c1]
    win_blocked = win == GRID_OCCUPIED
    if extra_blocked is not None:
        eb = np.asarray(extra_blocked, dtype=np.bool_)
        if eb.shape != worlds.shape:
            raise ValueError(f"extra_blocked has shape {eb.shape}, expected {worlds.shape}")
        win_blocked |= eb[r0:r1, c0:c1]
    targets = np.zeros(win.shape, dtype=np.bool_)
    tr0, tc0 = tile.row0 - r0, tile.col0 - c0
    tr1, tc1 = tile.row1 - r0, tile.col1 - c0
    t_view = targets[tr0:tr1, tc0:tc1]
    np.equal(win[tr0:tr1, tc0:tc1], GRID_UNKNOWN, out=t_view)
    t_view &= ~win_blocked[tr0:tr1, tc0:tc1]
    pr, pc = pose[0] - r0, pose[1] - c0
    targets[pr, pc] = False
    n_targets = int(np.count_nonzero(targets))
    if n_targets == 0:
        return CoverageDone(world=world, unreachable=0)
    win_blocked[pr, pc] = False  # the robot stands there
    res = GridPlanner(win_blocked).nearest((pr, pc), targets)
    if isinstance(res, NoPath):
        return CoverageDone(world=world, unreachable=n_targets)
    cells = tuple((r + r0, c + c0) for r, c in res.cells)
    return CoverageGoal(
        world=world,
        cell=cells[-1],
        path=GridPath(cells=cells, length=res.length, expanded=res.expanded),
    )
