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
    The grid is stored once as a padded ``bytearray`` (a one-cell blocked border, so no
    bounds checks), cells are flat ints, the eight neighbour offsets are precomputed, and
    g-scores, parents and the closed set are flat lists / a ``bytearray``.  The best child
    of an expansion skips the heap when its key beats the current one (a "heap bypass",
    exact: it is the cell the heap would pop next), and a search resets only the cells it
    expanded or left in the heap.

The result is a :class:`GridPath` or an explicit :class:`NoPath`, never ``None``.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.exploration.grid import SQRT2, Cell, check_cell

_INF = math.inf
_K = SQRT2 - 2.0  # octile: h = dr + dc + (sqrt2 - 2) * min(dr, dc)
# Moves as (d_row, d_col); bit k of a cell's legal-move mask is move k.
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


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


_MOVESET_CACHE: dict[int, tuple[tuple[tuple[int, float], ...], ...]] = {}


def _movesets(wp: int) -> tuple[tuple[tuple[int, float], ...], ...]:
    """Per legal-move mask, its (flat offset, cost) pairs on a padded grid ``wp`` wide."""
    got = _MOVESET_CACHE.get(wp)
    if got is None:
        offsets = [dr * wp + dc for dr, dc in _MOVES]
        costs = [SQRT2 if dr and dc else 1.0 for dr, dc in _MOVES]
        got = tuple(
            tuple((offsets[k], costs[k]) for k in range(8) if mask >> k & 1) for mask in range(256)
        )
        if len(_MOVESET_CACHE) < 64:
            _MOVESET_CACHE[wp] = got
    return got


class GridPlanner:
    """A* over one fixed ``blocked[row, col]`` mask; build once, query many times.

    ``plan`` finds an optimal start→goal path.  ``plan_to_region`` finds the cheapest path
    that enters a rectangle, ranking entry cells by ``g + octile(entry, aim)`` (used by the
    two-tier planner's low level).  ``nearest`` is Dijkstra to the closest cell of a mask
    (used by coverage).  All take and return ``(row, col)`` cells of this mask.
    """

    __slots__ = (
        "_closed",
        "_colof",
        "_free",
        "_free_np",
        "_g",
        "_goal",
        "_h",
        "_legal",
        "_movesets",
        "_parent",
        "_rowof",
        "_w",
        "_wp",
    )

    def __init__(self, blocked: npt.ArrayLike) -> None:
        b = np.asarray(blocked, dtype=np.bool_)
        if b.ndim != 2 or b.shape[0] == 0 or b.shape[1] == 0:
            raise ValueError(f"blocked must be a non-empty 2-D array, got shape {b.shape}")
        self._h, self._w = int(b.shape[0]), int(b.shape[1])
        hp, wp = self._h + 2, self._w + 2
        self._wp = wp
        padded = np.zeros((hp, wp), dtype=np.uint8)
        padded[1:-1, 1:-1] = ~b
        self._free_np = padded
        self._free = bytearray(padded.tobytes())
        # Per padded cell, a bitmask of its legal moves (bit k = _MOVES[k]); diagonals need
        # both orthogonal cells free.  Resolving the rules once makes the inner loop a
        # plain iteration over precomputed (offset, cost) pairs.
        f = padded.astype(np.bool_)
        legal = np.zeros((hp, wp), dtype=np.uint8)
        inner = f[1:-1, 1:-1]

        def at(dr: int, dc: int) -> npt.NDArray[np.bool_]:
            return f[1 + dr : hp - 1 + dr, 1 + dc : wp - 1 + dc]

        for bit, (dr, dc) in enumerate(_MOVES):
            ok = inner & at(dr, dc)
            if dr and dc:
                ok = ok & at(dr, 0) & at(0, dc)
            legal[1:-1, 1:-1] |= (ok.astype(np.uint8) << bit).astype(np.uint8)
        self._legal = bytearray(legal.tobytes())
        self._movesets = _movesets(wp)
        # Row and column of each padded index, for the heuristic: built on the first A*
        # query (a planner used once for Dijkstra, as coverage does, never needs them).
        self._rowof: list[int] = []
        self._colof: list[int] = []
        # Scratch reused by every query; a search resets only the cells it wrote, so a
        # short query on a big map costs what it explores, not the map's size.
        n = hp * wp
        self._g: list[float] = [_INF] * n
        self._parent: list[int] = [-1] * n
        self._closed = bytearray(n)
        self._goal = bytearray(n)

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
        target = self._goal
        target[gi] = 1
        try:
            _, expanded, path = self._search(s, target, goal, 1.0)
        finally:
            target[gi] = 0
        if path is None:
            return NoPath(start, goal, "goal not reachable from start", expanded)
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
        t = np.zeros_like(self._free_np)
        t[r0 + 1 : r1 + 1, c0 + 1 : c1 + 1] = self._free_np[r0 + 1 : r1 + 1, c0 + 1 : c1 + 1]
        target = bytearray(t.tobytes())
        _, expanded, path = self._search(self._idx(start), target, aim, 1.0)
        if path is None:
            return NoPath(start, goal_repr, "region not reachable from start", expanded)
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
        padded = np.zeros_like(self._free_np)
        padded[1:-1, 1:-1] = t
        padded &= self._free_np
        if not padded.any():
            return NoPath(start, start, "no free target cells")
        target = bytearray(padded.tobytes())
        _, expanded, path = self._search(self._idx(start), target, start, 0.0)
        if path is None:
            return NoPath(start, start, "no target cell reachable from start", expanded)
        return path

    # -- the search ------------------------------------------------------------------------

    def _idx(self, cell: Cell) -> int:
        return (cell[0] + 1) * self._wp + cell[1] + 1

    def _search(
        self, s: int, target: bytearray, aim: Cell, hw: float
    ) -> tuple[int, int, GridPath | None]:
        """Core A*: returns (found padded index or -1, cells expanded, the path or None).

        ``target`` marks goal cells (padded indices; callers mask it with ``free``).  With
        ``hw = 1`` the octile heuristic toward ``aim`` is used (A*); ``hw = 0`` is Dijkstra.
        The closed set is checked only on pop: with a consistent heuristic a closed cell's
        g is already optimal, so ``ng < g[n]`` never holds for it.
        """
        n_cells = len(self._free)
        if hw and not self._rowof:
            idx = np.arange(n_cells)
            self._rowof = (idx // self._wp).tolist()
            self._colof = (idx % self._wp).tolist()
        g = self._g
        parent = self._parent
        closed = self._closed
        done: list[int] = []
        gr, gc = aim[0] + 1, aim[1] + 1
        # Heap key f + eps * h: ties on f go to the smaller h (deeper cells first).  The
        # true f values are a + b sqrt2 (integers a, b; b < n_cells + h + w), so two distinct
        # ones differ by more than 1 / (2.83 (n_cells + h + w)) > eps * h_max = 1 / (4
        # n_cells): the perturbation never reorders distinct f, and A* stays exact.  A plain
        # (f, h) tuple would tie-break on float rounding noise instead.
        eps = 1.0 / (4.0 * n_cells * (self._h + self._w + 4))
        g[s] = 0.0
        # Parents are not reset between searches: every cell on the path back from the
        # goal had its parent written by this search, and the chain ends at ``s``.
        parent[s] = -1
        heap: list[tuple[float, int]] = [(0.0, s)]
        try:
            found, expanded = self._loop(heap, target, gr, gc, eps, done, hw)
        except BaseException:
            g[:] = [_INF] * len(g)  # interrupted mid-search: reset everything
            closed[:] = bytes(len(closed))
            raise
        path = self._build(found, parent, expanded) if found >= 0 else None
        # Reset what this search wrote.  Every cell whose g was set is still in the heap,
        # was expanded (``done``), is the cell found, or is the start: a cell leaves the
        # heap only by a pop, and a pop or a bypass either expands it or returns it.
        # Recording expansions rather than every g write keeps appends off the inner loop.
        for i in done:
            g[i] = _INF
            closed[i] = 0
        for _, i in heap:
            g[i] = _INF
        g[s] = _INF
        if found >= 0:
            g[found] = _INF
        return found, expanded, path

    def _loop(
        self,
        heap: list[tuple[float, int]],
        target: bytearray,
        gr: int,
        gc: int,
        eps: float,
        done: list[int],
        hw: float,
    ) -> tuple[int, int]:
        """The A* (``hw`` = 1) or Dijkstra (``hw`` = 0) loop over the shared scratch."""
        g = self._g
        parent = self._parent
        closed = self._closed
        legal = self._legal
        movesets = self._movesets
        rowof = self._rowof
        colof = self._colof
        k = _K
        heappush = heapq.heappush
        heappop = heapq.heappop
        close = done.append
        one_eps = 1.0 + eps  # key f + eps * h = g + h * (1 + eps)
        expanded = 0
        if hw:
            # Heap bypass: the child with the smallest key, if that key is below the key of
            # the cell just expanded, is expanded next without a push and a pop.  Every key
            # left in the heap is >= the current key (it was the minimum, or beat the
            # minimum), so this is exactly the cell the heap would have popped next; on open
            # ground, where the best child continues along the heuristic's straight line,
            # it saves one push and one pop per expansion.  The tie-break term eps * h makes
            # such a child's key smaller by eps * step cost, far above float rounding.
            key, i = heappop(heap)
            while True:
                if not closed[i]:
                    if target[i]:
                        return i, expanded
                    closed[i] = 1
                    close(i)
                    expanded += 1
                    gi = g[i]
                    bn = -1
                    bk = key
                    for off, cost in movesets[legal[i]]:
                        n = i + off
                        ng = gi + cost
                        if ng < g[n]:
                            g[n] = ng
                            parent[n] = i
                            dr = rowof[n] - gr
                            if dr < 0:
                                dr = -dr
                            dc = colof[n] - gc
                            if dc < 0:
                                dc = -dc
                            nk = ng + (dr + dc + k * (dr if dr < dc else dc)) * one_eps
                            if nk < bk:
                                if bn >= 0:
                                    heappush(heap, (bk, bn))
                                bk = nk
                                bn = n
                            else:
                                heappush(heap, (nk, n))
                    if bn >= 0:
                        key = bk
                        i = bn
                        continue
                if not heap:
                    break
                key, i = heappop(heap)
        else:
            while heap:
                i = heappop(heap)[1]
                if closed[i]:
                    continue
                if target[i]:
                    return i, expanded
                closed[i] = 1
                close(i)
                expanded += 1
                gi = g[i]
                for off, cost in movesets[legal[i]]:
                    n = i + off
                    ng = gi + cost
                    if ng < g[n]:
                        g[n] = ng
                        parent[n] = i
                        heappush(heap, (ng, n))
        return -1, expanded

    def _build(self, found: int, parent: list[int], expanded: int) -> GridPath:
        wp = self._wp
        rowof, colof = self._rowof, self._colof
        out: list[Cell] = []
        append = out.append
        diag = 0
        i = found
        while True:
            if rowof:
                append((rowof[i] - 1, colof[i] - 1))
            else:  # a Dijkstra-only planner has no row/column tables
                r, c = divmod(i, wp)
                append((r - 1, c - 1))
            p = parent[i]
            if p < 0:
                break
            d = i - p
            if d != 1 and d != -1 and d != wp and d != -wp:
                diag += 1
            i = p
        out.reverse()
        # Exact step counting (not the accumulated float g): orthogonal 1, diagonal sqrt 2.
        length = (len(out) - 1 - diag) + diag * SQRT2
        return GridPath(cells=tuple(out), length=length, expanded=expanded)


def astar(blocked: npt.ArrayLike, start: Cell, goal: Cell) -> PathResult:
    """One-shot optimal A* on ``blocked[row, col]`` (see :class:`GridPlanner`)."""
    return GridPlanner(blocked).plan(start, goal)
