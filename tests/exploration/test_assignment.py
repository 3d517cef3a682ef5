"""Local-world assignment: eq 6 and eq 16 with hand-worked numbers, and properties."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.exploration.assignment import (
    NO_WORLD,
    AssignmentConfig,
    ExplorerState,
    NoWorld,
    assign_local_worlds,
    estimated_completion,
    utility_factor,
)
from agents.exploration.local_worlds import LocalWorlds

# 27 x 27 cells of 1 m, local worlds of 9 cells: 3 x 3 tiles (ids 0..8), tile centres at
# cells (4, 4), (4, 13), (4, 22), (13, 4), ... — so distances between centres are 9 m.
WORLDS = LocalWorlds.with_side((27, 27), 1.0, 9)
RAW = AssignmentConfig(cost_weight_m2_per_m=1.0, relative_task_scores=False)


def test_eq6_utility_factor() -> None:
    assert utility_factor(0.5, own_neighbour=True, other_neighbour=False) == 2.0  # 1 / 0.5
    assert utility_factor(0.5, own_neighbour=False, other_neighbour=True) == 0.5  # TS
    assert utility_factor(0.5, own_neighbour=False, other_neighbour=False) == 1.0
    assert utility_factor(0.5, own_neighbour=True, other_neighbour=True) == 2.0  # own wins
    assert utility_factor(1.25, own_neighbour=True, other_neighbour=False) == 0.8  # 1 / 1.25
    assert utility_factor(0.5, own_neighbour=True, other_neighbour=False, feedback=False) == 1.0
    with pytest.raises(ValueError, match="task_score"):
        utility_factor(0.0, own_neighbour=True, other_neighbour=False)


def test_eq16_estimated_completion() -> None:
    # t_e = 200 s > T_m = 30 s: 200 * (5 + 20) / 50 = 100 s
    assert estimated_completion(
        exploration_time_s=200, unexplored_current_m2=5, unexplored_new_m2=20,
        explored_total_m2=50, predicted_rate_m2_per_s=0.5, monitor_period_s=30,
    ) == pytest.approx(100.0)
    # t_e = 10 s <= T_m: (5 + 20) / 0.5 = 50 s
    assert estimated_completion(
        exploration_time_s=10, unexplored_current_m2=5, unexplored_new_m2=20,
        explored_total_m2=50, predicted_rate_m2_per_s=0.5, monitor_period_s=30,
    ) == pytest.approx(50.0)
    # explored nothing after T_m: never finishes
    assert math.isinf(estimated_completion(
        exploration_time_s=60, unexplored_current_m2=0, unexplored_new_m2=20,
        explored_total_m2=0, predicted_rate_m2_per_s=0.5, monitor_period_s=30,
    ))


def test_eq16_edges_are_decided_once() -> None:
    def ect(t_e: float, a_c: float, a_n: float, a_0: float, e_0: float) -> float:
        return estimated_completion(
            exploration_time_s=t_e, unexplored_current_m2=a_c, unexplored_new_m2=a_n,
            explored_total_m2=a_0, predicted_rate_m2_per_s=e_0, monitor_period_s=30,
        )

    # t_e = T_m is "otherwise": the predicted rate, (5 + 20) / 0.25 = 100 s (not 30·25/50).
    assert ect(30, 5, 20, 50, 0.25) == pytest.approx(100.0)
    # A predicted rate of 0 never finishes, like an observed one of 0.
    assert math.isinf(ect(10, 5, 20, 50, 0.0))
    # Nothing left to explore: 0 s, whatever the rate (also 0 observed after T_m).
    assert ect(60, 0, 0, 0, 0.5) == 0.0
    assert ect(10, 0, 0, 50, 0.0) == 0.0
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="predicted_rate_m2_per_s"):
            ect(10, 5, 20, 50, bad)
        with pytest.raises(ValueError, match="unexplored_new_m2"):
            ect(10, 5, bad, 50, 0.5)
    with pytest.raises(ValueError, match="monitor_period_s"):
        estimated_completion(
            exploration_time_s=10, unexplored_current_m2=5, unexplored_new_m2=20,
            explored_total_m2=50, predicted_rate_m2_per_s=0.5, monitor_period_s=0,
        )


UNEXPLORED = (0.0, 10.0, 30.0, 0.0, 20.0, 0.0, 0.0, 5.0, 0.0)
A = ExplorerState("a", cell=(4, 4), task_score=0.5)  # in tile 0; neighbour areas {0,1,3,4}
B = ExplorerState("b", cell=(22, 22), task_score=1.0)  # in tile 8; neighbour areas {4,5,7,8}


def test_eq6_greedy_hand_worked() -> None:
    # score = uf * A_w - 1 m²/m * d (metres, explorer cell centre to tile centre)
    # a: t1 = 2*10 - 9 = 11; t2 = 1*30 - 18 = 12; t4 = 2*20 - 12.728 = 27.27 (own area wins
    #    over b's); t7 = 0.5*5 - 20.125 = -17.6
    # b (TS 1, uf 1): t1 = 10 - 20.125; t2 = 30 - 18 = 12; t4 = 20 - 12.728 = 7.27; t7 = 5 - 9
    # greedy: a->4 (27.27), then b->2 (12).
    res = assign_local_worlds(WORLDS, UNEXPLORED, [A, B], RAW)
    assert res.as_dict() == {"a": 4, "b": 2}
    assert res.mode == "greedy"


def test_task_score_feedback_off_means_uf_1() -> None:
    # uf = 1: a: t2 = 12, t4 = 7.27, t1 = 1; b: t2 = 12, t4 = 7.27.  The tie on t2 goes to
    # the first name (a), then b takes 4 — the weak explorer no longer stays near home.
    res = assign_local_worlds(WORLDS, UNEXPLORED, [A, B], replace(RAW, task_score_feedback=False))
    assert res.as_dict() == {"a": 2, "b": 4}


def test_explorer_keeps_an_unexplored_current_world() -> None:
    busy = replace(B, current_world=7)
    res = assign_local_worlds(WORLDS, UNEXPLORED, [A, busy], RAW)
    assert res.world_of("b") == 7 and res.world_of("a") == 4


def test_special_drive_worlds_only_for_capable_explorers() -> None:
    special = [False] * 9
    special[4] = True
    res = assign_local_worlds(WORLDS, UNEXPLORED, [A, B], RAW, needs_special_drive=special)
    assert res.world_of("a") != 4 and res.world_of("b") != 4
    a4 = replace(A, special_drive=True)
    res = assign_local_worlds(WORLDS, UNEXPLORED, [a4, B], RAW, needs_special_drive=special)
    assert res.world_of("a") == 4


def test_ect_picks_the_explorer_that_finishes_first() -> None:
    one = (0.0,) * 4 + (20.0,) + (0.0,) * 4  # only tile 4 is left, 20 m²
    c = ExplorerState("c", (4, 4), exploration_time_s=200, explored_area_m2=50)
    d = ExplorerState("d", (22, 22), exploration_time_s=10, predicted_rate_m2_per_s=0.5)
    # ECT_c = 200 * (0 + 20) / 50 = 80 s; ECT_d = (0 + 20) / 0.5 = 40 s (t_e <= T_m = 30 s)
    res = assign_local_worlds(WORLDS, one, [c, d], RAW)
    assert res.mode == "ect"
    assert res.as_dict() == {"c": NO_WORLD, "d": 4}


def test_ect_reserves_for_a_busy_explorer_that_finishes_first() -> None:
    areas = (5.0,) + (0.0,) * 3 + (20.0,) + (0.0,) * 4  # e holds tile 0 (5 m² left)
    c = ExplorerState("c", (4, 4), exploration_time_s=200, explored_area_m2=50)
    d = ExplorerState("d", (22, 22), exploration_time_s=10, predicted_rate_m2_per_s=0.5)
    e = ExplorerState("e", (1, 1), current_world=0, exploration_time_s=100, explored_area_m2=100)
    # 1 free world, 2 idle explorers -> ECT.  ECT_c = 80 s, ECT_d = 40 s,
    # ECT_e = 100 * (5 + 20) / 100 = 25 s: e wins; tile 4 is reserved for it.
    res = assign_local_worlds(WORLDS, areas, [c, d, e], RAW)
    assert res.as_dict() == {"c": NO_WORLD, "d": NO_WORLD, "e": 0}
    assert res.reserved == ((4, "e"),)
    # with ECT off the greedy rule gives it to an idle explorer instead
    res = assign_local_worlds(WORLDS, areas, [c, d, e], replace(RAW, completion_estimates=False))
    assert res.world_of("e") == 0 and 4 in res.assigned_worlds()


def test_no_unexplored_worlds_leaves_everyone_idle() -> None:
    res = assign_local_worlds(WORLDS, (0.0,) * 9, [A, B])
    assert all(isinstance(w, NoWorld) for _, w in res.worlds)


def test_input_validation() -> None:
    with pytest.raises(ValueError, match="unexplored_m2"):
        assign_local_worlds(WORLDS, (1.0,), [A])
    with pytest.raises(ValueError, match="unique"):
        assign_local_worlds(WORLDS, UNEXPLORED, [A, A])
    with pytest.raises(ValueError, match="task_score"):
        ExplorerState("x", (0, 0), task_score=0.0)


@st.composite
def scenes(draw: st.DrawFn) -> tuple[list[float], list[ExplorerState], list[bool]]:
    areas = draw(st.lists(st.sampled_from([0.0, 0.0, 3.0, 10.0, 25.0, 81.0]), min_size=9,
                          max_size=9))
    n = draw(st.integers(1, 7))
    explorers = []
    for k in range(n):
        explorers.append(ExplorerState(
            name=f"e{k}",
            cell=(draw(st.integers(0, 26)), draw(st.integers(0, 26))),
            current_world=draw(st.one_of(st.just(NO_WORLD), st.integers(0, 8))),
            task_score=draw(st.floats(0.05, 1.5)),
            exploration_time_s=draw(st.floats(0, 500)),
            explored_area_m2=draw(st.floats(0, 200)),
            predicted_rate_m2_per_s=draw(st.floats(0.01, 2)),
            special_drive=draw(st.booleans()),
        ))
    special = draw(st.lists(st.booleans(), min_size=9, max_size=9))
    return areas, explorers, special


@settings(max_examples=200, deadline=None)
@given(scenes(), st.booleans(), st.booleans())
def test_never_one_world_to_two_explorers(
    scene: tuple[list[float], list[ExplorerState], list[bool]], ect: bool, feedback: bool
) -> None:
    areas, explorers, special = scene
    cfg = AssignmentConfig(completion_estimates=ect, task_score_feedback=feedback)
    res = assign_local_worlds(WORLDS, areas, explorers, cfg, needs_special_drive=special)
    given_out = list(res.assigned_worlds()) + [w for w, _ in res.reserved]
    assert len(given_out) == len(set(given_out))
    assert [n for n, _ in res.worlds] == [e.name for e in explorers]
    by_name = {e.name: e for e in explorers}
    for name, w in res.worlds:
        if isinstance(w, int):
            assert areas[w] > 0  # only unexplored worlds
            assert by_name[name].special_drive or not special[w]


@settings(max_examples=200, deadline=None)
@given(scenes(), st.floats(0.05, 1.5))
def test_equal_task_scores_make_relative_uf_irrelevant(
    scene: tuple[list[float], list[ExplorerState], list[bool]], ts: float
) -> None:
    """The relative variant: equal scores (or one explorer) leave uf at 1."""
    areas, explorers, special = scene
    same = [replace(e, task_score=ts) for e in explorers]
    rel = AssignmentConfig(task_score_feedback=True, relative_task_scores=True)
    on = assign_local_worlds(WORLDS, areas, same, rel, needs_special_drive=special)
    off = assign_local_worlds(WORLDS, areas, same, AssignmentConfig(task_score_feedback=False),
                              needs_special_drive=special)
    assert on == off


def test_absolute_task_score_changes_a_lone_explorers_choice() -> None:
    """Eq 6 with TS = OTES_tm (the default): a lone explorer with TS < 1 prefers a smaller
    world beside it over a larger one farther off, where uf = 1 would take the larger —
    so task-score feedback is not a no-op with one explorer."""
    lone = replace(A, task_score=0.5)
    areas = [0.0] * len(WORLDS)
    home = WORLDS.world_at(lone.cell)
    near = min(WORLDS.neighbours[home])
    far = max(range(len(WORLDS)), key=lambda w: abs(w - home))
    assert far not in WORLDS.neighbours[home] and far != home
    areas[near], areas[far] = 40.0, 60.0
    absolute = assign_local_worlds(WORLDS, areas, [lone], AssignmentConfig(
        cost_weight_m2_per_m=0.0))
    relative = assign_local_worlds(WORLDS, areas, [lone], AssignmentConfig(
        cost_weight_m2_per_m=0.0, relative_task_scores=True))
    assert absolute.world_of(lone.name) == near  # 40 / 0.5 = 80 > 60
    assert relative.world_of(lone.name) == far  # uf = 1: 60 > 40
