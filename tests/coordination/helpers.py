"""Shared helpers: run one monitoring interval with achievement = factor × best case."""

from __future__ import annotations

from collections.abc import Collection, Mapping

from agents.coordination.devolution import Allocation
from agents.coordination.monitoring import Assessment, Monitor, Report, expected_achievement
from agents.coordination.team import TeamConfig


def assess_with(
    team: TeamConfig,
    allocation: Allocation,
    factors: Mapping[str, float] | None = None,
    *,
    silent: Collection[str] = (),
    pulse_lost: Collection[str] = (),
    dt: float = 10.0,
) -> Assessment:
    """One interval: every assigned robot not in ``silent`` reports ``factor ×`` its best case
    (default factor 1); then assess with ``pulse_lost``."""
    factors = factors or {}
    reports = []
    for task, robots in allocation.assignment.items():
        for r in robots:
            if r in silent:
                continue
            exp = expected_achievement(team.robot(r), task, dt, messages_sent=4,
                                       plans_requested=2)
            f = factors.get(r, 1.0)
            ach = {c: {k: v * f for k, v in subs.items()} for c, subs in exp.items()}
            reports.append(Report(r, task, ach, exp))
    m = Monitor.from_team(team)
    state = m.record_interval(m.start(), reports)
    return m.assess(state, allocation.assignment, pulse_lost)
