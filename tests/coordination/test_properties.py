"""Hypothesis properties of devolution and reallocation (issue 3)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.coordination.devolution import Allocation, devolve
from agents.coordination.monitoring import Assessment, Monitor, TaskBatch, Verdict
from agents.coordination.reallocation import reallocate
from agents.coordination.team import TeamConfig

SUBS = [("proc", "benchmark"), ("proc", "memory"), ("sense", "laser"),
        ("act", "base_performance"), ("act", "battery")]
small = st.sampled_from([0.0, 1.0, 2.0, 3.0])  # few values → many ties


@st.composite
def teams(draw: st.DrawFn) -> TeamConfig:
    n_r = draw(st.integers(0, 7))
    n_t = draw(st.integers(0, 4))

    def resources(values: st.SearchStrategy[float]) -> dict[str, dict[str, float]]:
        out: dict[str, dict[str, float]] = {}
        for t, s in SUBS:
            v = draw(values)
            if v:
                out.setdefault(t, {})[s] = v
        return out

    tasks = [{
        "name": f"t{i}",
        "quantity": draw(st.integers(0, 4)),
        "requires": resources(small),
        "weights": resources(st.sampled_from([0.0, 0.5, 1.0])),
        "achievement_weights": {"sense": {"area": 1.0}, "act": {"distance": 1.0}},
        "category_weights": {"sense": 0.8, "act": 0.2},
    } for i in range(n_t)]
    robots = [{
        "name": f"r{j}",
        "tier": draw(st.sampled_from(["mother", "daughter"])),
        "drive": draw(st.sampled_from(["wheeled", "tracked"])),
        "capabilities": resources(small),
    } for j in range(n_r)]
    return TeamConfig.model_validate({
        "devolution": {"max_tasks_per_robot": draw(st.integers(1, 3)),
                       "w_td": draw(st.sampled_from([-0.1, 0.0, 0.2])),
                       "zero_requirement": draw(st.sampled_from(["team_max", "unit"]))},
        "tasks": tasks,
        "robots": robots,
    })


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[TeamConfig, Allocation, Assessment, dict[str, Any]]:
    team = draw(teams())
    a = devolve(team)
    m = Monitor.from_team(team)
    batches = []
    for t in a.task_order:
        robots = tuple(sorted(a.assignment[t]))
        f = np.array([draw(st.sampled_from([0.0, 0.05, 0.3, 0.6, 1.0])) for _ in robots])
        exp = np.ones((len(robots), 2)) * 10.0
        batches.append(TaskBatch(t, robots, exp * f[:, None], exp))
    state = m.record_interval(m.start(), batches)
    lost = set(draw(st.lists(st.sampled_from(a.robots), unique=True))) if a.robots else set()
    silent = {r for r in lost if draw(st.booleans())}
    if silent:  # silent robots send nothing this interval
        batches = [TaskBatch(b.task, tuple(r for r in b.robots if r not in silent),
                             b.achieved[[r not in silent for r in b.robots]],
                             b.expected[[r not in silent for r in b.robots]]) for b in batches]
        state = m.record_interval(m.start(), batches)
    x = m.assess(state, a.assignment, lost)
    kwargs: dict[str, Any] = {}
    if a.tasks and draw(st.booleans()):
        kwargs["needs_drive"] = {draw(st.sampled_from(a.tasks)): "tracked"}
    if a.tasks and draw(st.booleans()):
        kwargs["remaining"] = {draw(st.sampled_from(a.tasks)): draw(st.integers(0, 3))}
    return team, a, x, kwargs


def capable(team: TeamConfig, robot: str, task: str) -> bool:
    r, t = team.robot(robot).capabilities, team.task(task).requires
    return all(r.get(ty, s) >= v for ty, s, v in t.items())


def check_valid(team: TeamConfig, a: Allocation) -> None:
    load: dict[str, int] = {}
    for t, robots in a.assignment.items():
        assert len(robots) <= a.quantity[t] <= team.task(t).quantity
        assert len(set(robots)) == len(robots)
        for r in robots:
            assert capable(team, r, t), (r, t)
            load[r] = load.get(r, 0) + 1
    assert all(n <= team.devolution.max_tasks_per_robot for n in load.values())


@settings(max_examples=150, deadline=None)
@given(teams())
def test_devolution_never_assigns_incapable_or_exceeds_quantity(team: TeamConfig) -> None:
    a = devolve(team)
    check_valid(team, a)
    for t in a.tasks:
        assert {x.robot for x in a.ranked(t)} == {
            r.name for r in team.workers if capable(team, r.name, t)}


@settings(max_examples=150, deadline=None)
@given(scenarios())
def test_reallocation_invariants(s: tuple[TeamConfig, Allocation, Assessment, dict[str, Any]]
                                 ) -> None:
    team, a, x, kwargs = s
    r = reallocate(a, x, **kwargs)
    b = r.allocation
    check_valid(team, b)
    verdicts = x.verdicts()
    cf = {rb for (rb, _), v in verdicts.items() if v is Verdict.COMPLETE_FAILURE}
    for t in b.tasks:
        row = [y.robot for y in b.ranked(t)]
        # No CF robot holds or ranks for any task.
        assert not cf & set(row) and not cf & set(b.assignment[t])
    for (rb, t), v in verdicts.items():
        row = [y.robot for y in b.ranked(t)]
        if v is Verdict.PARTIAL_FAILURE:
            # A PF robot never holds (or ranks for) its failed task.
            assert rb not in b.assignment[t] and rb not in row
        if v is Verdict.POOR_PERFORMANCE:
            # A PP robot ranks last for its task: only demoted robots rank below it.
            below = row[row.index(rb) + 1:]
            for other in below:
                ov = verdicts.get((other, t))
                assert ov is Verdict.POOR_PERFORMANCE or (t, other) in b.demoted
    for c in r.changes:
        if c.verdict is not None and c.verdict is not Verdict.COMPLETE_FAILURE:
            assert c.outcome.value in {"another task", "kept its task", "no task"}
            if c.verdict is Verdict.PARTIAL_FAILURE:
                assert c.outcome.value != "kept its task"
    # Same input → same output.
    r2 = reallocate(a, x, **kwargs)
    assert json.dumps(r.to_json()) == json.dumps(r2.to_json())
    # Reallocating again with the same assessment and rule inputs changes nothing.
    r3 = reallocate(b, x, **kwargs)
    assert r3.allocation.assignment == b.assignment and not r3.changed


@settings(max_examples=100, deadline=None)
@given(teams())
def test_no_failures_and_unchanged_otes_changes_nothing(team: TeamConfig) -> None:
    a = devolve(team)
    m = Monitor.from_team(team)
    batches = [TaskBatch(t, tuple(sorted(a.assignment[t])),
                         np.full((len(a.assignment[t]), 2), 5.0),
                         np.full((len(a.assignment[t]), 2), 5.0)) for t in a.task_order]
    x = m.assess(m.record_interval(m.start(), batches), a.assignment)
    assert not x.failures()
    r = reallocate(a, x)
    assert not r.changed and r.changes == ()
    assert json.dumps(r.allocation.to_json()) == json.dumps(a.to_json())


@settings(max_examples=50, deadline=None)
@given(teams())
def test_devolution_is_deterministic(team: TeamConfig) -> None:
    assert json.dumps(devolve(team).to_json()) == json.dumps(devolve(team).to_json())
