"""The chaos fault draw and the per-run judgement (deploy.chaos), without running robots."""

from __future__ import annotations

import pytest

from agents.coordination.team import default_team_path, load_team
from deploy.chaos import ChaosPlan, draw, judge, no_planner_reasons, planner_capable
from deploy.scenario import FailureSpec
from protocol.messages import NO_PLANNER

ROBOTS = ("gm", "gm2", "m1", "d1", "d2", "d3")


def test_draw_is_seeded_distinct_and_pairs_each_hang_with_a_resume() -> None:
    a = draw(ROBOTS, runs=3, seed=7, kills=2, hangs=1, window_s=(10, 100), hang_s=30)
    b = draw(ROBOTS, runs=3, seed=7, kills=2, hangs=1, window_s=(10, 100), hang_s=30)
    assert a == b and a[0] != a[1]
    for plan in a:
        kinds = [f.kind for f in plan.failures]
        assert kinds.count("complete_failure") == 2 and kinds.count("hang") == 1
        assert kinds.count("resume") == 1
        assert len(set(plan.killed) | set(plan.hung)) == 3  # distinct victims
        hang = next(f for f in plan.failures if f.kind == "hang")
        resume = next(f for f in plan.failures if f.kind == "resume")
        assert resume.robot == hang.robot and resume.at_s == hang.at_s + 30
        assert all(10 <= f.at_s <= 100 for f in plan.failures if f.kind != "resume")
    with pytest.raises(ValueError, match="only 6 robots"):
        draw(ROBOTS, runs=1, seed=1, kills=5, hangs=2)


def test_cuts_pair_with_heals_on_other_victims_and_leave_kills_and_hangs_as_drawn() -> None:
    without = draw(ROBOTS, runs=2, seed=7, kills=2, hangs=1, window_s=(10, 100), hang_s=30)
    with_cuts = draw(ROBOTS, runs=2, seed=7, kills=2, hangs=1, cuts=2, window_s=(10, 100),
                     hang_s=30)  # fmt: skip
    for a, b in zip(without, with_cuts, strict=True):
        assert [f for f in b.failures if f.kind not in ("cut", "heal")] == list(a.failures)
        assert len(b.cut) == 2 and not set(b.cut) & (set(b.killed) | set(b.hung))
        for c in (f for f in b.failures if f.kind == "cut"):
            [heal] = [f for f in b.failures if f.kind == "heal" and f.robot == c.robot]
            assert heal.at_s == c.at_s + 30
    with pytest.raises(ValueError, match="2 cuts but only 6 robots"):
        draw(ROBOTS, runs=1, seed=1, kills=3, hangs=2, cuts=2)


def test_kept_failures_stay_in_every_run_and_the_chaos_spares_the_robots_they_name() -> None:
    scripted = (FailureSpec(kind="poor_performance", robot="d2", at_s=200.0, factor=0.3),
                FailureSpec(kind="complete_failure", robot="d3", at_s=600.0))  # fmt: skip
    plans = draw(ROBOTS, runs=4, seed=3, kills=1, hangs=1, cuts=2, window_s=(10, 700),
                 scripted=scripted)  # fmt: skip
    for p in plans:
        assert set(scripted) <= set(p.failures)
        drawn = [f for f in p.failures if f not in scripted]
        assert len(drawn) == 1 + 2 + 4 and not {f.robot for f in drawn} & {"d2", "d3"}
        assert [f.at_s for f in p.failures] == sorted(f.at_s for f in p.failures)
        assert "d3" in p.killed and len(p.killed) == 2
    with pytest.raises(ValueError, match=r"only 4 robots not named .*\(d2, d3\)"):
        draw(ROBOTS, runs=1, seed=1, kills=3, hangs=2, scripted=scripted)


def plan(*kills: str) -> ChaosPlan:
    return ChaosPlan(0, 1, tuple(FailureSpec(kind="complete_failure", robot=r, at_s=50.0)
                                 for r in kills))  # fmt: skip


def results(outcome: str = "complete", lost: int = 0, kills: tuple[str, ...] = (),
            **extra: object) -> dict[str, object]:
    """A run's results.json, its driver having SIGKILLed ``kills``."""
    injected = [{"robot": r, "kind": "CF", "signal": "SIGKILL", "sim_time_s": 50.0}
                for r in kills]  # fmt: skip
    return {"outcome": outcome, "timed_out": outcome == "timeout",
            "history": {"acked_cells": 10, "acked_cells_lost": lost, "split_brain": 0},
            "failures_detected": [], "failures_injected": injected, "takeovers": [],
            **extra}  # fmt: skip


def test_judge_allows_no_manager_only_when_none_was_left() -> None:
    managers = ("gm", "gm2")
    assert judge(plan("gm"), results(kills=("gm",)), managers)["ok"]
    assert judge(plan("gm", "gm2"), results("no_manager", kills=("gm", "gm2")), managers)["ok"]
    bad = judge(plan("gm"), results("no_manager", kills=("gm",),
                                    ended_because="nobody took over"), managers)  # fmt: skip
    assert not bad["ok"] and "although one was left" in bad["why"]
    silent = judge(plan("gm", "gm2"), results(kills=("gm", "gm2")), managers)
    assert not silent["ok"] and "did not say so" in silent["why"]
    # gm2's kill was planned after the run had completed, so it never happened (chaos seed
    # 21 run 0: complete at 981.5 s, gm2 due at 986.5 s, judged "did not say so")
    assert judge(plan("gm", "gm2"), results(kills=("gm",)), managers)["ok"]
    # gm hung, gm2 killed: gm is only away, and the driver brings it back at once (sim time
    # stands still without a manager), so the team must come through, holding its map
    faults = (FailureSpec(kind="hang", robot="gm", at_s=20.0),
              FailureSpec(kind="complete_failure", robot="gm2", at_s=30.0))  # fmt: skip
    hung = ChaosPlan(0, 1, faults)
    assert judge(hung, results(kills=("gm2",)), managers)["ok"]
    ended = judge(hung, results("no_manager", lost=50, kills=("gm2",)), managers)
    assert not ended["ok"] and "although one was left" in ended["why"]
    assert "50 acknowledged cells lost" in ended["why"]


def test_judge_fails_a_run_that_lost_cells_or_saw_a_failure_nobody_caused() -> None:
    managers = ("gm", "gm2")
    assert "3 acknowledged cells lost" in judge(plan("d1"), results(lost=3), managers)["why"]
    false = results(failures_detected=[{"robot": "d2", "kind": "CF", "sim_time_s": 60.0}])
    r = judge(plan("d1"), false, managers)
    assert not r["ok"] and r["false_cf"] == 1
    assert judge(plan("d1"), None, managers, "the world died")["why"] == "the world died"


def test_judge_allows_a_stall_for_want_of_a_planner_only_when_none_was_left() -> None:
    managers, planners = ("gm", "gm2"), ("m1", "m2")
    said = f"{NO_PLANNER}: m1: failed; m2: failed"
    both = results("stalled", kills=("m1", "m2"), ended_because=said)
    r = judge(plan("m1", "m2"), both, managers, planners=planners)
    assert r["ok"] and r["why"] == "no planner-capable robot left: said so"
    # m2 only hung: it should have come back and been given the task
    one = judge(plan("m1"), results("stalled", kills=("m1",), ended_because=said),
                managers, planners=planners)  # fmt: skip
    assert not one["ok"] and "although one was left (m2)" in one["why"]
    # m1 judged partially failed as planner before m2's kill (chaos seed 23 run 5): rule 2
    # keeps it out of the task, so nobody is left
    pf = f"{NO_PLANNER}: m1: partial failure in planner; m2: failed"
    assert judge(plan("m2"), results("stalled", kills=("m2",), ended_because=pf), managers,
                 planners=planners)["ok"]  # fmt: skip
    # both killed, and the run went on to its timeout (chaos seed 19 run 2 before the fix)
    late = judge(plan("m1", "m2"), results("timeout", kills=("m1", "m2")), managers,
                 planners=planners)  # fmt: skip
    assert not late["ok"] and "did not say so" in late["why"]
    # a planner's own stall (not for want of a planner) stays a failure
    plain = judge(plan("m1", "m2"), results("stalled", kills=("m1", "m2")), managers,
                  planners=planners)  # fmt: skip
    assert not plain["ok"] and "nobody explores" in plain["why"]


def test_the_default_team_s_planners_are_its_mothers() -> None:
    assert planner_capable(load_team(default_team_path())) == ("m1", "m2")


def test_no_planner_reasons_read_back_what_the_world_wrote() -> None:
    assert no_planner_reasons(f"{NO_PLANNER}: m1: failed; m2: partial failure in planner") == {
        "m1": "failed", "m2": "partial failure in planner"}
    assert no_planner_reasons(NO_PLANNER) == {}
    assert no_planner_reasons("no manager-capable robot alive") is None
