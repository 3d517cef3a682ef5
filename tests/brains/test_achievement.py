"""Achievement numbers (eq 7) worked by hand, and what the monitor makes of them."""

from __future__ import annotations

import pytest

from agents.brains.achievement import ExplorerTally, PlannerTally
from agents.coordination import Monitor, Report, load_default_team
from agents.coordination.monitoring import FLOOR_RATE, Verdict

TEAM = load_default_team()
D1 = TEAM.robot("d1")  # laser 5 m, 0.4 m/s


def as_report(robot: str, task: str, entries: tuple[object, ...]) -> Report:
    ach: dict[str, dict[str, float]] = {}
    exp: dict[str, dict[str, float]] = {}
    for e in entries:
        ach.setdefault(e.category, {})[e.sub] = e.value  # type: ignore[attr-defined]
        exp.setdefault(e.category, {})[e.sub] = e.expected  # type: ignore[attr-defined]
    return Report(robot, task, ach, exp)


def table(entries: tuple[object, ...]) -> dict[str, tuple[float, float]]:
    return {f"{e.category}.{e.sub}": (e.value, e.expected) for e in entries}  # type: ignore[attr-defined]


def tes(tally: ExplorerTally) -> tuple[float, Verdict]:
    m = Monitor.from_team(TEAM)
    st = m.record_interval(m.start(), [as_report("d1", "explorer", tally.entries(D1))])
    p = m.assess(st, {"explorer": ("d1",)}).pair("d1", "explorer")
    return p.tes_ind, p.verdict


def test_healthy_explorer_numbers() -> None:
    # 10 s with a path commanded, drove 4 m (0.4 m/s), mapped 12 m², 3 of 4 patches acked.
    t = ExplorerTally(area_m2=12.0, distance_m=4.0, t_work=10.0, t_cmd=10.0, sent=4, acked=3)
    assert table(t.entries(D1)) == {
        "sense.area": (12.0, pytest.approx(12.0)),  # 12 · (0.4·10 / 4)
        "act.distance": (4.0, pytest.approx(4.0)),  # 0.4 m/s · 10 s
        "act.speed": (pytest.approx(0.4), 0.4),
        "comm.acked": (3.0, 4.0),
    }
    value, verdict = tes(t)
    assert value == pytest.approx(1.0) and verdict is Verdict.OK


def test_degraded_explorer_scores_its_speed_factor() -> None:
    # Factor 0.3: 1.2 m in 10 s, so its best case at nominal speed is 12 / 0.3 = 40 m².
    t = ExplorerTally(area_m2=12.0, distance_m=1.2, t_work=10.0, t_cmd=10.0)
    e = table(t.entries(D1))
    assert e["sense.area"] == (12.0, pytest.approx(40.0))
    assert e["act.speed"] == (pytest.approx(0.12), 0.4)
    value, verdict = tes(t)
    # 0.9·0.3 + 0.1·(0.5·0.3 + 0.5·0.3) = 0.3 < OTES_T = 0.4: poor performance.
    assert value == pytest.approx(0.3)
    assert verdict is Verdict.POOR_PERFORMANCE


def test_dead_laser_holding_still_is_a_partial_failure() -> None:
    # 2 s driving blind, then 8 s holding still: nothing mapped, 0.6 m driven.
    t = ExplorerTally(area_m2=0.0, distance_m=0.6, t_work=10.0, t_cmd=2.0, t_blind=10.0)
    e = table(t.entries(D1))
    assert e["sense.area"] == (0.0, pytest.approx(FLOOR_RATE * 10.0))
    value, verdict = tes(t)
    # 0.9·0 + 0.1·(0.5·0.15 + 0.5·0.75) = 0.045 < TES_T = 0.15.
    assert value == pytest.approx(0.045)
    assert verdict is Verdict.PARTIAL_FAILURE


def test_stalled_drive_is_a_partial_failure() -> None:
    # A path commanded for 10 s, nothing driven, nothing new seen: sense is not judged
    # (nothing expected of a robot that did not move), act is 0.
    t = ExplorerTally(area_m2=0.0, distance_m=0.0, t_work=10.0, t_cmd=10.0)
    value, verdict = tes(t)
    assert value == pytest.approx(0.0)
    assert verdict is Verdict.PARTIAL_FAILURE


def test_driving_through_known_space_is_not_a_failure() -> None:
    t = ExplorerTally(area_m2=0.0, distance_m=4.0, t_work=10.0, t_cmd=10.0)
    assert table(t.entries(D1))["sense.area"] == (0.0, 0.0)
    value, verdict = tes(t)
    assert value == pytest.approx(1.0) and verdict is Verdict.OK


def test_waiting_in_traffic_is_not_a_failure() -> None:
    # Held up by other robots: a path commanded for only 3 s of 10, 1.2 m, 2 m² mapped.
    t = ExplorerTally(area_m2=2.0, distance_m=1.2, t_work=10.0, t_cmd=3.0)
    value, verdict = tes(t)
    # sense 1, distance 1.2/4 = 0.3, speed 1: 0.9 + 0.1·0.65 = 0.965.
    assert value == pytest.approx(0.965)
    assert verdict is Verdict.OK


def test_idle_explorer_is_not_judged() -> None:
    _, verdict = tes(ExplorerTally())
    assert verdict is Verdict.NOT_JUDGED


def test_planner_numbers() -> None:
    p = PlannerTally(requested=3, made=3, sent=2, answered=1)
    assert table(p.entries()) == {"plan.plans": (3.0, 3.0), "comm.acked": (1.0, 2.0)}
    m = Monitor.from_team(TEAM)
    st = m.record_interval(m.start(), [as_report("m1", "planner", p.entries())])
    pa = m.assess(st, {"planner": ("m1",)}).pair("m1", "planner")
    assert pa.tes_ind == pytest.approx(0.9 + 0.1 * 0.5)
    # Nothing requested: not judged.
    st = m.record_interval(m.start(), [as_report("m1", "planner", PlannerTally().entries())])
    assert m.assess(st, {"planner": ("m1",)}).pair("m1", "planner").verdict is \
        Verdict.NOT_JUDGED
