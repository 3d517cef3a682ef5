"""Grid A*: exact on the MovingAI arena, no corner cutting, explicit no-path, properties."""

from __future__ import annotations

import math
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.exploration.astar import (
    GridPath,
    GridPlanner,
    NoPath,
    _scratch,
    astar,
    first_blocked_step,
    path_length,
    step_error,
)
from agents.exploration.grid import SQRT2, octile
from tests.exploration.helpers import ARENA_MAP, ARENA_SCEN, needs_arena, reference_distance
from worldsim.formats import read_movingai_map, read_movingai_scen


@needs_arena
def test_exact_on_every_arena_scenario() -> None:
    grid = read_movingai_map(ARENA_MAP)
    scenarios = read_movingai_scen(ARENA_SCEN)
    planner = GridPlanner(grid.blocked)
    assert len(scenarios) > 100
    for s in scenarios:
        res = planner.plan(s.start, s.goal)
        assert isinstance(res, GridPath), f"line {s.line}: {res}"
        assert abs(res.length - s.optimal) <= 1e-4, f"line {s.line}"
        assert step_error(grid.blocked, res.cells) is None
        assert res.start == s.start and res.goal == s.goal


def test_no_path_through_a_blocked_corner() -> None:
    # . #      The only diagonal (0,0)->(1,1) would cut the corners of two blocked
    # # .      cells, so the goal is unreachable.
    blocked = np.array([[False, True], [True, False]])
    res = astar(blocked, (0, 0), (1, 1))
    assert isinstance(res, NoPath)


def test_one_blocked_corner_forces_the_long_way() -> None:
    # . # .    (0,0)->(1,1) diagonally would cut the blocked (0,1): go down then right,
    # . . .    length 2, not sqrt 2.
    blocked = np.array([[False, True, False], [False, False, False]])
    res = astar(blocked, (0, 0), (1, 1))
    assert isinstance(res, GridPath)
    assert res.length == pytest.approx(2.0)
    assert res.cells == ((0, 0), (1, 0), (1, 1))


def test_open_grid_length_is_octile() -> None:
    blocked = np.zeros((20, 30), dtype=bool)
    res = astar(blocked, (2, 3), (17, 25))
    assert isinstance(res, GridPath)
    # 15 rows, 22 cols: 15 diagonals + 7 straights = 7 + 15 sqrt 2.
    assert res.length == pytest.approx(7 + 15 * SQRT2)
    assert res.length == pytest.approx(octile((2, 3), (17, 25)))


def test_disconnected_goal_is_explicit_no_path() -> None:
    blocked = np.zeros((7, 7), dtype=bool)
    blocked[:, 3] = True  # a wall splits the grid
    res = astar(blocked, (3, 0), (3, 6))
    assert isinstance(res, NoPath)
    assert "not reachable" in res.reason
    assert res.expanded == 21  # every cell left of the wall was closed


def test_blocked_start_or_goal_and_bad_cells() -> None:
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[0, 0] = True
    assert isinstance(astar(blocked, (0, 0), (3, 3)), NoPath)
    assert isinstance(astar(blocked, (3, 3), (0, 0)), NoPath)
    with pytest.raises(ValueError, match="goal"):
        astar(blocked, (1, 1), (4, 0))
    with pytest.raises(ValueError, match="2-D"):
        GridPlanner(np.zeros(5, dtype=bool))


def test_start_equals_goal() -> None:
    res = astar(np.zeros((3, 3), dtype=bool), (1, 1), (1, 1))
    assert isinstance(res, GridPath)
    assert res.cells == ((1, 1),) and res.length == 0.0


def test_step_error_and_first_blocked_step() -> None:
    blocked = np.zeros((3, 3), dtype=bool)
    assert step_error(blocked, [(0, 0), (1, 1), (2, 2)]) is None
    assert "8-neighbour" in (step_error(blocked, [(0, 0), (2, 2)]) or "")
    assert step_error(blocked, []) == "empty path"
    path = GridPath(cells=((0, 0), (1, 1), (2, 2)), length=2 * SQRT2)
    assert first_blocked_step(blocked, path) == -1
    blocked[1, 2] = True  # now the step (1,1)->(2,2) cuts the corner of (1,2)
    assert "corner" in (step_error(blocked, path.cells) or "")
    assert first_blocked_step(blocked, path) == 2
    blocked[1, 1] = True
    assert first_blocked_step(blocked, path) == 1
    assert path_length([(0, 0), (0, 1), (1, 2)]) == pytest.approx(1 + SQRT2)


def test_plan_to_region_minimises_g_plus_octile_to_aim() -> None:
    blocked = np.zeros((10, 10), dtype=bool)
    planner = GridPlanner(blocked)
    # Enter the right half (cols 5..9) aiming at (0, 9): the best entry is on the way.
    res = planner.plan_to_region((9, 0), (0, 5, 10, 10), aim=(0, 9))
    assert isinstance(res, GridPath)
    entry = res.goal
    assert entry[1] == 5
    best = min(octile((9, 0), (r, 5)) + octile((r, 5), (0, 9)) for r in range(10))
    assert res.length + octile(entry, (0, 9)) == pytest.approx(best)


def test_nearest_finds_the_closest_target() -> None:
    blocked = np.zeros((5, 9), dtype=bool)
    targets = np.zeros_like(blocked)
    targets[2, 8] = targets[2, 0] = True
    res = GridPlanner(blocked).nearest((2, 3), targets)
    assert isinstance(res, GridPath)
    assert res.goal == (2, 0) and res.length == pytest.approx(3.0)
    assert isinstance(GridPlanner(blocked).nearest((2, 3), np.zeros_like(blocked)), NoPath)


@st.composite
def grids(draw: st.DrawFn) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    h = draw(st.integers(2, 12))
    w = draw(st.integers(2, 12))
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.45]))
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    start = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    goal = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    blocked[start] = blocked[goal] = False
    return blocked, start, goal


@settings(max_examples=150, deadline=None)
@given(grids())
def test_astar_matches_reference_dijkstra(
    case: tuple[np.ndarray, tuple[int, int], tuple[int, int]],
) -> None:
    blocked, start, goal = case
    ref = reference_distance(blocked, start, goal)
    res = astar(blocked, start, goal)
    if math.isinf(ref):
        assert isinstance(res, NoPath)
    else:
        assert isinstance(res, GridPath)
        assert res.length == pytest.approx(ref, abs=1e-9)
        assert step_error(blocked, res.cells) is None
        assert res.start == start and res.goal == goal


def test_a_reused_planner_answers_like_a_fresh_one() -> None:
    """The scratch (g, parents, closed set) a query leaves behind never leaks into the next:
    one planner answering a mixed stream of plan / nearest / no-path queries gives the same
    paths as a fresh planner per query."""
    rng = np.random.default_rng(3)
    for trial in range(12):
        blocked = rng.random((30, 40)) < (0.1 + 0.03 * trial)
        planner = GridPlanner(blocked)
        free = np.argwhere(~blocked)
        for _ in range(40):
            a, b = (tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 2))
            got, want = planner.plan(a, b), GridPlanner(blocked).plan(a, b)
            assert type(got) is type(want)
            if isinstance(got, GridPath) and isinstance(want, GridPath):
                assert got.cells == want.cells
            targets = rng.random(blocked.shape) < 0.01
            near, near_want = planner.nearest(a, targets), GridPlanner(blocked).nearest(a, targets)
            assert type(near) is type(near_want)
            if isinstance(near, GridPath) and isinstance(near_want, GridPath):
                assert near.cells == near_want.cells


def _answers(cases: list[tuple[np.ndarray, tuple[int, int], tuple[int, int], np.ndarray]],
             check_clean: bool = False) -> list[tuple[object, ...]]:
    """Each case's plan, nearest and plan_to_region answers from a planner made for it;
    with ``check_clean``, asserts after each query that this thread's scratch is back to
    all-inf g, all-0 closed and goal, all -1 pos (what the next planner relies on)."""
    out: list[tuple[object, ...]] = []
    for blocked, a, b, targets in cases:
        planner = GridPlanner(blocked)
        for res in (planner.plan(a, b), planner.nearest(a, targets),
                    planner.plan_to_region(a, (b[0] - 2, b[1] - 2, b[0] + 3, b[1] + 3), b)):
            out.append((type(res).__name__, res.cells if isinstance(res, GridPath) else
                        res.reason if isinstance(res, NoPath) else None))
            if check_clean:
                g, _, closed, _, pos, goal = _scratch(planner._free.size)
                assert np.isinf(g).all() and not closed.any() and not goal.any()
                assert (pos == -1).all()
    return out


def _mixed_cases(seed: int, n: int) -> list[tuple[np.ndarray, tuple[int, int], tuple[int, int],
                                                  np.ndarray]]:
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        shape = (int(rng.integers(3, 60)), int(rng.integers(3, 60)))
        blocked = rng.random(shape) < rng.uniform(0.0, 0.45)
        free = np.argwhere(~blocked)
        if len(free) == 0:
            continue
        a, b = (tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 2))
        cases.append((blocked, a, b, rng.random(shape) < 0.02))
    return cases


def test_planners_of_every_size_share_one_scratch_per_thread_and_leave_it_clean() -> None:
    """Planners of many sizes, one after another in one thread, use the first cells of one
    set of scratch arrays (grown on demand): each query leaves them as it found them, and
    the answers are those of a thread that starts with no scratch at all."""
    cases = _mixed_cases(11, 120)
    got = _answers(cases, check_clean=True)
    with ThreadPoolExecutor(1) as fresh:  # a new thread: a scratch of its own, made anew
        want = fresh.submit(_answers, cases).result()
    assert got == want
    assert sum(kind == "GridPath" for kind, _ in got) > 100  # found paths, not only NoPath


def test_threads_planning_at_once_do_not_disturb_each_other() -> None:
    """Robots step in worker threads: planners searching in several threads at once (plan
    writes its goal cell between the kernel's calls) give each thread's answers alone."""
    cases = [_mixed_cases(20 + k, 60) for k in range(4)]
    alone = [_answers(c) for c in cases]
    start = threading.Barrier(4)

    def run(c: list[tuple[np.ndarray, tuple[int, int], tuple[int, int], np.ndarray]]
            ) -> list[tuple[object, ...]]:
        start.wait()
        return _answers(c)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads switch between almost any two bytecodes
    try:
        with ThreadPoolExecutor(4) as pool:
            together = list(pool.map(run, cases))
    finally:
        sys.setswitchinterval(interval)
    assert together == alone
