"""Two-tier A* (paper §5): high level over local worlds, low level inside them.

High level
    A* over the local-world graph (:class:`~agents.exploration.local_worlds.LocalWorlds`,
    8-adjacent).  An edge exists if a robot can step across the shared border: some legal
    grid move (no corner cutting) leads from a free cell of one tile into a free cell of
    the other.  Edge cost and heuristic are Euclidean distances between tile centres
    (cells), so the heuristic is admissible on this graph.

Low level
    Segment by segment along the high-level route ``w0, w1, ..., wk``: from the robot's
    current cell, A* inside the bounding box of ``w_i`` and ``w_{i+1}`` (a 2 x 1 or, for a
    diagonal step, 2 x 2 block of tiles — all a limited-memory explorer needs to hold) to
    the cheapest entry into ``w_{i+1}``, ranked by ``g + octile(entry, goal)``; the last
    segment runs inside the goal's tile (then its 3 x 3 block) to the goal.  If a segment
    fails (the border crossing is not reachable inside the window), that high-level edge is
    banned and the high level is replanned from the current tile.  If the high level runs
    out of routes, the rest of the path is planned flat (``fell_back`` says so) — so the
    two-tier planner finds a path exactly when flat A* does.

The result is a valid 8-connected path, never shorter than the flat optimum; compare with
:func:`compare_with_flat`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.exploration.astar import GridPath, GridPlanner, NoPath, path_length
from agents.exploration.grid import Cell, check_cell
from agents.exploration.local_worlds import LocalWorlds


@dataclass(frozen=True, slots=True)
class TwoTierPath:
    """A two-tier path: the grid path plus the local worlds it went through.

    ``route`` lists the local-world ids of the high-level plan(s) actually followed (from
    the start's tile to the goal's); ``replans`` counts high-level replans after a failed
    segment; ``fell_back`` is true if the remainder had to be planned flat.
    """

    path: GridPath
    route: tuple[int, ...]
    replans: int
    fell_back: bool

    @property
    def length(self) -> float:
        return self.path.length


@dataclass(frozen=True, slots=True)
class TwoTierComparison:
    """Two-tier vs flat A* on one query; lengths in cells, ``ratio = two_tier / flat``."""

    start: Cell
    goal: Cell
    two_tier: float
    flat: float

    @property
    def ratio(self) -> float:
        return self.two_tier / self.flat if self.flat > 0 else 1.0


class TwoTierPlanner:
    """Two-tier A* over ``blocked[row, col]`` cut into ``worlds`` (module docstring)."""

    __slots__ = ("_blocked", "_edges", "_flat", "_windows", "worlds")

    def __init__(self, blocked: npt.ArrayLike, worlds: LocalWorlds) -> None:
        b = np.asarray(blocked, dtype=np.bool_)
        if b.shape != worlds.shape:
            raise ValueError(f"blocked has shape {b.shape}, local worlds {worlds.shape}")
        self._blocked = b
        self.worlds = worlds
        self._flat: GridPlanner | None = None
        self._windows: dict[tuple[int, int, int, int], GridPlanner] = {}
        self._edges = self._crossable_edges()

    # -- high level ----------------------------------------------------------------------

    def _crossable_edges(self) -> tuple[tuple[int, ...], ...]:
        """Per local world, the neighbours a robot can step across to (module docstring),
        in :attr:`LocalWorlds.neighbours` order.

        Every border is decided at once, on whole rows and columns of the grid (the
        planner builds this for each area it assigns: a loop over the 8 × 8 tiles' 420
        neighbour pairs took 0.58 ms, this 0.1 ms).  The tiles are ``side`` squares from
        the top-left corner, the last row and column of them possibly smaller:

        - tiles one above the other: some column of theirs has both cells free at their
          shared border (the orthogonal step down);
        - side by side: some row of theirs, likewise (the step right);
        - meeting at a corner, the grid point ``(r, c)``: the diagonal step between the
          two corner cells without cutting a corner needs all four cells around the point
          free, ``[r-1:r+1, c-1:c+1]`` — the same four for either diagonal there.
        """
        free = ~self._blocked
        lw = self.worlds
        s, gr, gc = lw.side_cells, lw.grid_rows, lw.grid_cols
        inner_r = np.arange(1, gr) * s  # first rows of the tiles below a border
        inner_c = np.arange(1, gc) * s
        starts_r, starts_c = np.arange(gr) * s, np.arange(gc) * s
        down = np.logical_or.reduceat(free[inner_r - 1, :] & free[inner_r, :], starts_c,
                                      axis=1).tolist() if gr > 1 else []  # fmt: skip
        right = np.logical_or.reduceat(free[:, inner_c - 1] & free[:, inner_c], starts_r,
                                       axis=0).tolist() if gc > 1 else []  # fmt: skip
        ri, ci = inner_r[:, None], inner_c[None, :]
        corner = (free[ri - 1, ci - 1] & free[ri - 1, ci] & free[ri, ci - 1]
                  & free[ri, ci]).tolist()  # fmt: skip
        out: list[tuple[int, ...]] = []
        for w in range(gr * gc):
            tr, tc = divmod(w, gc)
            ok: list[int] = []
            for v in lw.neighbours[w]:
                vr, vc = divmod(v, gc)
                if vc == tc:
                    crossable = down[min(tr, vr)][tc]
                elif vr == tr:
                    crossable = right[tr][min(tc, vc)]
                else:
                    crossable = corner[min(tr, vr)][min(tc, vc)]
                if crossable:
                    ok.append(v)
            out.append(tuple(ok))
        return tuple(out)

    def high_level(
        self, start_world: int, goal_world: int, banned: frozenset[tuple[int, int]] = frozenset()
    ) -> tuple[int, ...]:
        """Shortest route of local-world ids (centre-to-centre, cells); ``()`` if none."""
        centres = [w.centre for w in self.worlds.worlds]

        def dist(a: int, b: int) -> float:
            (ra, ca), (rb, cb) = centres[a], centres[b]
            return math.hypot(ra - rb, ca - cb)

        g = {start_world: 0.0}
        parent = {start_world: -1}
        heap = [(dist(start_world, goal_world), start_world)]
        closed: set[int] = set()
        while heap:
            _, u = heapq.heappop(heap)
            if u in closed:
                continue
            if u == goal_world:
                route = [u]
                while parent[route[-1]] >= 0:
                    route.append(parent[route[-1]])
                return tuple(reversed(route))
            closed.add(u)
            for v in self._edges[u]:
                if v in closed or (u, v) in banned:
                    continue
                ng = g[u] + dist(u, v)
                if ng < g.get(v, math.inf):
                    g[v] = ng
                    parent[v] = u
                    heapq.heappush(heap, (ng + dist(v, goal_world), v))
        return ()

    # -- low level -----------------------------------------------------------------------

    def _window(self, bounds: tuple[int, int, int, int]) -> GridPlanner:
        planner = self._windows.get(bounds)
        if planner is None:
            r0, c0, r1, c1 = bounds
            planner = GridPlanner(self._blocked[r0:r1, c0:c1])
            self._windows[bounds] = planner
        return planner

    def _flat_planner(self) -> GridPlanner:
        if self._flat is None:
            self._flat = GridPlanner(self._blocked)
        return self._flat

    def _segment(
        self, cur: Cell, window: tuple[int, int, int, int], region: tuple[int, int, int, int],
        goal: Cell,
    ) -> list[Cell] | None:
        r0, c0, _, _ = window
        planner = self._window(window)
        local_start = (cur[0] - r0, cur[1] - c0)
        local_goal = (goal[0] - r0, goal[1] - c0)
        rr0, rc0, rr1, rc1 = region
        res = planner.plan_to_region(
            local_start, (rr0 - r0, rc0 - c0, rr1 - r0, rc1 - c0), local_goal
        )
        if isinstance(res, NoPath):
            return None
        return [(r + r0, c + c0) for r, c in res.cells]

    def _block_around(self, world: int) -> tuple[int, int, int, int]:
        ws = self.worlds
        tr, tc = divmod(world, ws.grid_cols)
        lo = ws.worlds[max(tr - 1, 0) * ws.grid_cols + max(tc - 1, 0)]
        hi = ws.worlds[min(tr + 1, ws.grid_rows - 1) * ws.grid_cols + min(tc + 1, ws.grid_cols - 1)]
        return (lo.row0, lo.col0, hi.row1, hi.col1)

    # -- the query -----------------------------------------------------------------------

    def plan(self, start: Cell, goal: Cell, *, max_replans: int = 32) -> TwoTierPath | NoPath:
        """Two-tier path from ``start`` to ``goal`` (cells), or :class:`NoPath`."""
        shape = self.worlds.shape
        check_cell(start, shape, "start")
        check_cell(goal, shape, "goal")
        if self._blocked[start]:
            return NoPath(start, goal, "start cell is blocked")
        if self._blocked[goal]:
            return NoPath(start, goal, "goal cell is blocked")
        ws = self.worlds
        goal_world = ws.world_at(goal)
        cells: list[Cell] = [start]
        followed: list[int] = [ws.world_at(start)]
        banned: set[tuple[int, int]] = set()
        replans = 0
        while True:
            cur = cells[-1]
            here = ws.world_at(cur)
            if here == goal_world:
                tile = ws.worlds[goal_world]
                seg = None
                for window in (tile.bounds, self._block_around(goal_world)):
                    seg = self._segment(cur, window, (goal[0], goal[1], goal[0] + 1, goal[1] + 1),
                                        goal)
                    if seg is not None:
                        break
                if seg is not None:
                    cells.extend(seg[1:])
                    return self._result(cells, followed, replans, fell_back=False)
                route: tuple[int, ...] = ()
            else:
                route = self.high_level(here, goal_world, frozenset(banned))
            if len(route) >= 2:
                nxt = ws.worlds[route[1]]
                a = ws.worlds[here]
                window = (
                    min(a.row0, nxt.row0), min(a.col0, nxt.col0),
                    max(a.row1, nxt.row1), max(a.col1, nxt.col1),
                )
                seg = self._segment(cur, window, nxt.bounds, goal)
                if seg is not None:
                    cells.extend(seg[1:])
                    followed.append(route[1])
                    continue
                banned.add((here, route[1]))
                replans += 1
                if replans <= max_replans:
                    continue
            # No (more) high-level routes: finish flat from here.
            flat = self._flat_planner().plan(cur, goal)
            if isinstance(flat, NoPath):
                return NoPath(start, goal, "goal not reachable from start", flat.expanded)
            cells.extend(flat.cells[1:])
            for c in flat.cells[1:]:
                w = ws.world_at(c)
                if w != followed[-1]:
                    followed.append(w)
            return self._result(cells, followed, replans, fell_back=True)

    @staticmethod
    def _result(
        cells: list[Cell], followed: list[int], replans: int, *, fell_back: bool
    ) -> TwoTierPath:
        return TwoTierPath(
            path=GridPath(cells=tuple(cells), length=path_length(cells)),
            route=tuple(followed),
            replans=replans,
            fell_back=fell_back,
        )

    def compare_with_flat(self, start: Cell, goal: Cell) -> TwoTierComparison | NoPath:
        """Two-tier and flat A* lengths (cells) for the same query."""
        flat = self._flat_planner().plan(start, goal)
        if isinstance(flat, NoPath):
            return flat
        two = self.plan(start, goal)
        if isinstance(two, NoPath):  # cannot happen: the flat fallback finds it
            raise AssertionError(f"two-tier found no path where flat A* did: {two.reason}")
        return TwoTierComparison(start=start, goal=goal, two_tier=two.length, flat=flat.length)
