"""Task reallocation (paper §6.2): V·OTES re-ranking and rules 1-6 on the default team.

Default team explorer values (see test_devolution): d1 1.8333, d3 1.4583, d2 1.4167,
d4 1.375, m1 1.3167, d6 1.2083, m2 1.1917, d5 1.0; planner m1 6.15, m2 4.7333.
Devolution: planner m1; explorer d1, d3, d2; spares d4, d5, d6, m2.
"""

from __future__ import annotations

import pytest

from agents.coordination.devolution import devolve
from agents.coordination.monitoring import Monitor, Verdict
from agents.coordination.reallocation import Outcome, reallocate
from agents.coordination.team import TeamConfig, default_team_path, load_default_team, parse_team
from tests.coordination.helpers import assess_with, report


def team_with(explorers: int) -> TeamConfig:
    text = default_team_path().read_text(encoding="utf-8")
    return parse_team(text.replace("quantity = 3", f"quantity = {explorers}"))


def test_no_failures_and_full_success_changes_nothing() -> None:
    team = load_default_team()
    a = devolve(team)
    r = reallocate(a, assess_with(team, a))  # every OTES = 1 → V′ = V
    assert not r.changed and r.changes == ()
    assert r.allocation.assignment == a.assignment


def test_value_is_updated_with_otes() -> None:
    team = load_default_team()
    a = devolve(team)
    # d2 at 50 %: OTES_ind = 0.5 ≥ OTES_T (not PP); V′ = 1.4167 · 0.5 = 0.7083, below d5's 1.0.
    r = reallocate(a, assess_with(team, a, {"d2": 0.5}))
    ranked = {x.robot: x.value for x in r.allocation.ranked("explorer")}
    assert ranked["d2"] == pytest.approx(1.416667 * 0.5, abs=1e-5)
    assert [x.robot for x in r.allocation.ranked("explorer")][-1] == "d2"
    assert r.allocation.assignment["explorer"] == ("d1", "d3", "d4")
    c = r.change("d2")
    assert c is not None and c.outcome is Outcome.LEFT and c.verdict is None
    assert "V·OTES_ind" in c.reasons[0]
    joined = r.change("d4")
    assert joined is not None and joined.outcome is Outcome.JOINED
    # Same inputs again: nothing changes (V′ is always V·OTES, never compounded).
    again = reallocate(r.allocation, assess_with(team, a, {"d2": 0.5}))
    assert not again.changed
    assert again.allocation.assignment == r.allocation.assignment


def test_rule_1_complete_failure_removed_everywhere_spare_joins() -> None:
    team = load_default_team()
    a = devolve(team)
    x = assess_with(team, a, silent={"d1"}, pulse_lost={"d1"})
    assert x.pair("d1", "explorer").verdict is Verdict.COMPLETE_FAILURE
    r = reallocate(a, x)
    assert all("d1" not in [y.robot for y in r.allocation.ranked(t)] for t in r.allocation.tasks)
    assert r.allocation.assignment["explorer"] == ("d3", "d2", "d4")
    c = r.change("d1")
    assert c is not None and c.outcome is Outcome.NO_TASK and "rule 1" in c.reasons[0]
    # A dead spare, known only from its pulse, is removed too.
    r2 = reallocate(a, assess_with(team, a), complete_failures={"d4"})
    assert "d4" not in [y.robot for y in r2.allocation.ranked("explorer")]


def test_rules_2_3_partial_failure_loses_task_and_drops_elsewhere() -> None:
    team = team_with(8)  # every capable explorer is wanted
    a = devolve(team)
    assert a.assignment["planner"] == ("m1",) and "m1" in a.assignment["explorer"]
    # m1 reports zero achievement for both its tasks: PF on planner and on explorer.
    x = assess_with(team, a, {"m1": 0.0})
    assert x.pair("m1", "planner").verdict is Verdict.PARTIAL_FAILURE
    assert x.pair("m1", "explorer").verdict is Verdict.PARTIAL_FAILURE
    r = reallocate(a, x)
    assert "m1" not in [y.robot for y in r.allocation.ranked("planner")]
    assert "m1" not in [y.robot for y in r.allocation.ranked("explorer")]
    assert r.allocation.assignment["planner"] == ("m2",)
    c = r.change("m1")
    assert c is not None and c.outcome is Outcome.NO_TASK
    assert "rule 2" in c.reasons[0]


def test_rule_3_partial_failure_gets_another_task_at_the_bottom() -> None:
    team = team_with(8)
    a = devolve(team)
    # Only m1's planner data is bad; its explorer data is fine.
    m = Monitor.from_team(team)
    reps = [report(team.robot(rb), task, 0.0 if (rb, task) == ("m1", "planner") else 1.0)
            for task, robots in a.assignment.items() for rb in robots]
    x = m.assess(m.record_interval(m.start(), reps), a.assignment)
    assert x.failures() == {("m1", "planner"): Verdict.PARTIAL_FAILURE}
    r = reallocate(a, x)
    assert r.allocation.assignment["planner"] == ("m2",)
    # m1 still explores but ranks at the bottom of the explorer row (rule 3).
    assert [y.robot for y in r.allocation.ranked("explorer")][-1] == "m1"
    assert "m1" in r.allocation.assignment["explorer"]
    c = r.change("m1")
    assert c is not None and c.outcome is Outcome.ANOTHER_TASK
    assert "rule 3" in c.reasons[0]
    assert ("explorer", "m1") in r.allocation.demoted


def test_rule_4_poor_performance_bottom_kept_or_dropped() -> None:
    team = load_default_team()
    a = devolve(team)
    x = assess_with(team, a, {"d2": 0.3})  # OTES 0.3 < 0.4
    assert x.failures() == {("d2", "explorer"): Verdict.POOR_PERFORMANCE}
    r = reallocate(a, x)
    assert [y.robot for y in r.allocation.ranked("explorer")][-1] == "d2"
    c = r.change("d2")
    assert c is not None and c.outcome is Outcome.NO_TASK and "rule 4" in c.reasons[0]
    # With room for every explorer, the PP robot keeps its task (ranked last).
    big = team_with(8)
    b = devolve(big)
    rb = reallocate(b, assess_with(big, b, {"d2": 0.3}))
    c2 = rb.change("d2")
    assert c2 is not None and c2.outcome is Outcome.KEPT_TASK
    assert [y.robot for y in rb.allocation.ranked("explorer")][-1] == "d2"


def test_rule_5_promotes_tracked_drive_but_not_over_rule_4() -> None:
    team = load_default_team()
    a = devolve(team)
    r = reallocate(a, assess_with(team, a), needs_drive={"explorer": "tracked"})
    assert r.allocation.ranked("explorer")[0].robot == "d6"
    assert r.allocation.assignment["explorer"] == ("d6", "d1", "d3")
    left = r.change("d2")
    assert left is not None and "rule 5" in left.reasons[0]
    joined = r.change("d6")
    assert joined is not None and "rule 5" in joined.reasons[0]
    # d6 poor while holding explorer: rule 4 outranks rule 5.
    x = assess_with(team, r.allocation, {"d6": 0.2})
    r2 = reallocate(r.allocation, x, needs_drive={"explorer": "tracked"})
    assert [y.robot for y in r2.allocation.ranked("explorer")][-1] == "d6"


def test_rule_6_quantity_follows_progress() -> None:
    team = load_default_team()
    a = devolve(team)
    r = reallocate(a, assess_with(team, a), remaining={"explorer": 1})
    assert r.allocation.quantity["explorer"] == 1
    assert r.allocation.assignment["explorer"] == ("d1",)
    c = r.change("d3")
    assert c is not None and c.outcome is Outcome.LEFT and "rule 6" in c.reasons[0]
    r0 = reallocate(a, assess_with(team, a), remaining={"explorer": 0})
    assert r0.allocation.assignment["explorer"] == ()
    # More remaining than the team quantity never raises it.
    r9 = reallocate(a, assess_with(team, a), remaining={"explorer": 9})
    assert r9.allocation.quantity["explorer"] == 3


def test_bad_rule_inputs() -> None:
    team = load_default_team()
    a = devolve(team)
    x = assess_with(team, a)
    with pytest.raises(ValueError, match="needs_drive names unknown task"):
        reallocate(a, x, needs_drive={"digger": "tracked"})
    with pytest.raises(ValueError, match="remaining"):
        reallocate(a, x, remaining={"explorer": -1})


def test_json_lists_changes() -> None:
    team = load_default_team()
    a = devolve(team)
    r = reallocate(a, assess_with(team, a, silent={"d1"}, pulse_lost={"d1"}))
    j = r.to_json()
    assert j["changes"][0] == {  # type: ignore[index]
        "robot": "d1", "before": ["explorer"], "after": [], "verdict": "COMPLETE_FAILURE",
        "failed_task": None, "outcome": "no task",
        "reasons": ["complete failure: removed from every task (rule 1)"],
    }
