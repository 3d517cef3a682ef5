"""Shared helpers: reports of robots working at a factor of their nominal performance, with
RA′ from the runtime's definition (:func:`expected_achievement`, what the workers send)."""

from __future__ import annotations

from collections.abc import Collection, Mapping

from agents.coordination.devolution import Allocation
from agents.coordination.monitoring import Assessment, Monitor, Report, expected_achievement
from agents.coordination.team import RobotConfig, TeamConfig

SENT = 4  # messages sent per interval (patches by an explorer, assignments by a planner)
REQUESTED = 2  # plans requested of a planner per interval


def report(robot: RobotConfig, task: str, factor: float = 1.0, dt: float = 10.0) -> Report:
    """``robot``'s report for ``task`` (``"explorer"`` or ``"planner"``) after ``dt`` sim
    seconds at ``factor`` of its nominal performance.

    An explorer has work and a path commanded all ``dt``: it drives ``factor · v_nom · dt``
    and maps its laser swath over that distance, ``2·laser · factor·v_nom·dt``, so its RA′
    for the area is the swath at nominal speed and every ratio RA/RA′ is ``factor`` (for
    ``factor`` ≥ 1 / MAX_SPEEDUP; at 0 it maps and drives nothing: area is not judged, the
    rest is 0).  A planner makes ``factor`` of the plans requested.  Either gets ``factor``
    of its messages acknowledged.
    """
    acked = {"comm": {"acked": factor * SENT}}
    if task == "planner":
        exp = expected_achievement("planner", messages_sent=SENT, plans_requested=REQUESTED)
        return Report(robot.name, task, {"plan": {"plans": factor * REQUESTED}, **acked}, exp)
    if task != "explorer":
        raise ValueError(f"no runtime RA′ for task {task!r}")
    v = robot.speed
    driven = factor * v * dt
    mapped = 2.0 * robot.laser_range * driven
    exp = expected_achievement("explorer", messages_sent=SENT, nominal_speed_m_per_s=v,
                               mapped_m2=mapped, driven_m=driven, work_s=dt,
                               commanded_s=dt)
    ach = {"sense": {"area": mapped}, "act": {"distance": driven, "speed": driven / dt},
           **acked}
    return Report(robot.name, task, ach, exp)


def assess_with(
    team: TeamConfig,
    allocation: Allocation,
    factors: Mapping[str, float] | None = None,
    *,
    silent: Collection[str] = (),
    pulse_lost: Collection[str] = (),
    dt: float = 10.0,
) -> Assessment:
    """One interval: every assigned robot not in ``silent`` reports at its factor (default
    1) for each of its tasks (:func:`report`); then assess with ``pulse_lost``."""
    factors = factors or {}
    reports = [
        report(team.robot(r), task, factors.get(r, 1.0), dt)
        for task, robots in allocation.assignment.items()
        for r in robots
        if r not in silent
    ]
    m = Monitor.from_team(team)
    state = m.record_interval(m.start(), reports)
    return m.assess(state, allocation.assignment, pulse_lost)
