"""Grid A*: 8-connected, octile costs, no corner cutting, binary heap (``heapq``).

Moves and costs
    A robot moves to any of its 8 neighbours; an orthogonal step costs 1 cell, a diagonal
    step sqrt 2 cells (multiply by the cell size for metres).  A diagonal step is legal only
    if *both* orthogonal cells it passes between are free (no corner cutting), which is the
    MovingAI ``octile`` benchmark rule, so lengths compare exactly with ``.scen`` optima.

Heuristic
    The octile distance, admissible and consistent, so the first time the goal leaves the
    heap its cost is optimal and closed cells are never reopened.  Ties on ``f`` go to the
    smaller ``h`` (deeper cells first), which cuts expansions on open ground.

Unknown cells (the planners' policy)
    Plan optimistically: a cell is blocked only if it is *known* occupied; unknown cells are
    free for planning (``OccupancyMap.blocked_mask()``).  When a scan reveals an obstacle
    on the planned path (:func:`first_blocked_step`), replan from the robot's cell.  This
    is complete in a static world: every replan either reaches the goal or has learned at
    least one new occupied cell.

Speed
    The search is compiled (:func:`agents.exploration.kernels.grid_search`, numba).  The
    grid is stored once, padded with a one-cell blocked border (no bounds checks); cells are
    flat indices; g-scores, parents and the closed set are flat arrays each thread keeps
    for every planner (:func:`_scratch`).
    The best child of an expansion skips the heap when its key beats the current one (a
    "heap bypass", exact: it is the cell the heap would pop next), and a search resets
    only the cells it touched.

The result is a :class:`GridPath` or an explicit :class:`NoPath`, never ``None``.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.exploration.grid import SQRT2, Cell, check_cell
from agents.exploration.kernels import grid_search


@dataclass(frozen=True, slots=True)
class GridPath:
    """A collision-free 8-connected path.

    ``cells`` runs from start to goal inclusive; ``length`` is in cells (orthogonal step 1,
    diagonal step sqrt 2); ``expanded`` counts the cells A* closed to find it.
    """

    cells: tuple[Cell, ...]
    length: float
    expanded: int = 0

    @property
    def start(self) -> Cell:
        return self.cells[0]

    @property
    def goal(self) -> Cell:
        return self.cells[-1]

    def length_m(self, cell_size_m: float) -> float:
        """Path length in metres for cells of side ``cell_size_m`` metres."""
        return self.length * cell_size_m


@dataclass(frozen=True, slots=True)
class NoPath:
    """Explicit "no path": the goal is not reachable from the start (``reason`` says why)."""

    start: Cell
    goal: Cell
    reason: str
    expanded: int = 0


PathResult = GridPath | NoPath


def path_length(cells: Sequence[Cell]) -> float:
    """Length in cells of a cell sequence (each step 1 or sqrt 2); exact step counting."""
    orth = diag = 0
    for (r0, c0), (r1, c1) in itertools.pairwise(cells):
        if abs(r1 - r0) + abs(c1 - c0) == 2:
            diag += 1
        else:
            orth += 1
    return orth + diag * SQRT2


def step_error(blocked: npt.NDArray[np.bool_], cells: Sequence[Cell]) -> str | None:
    """Why ``cells`` is not a valid path on ``blocked`` (``None`` if it is valid).

    Valid: non-empty, every cell inside the grid and free, each step to one of the 8
    neighbours, and no diagonal step cuts a corner of a blocked cell.
    """
    if not cells:
        return "empty path"
    h, w = blocked.shape
    for k, (r, c) in enumerate(cells):
        if not (0 <= r < h and 0 <= c < w):
            return f"cell {k} {(r, c)} outside the grid"
        if blocked[r, c]:
            return f"cell {k} {(r, c)} is blocked"
    for k, ((r0, c0), (r1, c1)) in enumerate(itertools.pairwise(cells)):
        dr, dc = r1 - r0, c1 - c0
        if max(abs(dr), abs(dc)) != 1:
            return f"step {k} {(r0, c0)}->{(r1, c1)} is not to an 8-neighbour"
        if dr and dc and (blocked[r0 + dr, c0] or blocked[r0, c0 + dc]):
            return f"step {k} {(r0, c0)}->{(r1, c1)} cuts a blocked corner"
    return None


def first_blocked_step(blocked: npt.NDArray[np.bool_], path: GridPath, from_index: int = 0) -> int:
    """Index of the first cell of ``path`` (from ``from_index``) that ``blocked`` now forbids.

    A cell counts as forbidden if it is blocked or the diagonal step into it now cuts a
    blocked corner.  Returns ``-1`` if the rest of the path is still clear; otherwise the
    caller replans from the robot's cell (the unknown-cell policy above).
    """
    cells = path.cells
    for k in range(max(from_index, 0), len(cells)):
        r, c = cells[k]
        if blocked[r, c]:
            return k
        if k > 0:
            pr, pc = cells[k - 1]
            if pr != r and pc != c and (blocked[pr, c] or blocked[r, pc]):
                return k
    return -1


class GridPlanner:
    """A* over one fixed ``blocked[row, col]`` mask; build once, query many times.

    ``plan`` finds an optimal start→goal path.  ``plan_to_region`` finds the cheapest path
    that enters a rectangle, ranking entry cells by ``g + octile(entry, aim)`` (used by the
    two-tier planner's low level).  ``nearest`` is Dijkstra to the closest cell of a mask
    (used by coverage).  All take and return ``(row, col)`` cells of this mask.  The search
    itself is the compiled :func:`agents.exploration.kernels.grid_search`.
    """

    __slots__ = ("_free", "_h", "_w", "_wp")

    def __init__(self, blocked: npt.ArrayLike) -> None:
        b = np.asarray(blocked, dtype=np.bool_)
        if b.ndim != 2 or b.shape[0] == 0 or b.shape[1] == 0:
            raise ValueError(f"blocked must be a non-empty 2-D array, got shape {b.shape}")
        self._h, self._w = int(b.shape[0]), int(b.shape[1])
        hp, wp = self._h + 2, self._w + 2
        self._wp = wp
        padded = np.zeros((hp, wp), dtype=np.uint8)
        np.logical_not(b, out=padded[1:-1, 1:-1], casting="unsafe")
        self._free = padded.ravel()

    @property
    def shape(self) -> tuple[int, int]:
        return (self._h, self._w)

    def is_free(self, cell: Cell) -> bool:
        r, c = cell
        if not (0 <= r < self._h and 0 <= c < self._w):
            return False
        return bool(self._free[(r + 1) * self._wp + c + 1])

    # -- public queries -------------------------------------------------------------------

    def plan(self, start: Cell, goal: Cell) -> PathResult:
        """Optimal 8-connected path from ``start`` to ``goal``, or :class:`NoPath`."""
        h, w, wp, free = self._h, self._w, self._wp, self._free
        sr, sc = start
        gr, gc = goal
        if not (0 <= sr < h and 0 <= sc < w):
            check_cell(start, (h, w), "start")
        if not (0 <= gr < h and 0 <= gc < w):
            check_cell(goal, (h, w), "goal")
        s = (sr + 1) * wp + sc + 1
        gi = (gr + 1) * wp + gc + 1
        if not free[s]:
            return NoPath(start, goal, "start cell is blocked")
        if not free[gi]:
            return NoPath(start, goal, "goal cell is blocked")
        target = _scratch(self._free.size)[5]
        target[gi] = 1
        try:
            path = self._search(s, target, goal, True)
        finally:
            target[gi] = 0
        if isinstance(path, int):
            return NoPath(start, goal, "goal not reachable from start", path)
        return path

    def plan_to_region(
        self, start: Cell, region: tuple[int, int, int, int], aim: Cell
    ) -> PathResult:
        """Cheapest path from ``start`` into ``region`` ranked by ``g + octile(entry, aim)``.

        ``region`` is ``(row0, col0, row1, col1)`` with ``row1``/``col1`` exclusive and may
        extend past this grid (it is clipped); ``aim`` may lie outside the grid (it only
        steers the heuristic).  With a consistent heuristic the first region cell popped
        minimises ``g(entry) + octile(entry, aim)`` over all entry cells.
        """
        shape = (self._h, self._w)
        check_cell(start, shape, "start")
        r0, c0, r1, c1 = region
        r0, c0, r1, c1 = max(r0, 0), max(c0, 0), min(r1, self._h), min(c1, self._w)
        goal_repr = (r0, c0)
        if not self.is_free(start):
            return NoPath(start, goal_repr, "start cell is blocked")
        if r0 >= r1 or c0 >= c1:
            return NoPath(start, goal_repr, "region is empty")
        free2 = self._free.reshape(self._h + 2, self._wp)
        t = np.zeros_like(free2)
        t[r0 + 1 : r1 + 1, c0 + 1 : c1 + 1] = free2[r0 + 1 : r1 + 1, c0 + 1 : c1 + 1]
        path = self._search(self._idx(start), t.ravel(), aim, True)
        if isinstance(path, int):
            return NoPath(start, goal_repr, "region not reachable from start", path)
        return path

    def nearest(self, start: Cell, targets: npt.ArrayLike) -> PathResult:
        """Dijkstra (octile costs) from ``start`` to the closest cell where ``targets`` is true.

        Target cells that are blocked are ignored.
        """
        shape = (self._h, self._w)
        check_cell(start, shape, "start")
        t = np.asarray(targets, dtype=np.bool_)
        if t.shape != shape:
            raise ValueError(f"targets has shape {t.shape}, expected {shape}")
        if not self.is_free(start):
            return NoPath(start, start, "start cell is blocked")
        padded = np.zeros((self._h + 2, self._wp), dtype=np.uint8)
        padded[1:-1, 1:-1] = t
        flat = padded.ravel()
        flat &= self._free
        if not flat.any():
            return NoPath(start, start, "no free target cells")
        path = self._search(self._idx(start), flat, start, False)
        if isinstance(path, int):
            return NoPath(start, start, "no target cell reachable from start", path)
        return path

    # -- the search ------------------------------------------------------------------------

    def _idx(self, cell: Cell) -> int:
        return (cell[0] + 1) * self._wp + cell[1] + 1

    def _search(
        self, s: int, target: npt.NDArray[np.uint8], aim: Cell, a_star: bool
    ) -> GridPath | int:
        """The path to the first target cell the search pops, or the cells expanded if
        none is reachable.

        ``target`` marks goal cells (padded flat indices; callers mask it with ``free``).
        A* (``a_star``) uses the octile heuristic toward ``aim``; otherwise Dijkstra.  Heap
        key ``f + eps * h``: ties on ``f`` go to the smaller ``h`` (deeper cells first).
        The true ``f`` values are ``a + b sqrt2`` (integers ``a``, ``b``; ``b < n_cells + h +
        w``), so two distinct ones differ by more than ``1 / (2.83 (n_cells + h + w)) > eps *
        h_max = 1 / (4 n_cells)``: the perturbation never reorders distinct ``f``, and A*
        stays exact.  Equal keys go to the smaller padded index.
        """
        n_cells = self._free.size
        eps = 1.0 / (4.0 * n_cells * (self._h + self._w + 4))
        g, parent, closed, touched, pos, _ = _scratch(n_cells)
        cells, expanded, diag = grid_search(
            self._free, self._wp, s, target, aim[0] + 1, aim[1] + 1, eps, a_star,
            g, parent, closed, touched, pos,
        )  # fmt: skip
        if cells.size == 0:
            return int(expanded)
        wp = self._wp
        rows = (cells // wp - 1).tolist()
        cols = (cells % wp - 1).tolist()
        # Exact step counting (not the accumulated float g): orthogonal 1, diagonal sqrt 2.
        length = (len(rows) - 1 - diag) + diag * SQRT2
        return GridPath(cells=tuple(zip(rows, cols, strict=True)), length=length,
                        expanded=int(expanded))  # fmt: skip


_pool = threading.local()


def _scratch(n: int) -> tuple[
    npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.uint8],
    npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.uint8],
]:  # fmt: skip
    """The search's scratch for a padded grid of ``n`` cells: ``g`` (all inf), ``parent``,
    ``closed`` (all 0), ``touched``, ``pos`` (all -1) and a goal mask (all 0), as the first
    ``n`` cells of arrays this thread keeps (grown when a bigger grid asks).

    A search leaves them as it found them (it resets only the cells it wrote; ``parent``
    and ``touched`` need no values), so planners share them: an explorer makes a new
    planner for each coverage window and travel plan, and filling a fresh ``g`` and
    ``pos`` for each was 1 % of a Table 1 run.  Per thread, because robots step in the
    event loop's worker threads and ``plan`` writes its goal cell from Python, between
    the kernel's calls; within one thread searches never overlap (the kernel holds the GIL).
    """
    arrays = getattr(_pool, "arrays", None)
    if arrays is None or arrays[0].size < n:
        arrays = (np.full(n, np.inf), np.empty(n, np.int64), np.zeros(n, np.uint8),
                  np.empty(n, np.int64), np.full(n, -1, np.int64), np.zeros(n, np.uint8))
        _pool.arrays = arrays
    return (arrays[0][:n], arrays[1][:n], arrays[2][:n], arrays[3][:n], arrays[4][:n],
            arrays[5][:n])


def astar(blocked: npt.ArrayLike, start: Cell, goal: Cell) -> PathResult:
    """One-shot optimal A* on ``blocked[row, col]`` (see :class:`GridPlanner`)."""
    return GridPlanner(blocked).plan(start, goal)
