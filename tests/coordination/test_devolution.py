"""Devolution (paper §4): eq 3-5 and steps 1-9 with numbers worked by hand."""

from __future__ import annotations

import pytest

from agents.coordination.devolution import devolve
from agents.coordination.team import load_default_team, parse_team

# Task A needs proc.benchmark 10 and sense.laser 2 (KC: 0.5, 1.0), one robot.
# Task B needs act.base_performance 0.2 (KC 1.0) and weights act.battery 0.5 with a zero
# requirement, two robots.
SMALL = """
[devolution]
max_tasks_per_robot = {max_tasks}
zero_requirement = "{zero}"

[[tasks]]
name = "A"
quantity = 1
requires.proc = {{ benchmark = 10 }}
requires.sense = {{ laser = 2 }}
weights.proc = {{ benchmark = 0.5 }}
weights.sense = {{ laser = 1.0 }}

[[tasks]]
name = "B"
quantity = 2
requires.act = {{ base_performance = 0.2 }}
weights.act = {{ base_performance = 1.0, battery = 0.5 }}

[[robots]]
name = "r1"
tier = "daughter"
capabilities.proc = {{ benchmark = 20 }}
capabilities.sense = {{ laser = 4 }}
capabilities.act = {{ base_performance = 0.4, battery = 50 }}

[[robots]]
name = "r2"
tier = "daughter"
capabilities.proc = {{ benchmark = 10 }}
capabilities.sense = {{ laser = 2 }}
capabilities.act = {{ base_performance = 0.2, battery = 100 }}

[[robots]]
name = "r3"
tier = "mother"
capabilities.proc = {{ benchmark = 5 }}
capabilities.sense = {{ laser = 3 }}
capabilities.act = {{ base_performance = 0.3 }}

[[robots]]
name = "boss"
tier = "grandmother"
capabilities.proc = {{ benchmark = 99 }}
capabilities.sense = {{ laser = 9 }}
capabilities.act = {{ base_performance = 0.9, battery = 100 }}
"""


def small(max_tasks: int = 1, zero: str = "team_max") -> str:
    return SMALL.format(max_tasks=max_tasks, zero=zero)


def test_capability_test_step_1() -> None:
    a = devolve(parse_team(small()))
    assert a.robots == ("r1", "r2", "r3")  # the grandmother is not a worker
    # A: r1 20≥10, 4≥2 yes; r2 10≥10, 2≥2 yes (equality passes); r3 5<10 no.
    # B: 0.4, 0.2, 0.3 ≥ 0.2 all yes.
    assert a.capable.tolist() == [[True, True, False], [True, True, True]]


def test_vots_lh_td_value_eq_3_4() -> None:
    a = devolve(parse_team(small()))
    i_a, i_b = 0, 1
    # eq 3, task A, r1: proc 0.5·20/10 = 1.0; sense 1.0·4/2 = 2.0.
    assert a.suitability[i_a, 0].tolist() == pytest.approx([1.0, 0.0, 2.0, 0.0])
    # LH = 1·1.0 + 1·2.0 = 3.0; TD(r1) = 2 capable tasks − 1 = 1; V = 3.0 − 0.1·1 = 2.9.
    assert a.load_handling[i_a, 0] == pytest.approx(3.0)
    assert a.task_diversity.tolist() == [1, 1, 0]
    assert a.base_value[i_a, 0] == pytest.approx(2.9)
    # r2: 0.5·10/10 + 1.0·2/2 = 1.5; V = 1.5 − 0.1 = 1.4.
    assert a.base_value[i_a, 1] == pytest.approx(1.4)
    # Task B, zero requirement on battery ("team_max": 1 + r/max r, max = 100):
    # r1: 1.0·0.4/0.2 + 0.5·(1 + 50/100) = 2.0 + 0.75 = 2.75; V = 2.75 − 0.1 = 2.65.
    # r2: 1.0·0.2/0.2 + 0.5·(1 + 100/100) = 1.0 + 1.0 = 2.0;  V = 2.0 − 0.1 = 1.9.
    # r3: 1.0·0.3/0.2 + 0.5·(1 + 0/100) = 1.5 + 0.5 = 2.0;   V = 2.0 − 0 = 2.0.
    assert a.base_value[i_b].tolist() == pytest.approx([2.65, 1.9, 2.0])


def test_zero_requirement_unit_policy() -> None:
    a = devolve(parse_team(small(zero="unit")))
    # Battery ratio is 1: r1 2.0 + 0.5 − 0.1 = 2.4; r2 1.0 + 0.5 − 0.1 = 1.4; r3 1.5 + 0.5 = 2.0.
    assert a.base_value[1].tolist() == pytest.approx([2.4, 1.4, 2.0])


def test_steps_5_to_8_rank_order_and_greedy_assignment() -> None:
    a = devolve(parse_team(small(max_tasks=1)))
    assert [(r.robot, round(r.value, 6)) for r in a.ranked("A")] == [("r1", 2.9), ("r2", 1.4)]
    assert [r.robot for r in a.ranked("B")] == ["r1", "r3", "r2"]  # 2.65 > 2.0 > 1.9
    # Step 6: A has 2 capable robots, B has 3: A first.
    assert a.task_order == ("A", "B")
    # Step 8: A takes r1; r1 is full (max 1), so B takes r3 and r2.
    assert a.assignment == {"A": ("r1",), "B": ("r3", "r2")}
    assert a.unassigned_robots == ()
    b = devolve(parse_team(small(max_tasks=2)))
    assert b.assignment == {"A": ("r1",), "B": ("r1", "r3")}
    assert b.tasks_of("r1") == ("A", "B")
    assert b.unassigned_robots == ("r2",)


def test_initial_utilisation_eq_5() -> None:
    a = devolve(parse_team(small(max_tasks=1)))
    # r1 on A: plan = benchmark 10/20 = 0.5; sense = laser 2/4 = 0.5; comm, act 0.
    u = a.utilisation["r1"]["A"]
    assert u.as_dict() == pytest.approx({"plan": 0.5, "comm": 0.0, "sense": 0.5, "act": 0.0})
    assert dict(u.claims) == pytest.approx({"proc.benchmark": 0.5, "sense.laser": 0.5})
    # r2 on B: act = 0.2/0.2 = 1.0 (battery is not required: no claim); r3: 0.2/0.3.
    assert a.utilisation["r2"]["B"].act == pytest.approx(1.0)
    assert a.utilisation["r3"]["B"].act == pytest.approx(2 / 3)
    assert dict(a.utilisation["r3"]["B"].claims) == pytest.approx({"act.base_performance": 2 / 3})
    # Two tasks are not split: each keeps its own claim.
    b = devolve(parse_team(small(max_tasks=2)))
    assert b.utilisation["r1"]["A"].plan == pytest.approx(0.5)
    assert b.utilisation["r1"]["B"].act == pytest.approx(0.5)  # 0.2/0.4


def test_ties_are_broken_by_name() -> None:
    text = """
[[tasks]]
name = "z"
quantity = 1
[[tasks]]
name = "a"
quantity = 1
[[robots]]
name = "b"
tier = "daughter"
[[robots]]
name = "a"
tier = "daughter"
"""
    a = devolve(parse_team(text))
    # Equal V everywhere, equal capable counts: tasks by name, robots by name.
    assert a.task_order == ("a", "z")
    assert [r.robot for r in a.ranked("z")] == ["a", "b"]
    assert a.assignment == {"a": ("a",), "z": ("a",)}  # max_tasks_per_robot = 2


def test_quantity_larger_than_capable_leaves_a_vacancy_and_exclude() -> None:
    text = small().replace("quantity = 2", "quantity = 5")
    a = devolve(parse_team(text))
    assert len(a.assignment["B"]) == 2 and a.vacancies == {"A": 0, "B": 3}
    b = devolve(parse_team(small()), exclude=["r1"])
    assert b.robots == ("r2", "r3")
    assert b.assignment == {"A": ("r2",), "B": ("r3",)}


def test_default_team_allocation() -> None:
    a = devolve(load_default_team())
    # Planner: m1 proc 0.5·40/10 + 0.5·2048/512 = 4, comm 0.5·5/2 + 0.5·60/30 = 2.25,
    # LH 6.25, TD 1: V = 6.15.  m2: 0.5·3 + 0.5·3 + 0.5·2 + 0.5·50/30 = 4.8333 − 0.1.
    assert [(r.robot, round(r.value, 4)) for r in a.ranked("planner")] == [
        ("m1", 6.15), ("m2", 4.7333)]
    # Explorer: 0.5·laser/3 + 0.5·speed/0.2 − 0.1·TD: d1 0.8333 + 1.0 = 1.8333; d3 0.5833 +
    # 0.875 = 1.4583; d2 0.6667 + 0.75 = 1.4167; d4 0.75 + 0.625 = 1.375; m1 1.4167 − 0.1.
    assert [r.robot for r in a.ranked("explorer")] == [
        "d1", "d3", "d2", "d4", "m1", "d6", "m2", "d5"]
    assert a.task_order == ("planner", "explorer")
    assert a.assignment == {"planner": ("m1",), "explorer": ("d1", "d3", "d2")}
    assert a.unassigned_robots == ("d4", "d5", "d6", "m2")
