"""Monitoring and failure detection (paper §6.1, eq 7-16) with numbers worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.coordination.monitoring import (
    FLOOR_RATE,
    MAX_SPEEDUP,
    NEUTRAL,
    Judgement,
    Monitor,
    Report,
    TaskBatch,
    Verdict,
    expected_achievement,
    success,
)
from agents.coordination.team import load_default_team, parse_team
from agents.exploration.assignment import estimated_completion

# One task, KA: sense.area 1.0, act.distance 0.5, act.speed 0.5; w_cat: sense 0.9, act 0.1.
# Effective weights w·ka (schema order plan, comm, sense, act; subs by name):
#   act.distance 0.05, act.speed 0.05, sense.area 0.9  → schema keys sense.area, act.*.
TEAM = parse_team("""
[monitoring]
tes_threshold = 0.15
otes_threshold = 0.4
[[tasks]]
name = "explore"
quantity = 2
achievement_weights.sense = { area = 1.0 }
achievement_weights.act = { distance = 0.5, speed = 0.5 }
category_weights = { sense = 0.9, act = 0.1, plan = 1.0 }
load_weights.plan = { memory = 1.0 }
[[robots]]
name = "a"
tier = "daughter"
[[robots]]
name = "b"
tier = "daughter"
""")
ASSIGN = {"explore": ("a", "b")}


def rep(robot: str, area: tuple[float, float], dist: tuple[float, float],
        speed: tuple[float, float]) -> Report:
    return Report(robot, "explore",
                  {"sense": {"area": area[0]}, "act": {"distance": dist[0], "speed": speed[0]}},
                  {"sense": {"area": area[1]}, "act": {"distance": dist[1], "speed": speed[1]}})


def test_schema_weights_eq_10() -> None:
    m = Monitor.from_team(TEAM)
    s = m.schemas["explore"]
    assert s.keys == (("sense", "area"), ("act", "distance"), ("act", "speed"))
    # w_cat · ka: 0.9·1.0, 0.1·0.5, 0.1·0.5.
    assert s.weight.tolist() == pytest.approx([0.9, 0.05, 0.05])


def test_tes_eq_11_12_and_overall_eq_8_9() -> None:
    m = Monitor.from_team(TEAM)
    s1 = m.record_interval(m.start(), [
        rep("a", (6, 10), (2, 4), (0.2, 0.4)),
        rep("b", (4, 10), (4, 4), (0.4, 0.4)),
    ])
    x = m.assess(s1, ASSIGN)
    pa, pb = x.pair("a", "explore"), x.pair("b", "explore")
    # eq 11, a: 0.9·6/10 + 0.05·2/4 + 0.05·0.2/0.4 = 0.54 + 0.025 + 0.025 = 0.59.
    assert pa.tes_ind == pytest.approx(0.59)
    # b: 0.9·4/10 + 0.05·1 + 0.05·1 = 0.46.
    assert pb.tes_ind == pytest.approx(0.46)
    # eq 12, team expected: area 20, distance 8, speed 0.8.
    # a: 0.9·6/20 + 0.05·2/8 + 0.05·0.2/0.8 = 0.27 + 0.0125 + 0.0125 = 0.295.
    # b: 0.9·4/20 + 0.05·4/8 + 0.05·0.4/0.8 = 0.18 + 0.025 + 0.025 = 0.23.
    assert pa.tes_tm == pytest.approx(0.295)
    assert pb.tes_tm == pytest.approx(0.23)
    # After one interval, overall = instantaneous.
    assert pa.otes_ind == pytest.approx(0.59) and pa.otes_tm == pytest.approx(0.295)
    assert pa.verdict is Verdict.OK and pb.verdict is Verdict.OK

    # Interval 2: a at best case, b pulses but sends nothing.
    s2 = m.record_interval(s1, [rep("a", (10, 10), (4, 4), (0.4, 0.4))])
    assert s2.interval == 2
    ora, ora_exp = s2.overall("explore", "a")
    # eq 8-9: ORA = 6+10, 2+4, 0.2+0.4; ORA' = 10+10, 4+4, 0.4+0.4.
    assert ora.tolist() == pytest.approx([16, 6, 0.6])
    assert ora_exp.tolist() == pytest.approx([20, 8, 0.8])
    x2 = m.assess(s2, ASSIGN)
    pa, pb = x2.pair("a", "explore"), x2.pair("b", "explore")
    assert pa.tes_ind == pytest.approx(1.0)
    # OTES_ind a: 0.9·16/20 + 0.05·6/8 + 0.05·0.6/0.8 = 0.72 + 0.0375 + 0.0375 = 0.795.
    assert pa.otes_ind == pytest.approx(0.795)
    # OTES_tm over team ORA′: area 30, distance 12, speed 1.2.
    # a: 0.9·16/30 + 0.05·6/12 + 0.05·0.6/1.2 = 0.48 + 0.025 + 0.025 = 0.53.
    # b: 0.9·4/30 + 0.05·4/12 + 0.05·0.4/1.2 = 0.12 + 0.01667 + 0.01667 = 0.15333.
    assert pa.otes_tm == pytest.approx(0.53)
    assert pb.otes_tm == pytest.approx(0.153333, abs=1e-5)
    # eq 15: TS = OTES_tm.
    assert x2.task_scores("explore") == pytest.approx({"a": 0.53, "b": 0.153333}, abs=1e-5)
    assert pa.task_score == pa.otes_tm
    # b sent nothing: TES not judged (explicit neutral value), OTES still 0.46 → OK.
    assert pb.tes_status is Judgement.NOT_JUDGED and pb.tes_ind == NEUTRAL
    assert pb.tes_tm == pytest.approx(0.5)  # equal share 1/n for 2 members
    assert pb.otes_ind == pytest.approx(0.46) and pb.verdict is Verdict.OK


def test_unjudged_sub_categories_drop_out_and_ratios_clip() -> None:
    # Expected area 0 (travelling): judged weights 0.05 + 0.05 = 0.1;
    # TES = Σw · (0.05·2/4 + 0.05·0.2/0.4) / 0.1 = 1.0 · 0.05 / 0.1 = 0.5.
    value, judged = success(np.array([[0.0, 2, 0.2]]), np.array([[0.0, 4, 0.4]]),
                            np.array([0.9, 0.05, 0.05]))
    assert value.tolist() == pytest.approx([0.5]) and judged.tolist() == [True]
    # Over-achievement clips to 1: 0.9·min(15/10, 1) + 0.05 + 0.05 = 1.0.
    value, _ = success(np.array([[15.0, 4, 0.4]]), np.array([[10.0, 4, 0.4]]),
                       np.array([0.9, 0.05, 0.05]))
    assert value.tolist() == pytest.approx([1.0])
    # Nothing expected at all: not judged, neutral.
    value, judged = success(np.zeros((1, 3)), np.zeros((1, 3)), np.array([0.9, 0.05, 0.05]))
    assert value.tolist() == [NEUTRAL] and judged.tolist() == [False]


def test_failure_detection_cf_pf_pp_and_not_judged() -> None:
    m = Monitor.from_team(TEAM)
    # Nothing recorded yet: not judged.
    x0 = m.assess(m.start(), ASSIGN)
    assert {p.verdict for p in x0.pairs()} == {Verdict.NOT_JUDGED}
    assert x0.pair("a", "explore").otes_status is Judgement.NOT_JUDGED
    # a's laser is dead but it drives: 0.9·0 + 0.05 + 0.05 = 0.1 < TES_T 0.15 → PF (eq 13).
    # b at 30 %: 0.9·0.3 + 0.05·0.3 + 0.05·0.3 = 0.3 ≥ 0.15, OTES 0.3 < OTES_T 0.4 → PP (eq 14).
    s = m.record_interval(m.start(), [
        rep("a", (0, 10), (4, 4), (0.4, 0.4)),
        rep("b", (3, 10), (1.2, 4), (0.12, 0.4)),
    ])
    x = m.assess(s, ASSIGN)
    assert x.pair("a", "explore").tes_ind == pytest.approx(0.1)
    assert x.pair("b", "explore").otes_ind == pytest.approx(0.3)
    assert x.failures() == {("a", "explore"): Verdict.PARTIAL_FAILURE,
                            ("b", "explore"): Verdict.POOR_PERFORMANCE}
    # CF: no pulse and no data.  A lost pulse with data is not CF.
    s2 = m.record_interval(s, [rep("b", (3, 10), (1.2, 4), (0.12, 0.4))])
    x2 = m.assess(s2, ASSIGN, pulse_lost={"a", "b"})
    assert x2.pair("a", "explore").verdict is Verdict.COMPLETE_FAILURE
    assert x2.pair("b", "explore").verdict is Verdict.POOR_PERFORMANCE
    assert Verdict.COMPLETE_FAILURE.failed and not Verdict.NOT_JUDGED.failed


def test_rls_uses_load_weights() -> None:
    m = Monitor.from_team(TEAM)
    r = Report("a", "explore", {}, {}, load={"plan": {"memory": 30}},
               expected_load={"plan": {"memory": 40}})
    x = m.assess(m.record_interval(m.start(), [r]), ASSIGN)
    assert x.pair("a", "explore").rls == pytest.approx(0.75)  # 1.0·30/40
    assert x.pair("a", "explore").verdict is Verdict.NOT_JUDGED  # no RA′


def test_array_batches_equal_reports() -> None:
    m = Monitor.from_team(TEAM)
    reps = [rep("a", (6, 10), (2, 4), (0.2, 0.4)), rep("b", (4, 10), (4, 4), (0.4, 0.4))]
    batch = TaskBatch("explore", ("a", "b"), np.array([[6, 2, 0.2], [4, 4, 0.4]]),
                      np.array([[10, 4, 0.4], [10, 4, 0.4]]))
    x1 = m.assess(m.record_interval(m.start(), reps), ASSIGN)
    x2 = m.assess(m.record_interval(m.start(), [batch]), ASSIGN)
    assert x1.pairs() == x2.pairs()
    # the monitor's own batches (checked report by report) record as the reports do
    (own,) = m.batch(reps)
    assert own.checked and not batch.checked
    x3 = m.assess(m.record_interval(m.start(), [own]), ASSIGN)
    assert x3.pairs() == x1.pairs()


def test_a_window_is_its_intervals_recorded_in_turn_bit_for_bit() -> None:
    """Monitor.window (the manager's OTES window, in one pass) against folding
    record_interval from start(): every array equal bit for bit, with its dtype and shape,
    over random intervals where pairs join mid-window, leave, report as Reports, as checked
    and unchecked batches, with and without load arrays, in values whose sums round."""
    team = load_default_team()
    m = Monitor.from_team(team)
    rng = np.random.default_rng(7)
    robots = [r.name for r in team.robots]
    for trial in range(200):
        intervals: list[list[Report | TaskBatch]] = []
        for _ in range(int(rng.integers(0, 6))):
            data: list[Report | TaskBatch] = []
            for task in m.tasks:
                who = tuple(sorted(str(r) for r in rng.choice(robots, int(rng.integers(0, 4)),
                                                                   replace=False)))
                if not who or rng.random() < 0.2:
                    continue
                w, wl = len(m.schemas[task].keys), len(m.load_schemas[task].keys)
                def values(shape: tuple[int, int]) -> np.ndarray:
                    x = rng.random(shape) * 10.0 ** rng.integers(-17, 17, shape)
                    return np.where(rng.random(shape) < 0.3, 0.0, x)
                load = values((len(who), wl)) if rng.random() < 0.7 else None
                b = TaskBatch(task, who, values((len(who), w)), values((len(who), w)), load,
                              values((len(who), wl)) if rng.random() < 0.7 else None,
                              checked=bool(rng.random() < 0.5))
                data.append(b)
            intervals.append(data)
        fold = m.start()
        for data in intervals:
            fold = m.record_interval(fold, data)
        got = m.window(intervals)
        assert got.interval == fold.interval == len(intervals)
        assert got.pair_robot == fold.pair_robot and dict(got.index) == dict(fold.index)
        for name in ("pair_task", "reported", "intervals", "ra", "ra_exp", "ora", "ora_exp",
                     "ru", "ru_exp", "oru", "oru_exp"):
            a, b = getattr(got, name), getattr(fold, name)
            assert a.dtype == b.dtype and a.shape == b.shape, (trial, name)
            assert a.tobytes() == b.tobytes(), (trial, name)
    # Reports go through the same path as batches, and bad input raises as it does there.
    reps = [rep("a", (6, 10), (2, 4), (0.2, 0.4)), rep("b", (4, 10), (4, 4), (0.4, 0.4))]
    tm = Monitor.from_team(TEAM)
    one = tm.window([reps, reps[:1]])
    two = tm.record_interval(tm.record_interval(tm.start(), reps), reps[:1])
    assert tm.assess(one, ASSIGN).pairs() == tm.assess(two, ASSIGN).pairs()
    with pytest.raises(ValueError, match="unknown task"):
        tm.window([reps, [Report("a", "dance", {}, {})]])


def test_bad_reports_raise_value_errors_naming_the_input() -> None:
    m = Monitor.from_team(TEAM)
    with pytest.raises(ValueError, match=r"no sub-category sense\.smell"):
        m.record_interval(m.start(), [Report("a", "explore", {"sense": {"smell": 1}}, {})])
    with pytest.raises(ValueError, match="must be finite"):
        m.record_interval(m.start(), [Report("a", "explore", {"sense": {"area": -1}}, {})])
    with pytest.raises(ValueError, match="unknown task"):
        m.record_interval(m.start(), [Report("a", "dance", {}, {})])
    with pytest.raises(ValueError, match="twice"):
        m.record_interval(m.start(), [TaskBatch("explore", ("a", "a"), np.zeros((2, 3)),
                                                np.zeros((2, 3)))])
    with pytest.raises(ValueError, match="shape"):
        m.record_interval(m.start(), [TaskBatch("explore", ("a",), np.zeros((1, 2)),
                                                np.zeros((1, 2)))])
    for bad in (-1.0, math.nan, math.inf, -math.inf):
        values = np.array([[1.0, bad, 0.0]])
        with pytest.raises(ValueError, match="finite and ≥ 0"):
            m.record_interval(m.start(), [TaskBatch("explore", ("a",), values, np.ones((1, 3)))])
        with pytest.raises(ValueError, match="finite and ≥ 0"):
            m.record_interval(m.start(), [TaskBatch("explore", ("a",), np.ones((1, 3)), values)])
    empty = m.record_interval(m.start(), [TaskBatch("explore", (), np.zeros((0, 3)),
                                                    np.zeros((0, 3)))])  # fmt: skip
    assert empty.interval == 1 and empty.pair_robot == ()


def ect(t_e: float, a_c: float, a_n: float, a_0: float, e_0: float, t_m: float) -> float:
    return estimated_completion(
        exploration_time_s=t_e, unexplored_current_m2=a_c, unexplored_new_m2=a_n,
        explored_total_m2=a_0, predicted_rate_m2_per_s=e_0, monitor_period_s=t_m,
    )


def test_estimated_completion_eq_16() -> None:
    # The one ECT definition (the planner's, agents.exploration.assignment).
    # t_e = 100 s > T_m = 10 s: 100 · (30 + 50) / 40 = 200 s.
    assert ect(100, 30, 50, 40, 2, 10) == pytest.approx(200)
    # t_e = 5 s ≤ T_m: (30 + 50) / E_0 = 80 / 2 = 40 s.
    assert ect(5, 30, 50, 0, 2, 10) == pytest.approx(40)
    # A rate of 0 with area left never finishes, in either branch.
    assert ect(100, 30, 50, 0, 2, 10) == math.inf
    assert ect(5, 30, 50, 0, 0, 10) == math.inf
    # Nothing left: done now, whatever the rate.
    assert ect(5, 0, 0, 0, 0, 10) == 0.0
    assert ect(100, 0, 0, 0, 2, 10) == 0.0
    with pytest.raises(ValueError, match="explored_total_m2"):
        ect(5, 1, 1, -1, 1, 10)


def test_expected_achievement_is_what_explorers_report() -> None:
    # v_nom = 0.4 m/s (d1's VOM), 10 s of work, all with a path commanded.
    v = load_default_team().robot("d1").speed
    assert v == 0.4
    # Drove 4 m (nominal speed), mapped 12 m², 4 patches sent:
    # area 12 · (0.4·10 / 4) = 12 m²; distance 0.4·10 = 4 m; speed 0.4 m/s; acked 4.
    e = expected_achievement("explorer", messages_sent=4, nominal_speed_m_per_s=v,
                             mapped_m2=12.0, driven_m=4.0, work_s=10.0, commanded_s=10.0)
    assert e == {"sense": {"area": pytest.approx(12.0)},
                 "act": {"distance": pytest.approx(4.0), "speed": 0.4},
                 "comm": {"acked": 4.0}}
    # At 30 % of its speed (1.2 m), the same 12 m² is 30 % of its best case: 12 · 4/1.2 = 40.
    e = expected_achievement("explorer", nominal_speed_m_per_s=v, mapped_m2=12.0, driven_m=1.2,
                             work_s=10.0, commanded_s=10.0)
    assert e["sense"]["area"] == pytest.approx(40.0)
    # Barely moved (0.1 m): the speed-up 4/0.1 = 40 is capped at MAX_SPEEDUP: 2 · 10 = 20 m².
    e = expected_achievement("explorer", nominal_speed_m_per_s=v, mapped_m2=2.0, driven_m=0.1,
                             work_s=10.0, commanded_s=10.0)
    assert MAX_SPEEDUP == 10.0 and e["sense"]["area"] == pytest.approx(20.0)
    # Scans empty for 10 s, 0.6 m in 2 s commanded: floor 0.05 · 10 = 0.5 m²; speed 0.4.
    e = expected_achievement("explorer", nominal_speed_m_per_s=v, driven_m=0.6, work_s=10.0,
                             commanded_s=2.0, blind_s=10.0)
    assert FLOOR_RATE == 0.05 and e["sense"]["area"] == pytest.approx(0.5)
    assert e["act"] == {"distance": pytest.approx(4.0), "speed": 0.4}
    # Work but no path commanded (waiting): no speed, no area expected; distance still is.
    e = expected_achievement("explorer", nominal_speed_m_per_s=v, mapped_m2=3.0, work_s=10.0)
    assert e["sense"] == {"area": 0.0} and e["act"] == {"distance": pytest.approx(4.0),
                                                         "speed": 0.0}
    # Planner: plans requested and assignments sent.
    assert expected_achievement("planner", messages_sent=3, plans_requested=2) == {
        "plan": {"plans": 2.0}, "comm": {"acked": 3.0}}
    with pytest.raises(ValueError, match="role"):
        expected_achievement("manager")  # type: ignore[arg-type]


def test_default_team_laser_fault_is_a_partial_failure() -> None:
    team = load_default_team()
    m = Monitor.from_team(team)
    d1 = team.robot("d1")
    # A dead laser: 10 s driving at 0.4 m/s with every scan empty, nothing mapped, 4 patches
    # sent and acked.  RA′: area = floor 0.05 · 10 = 0.5 m², distance 4 m, speed 0.4, acked 4.
    exp = expected_achievement("explorer", messages_sent=4, nominal_speed_m_per_s=d1.speed,
                               driven_m=4.0, work_s=10.0, commanded_s=10.0, blind_s=10.0)
    dead_laser = {"sense": {"area": 0.0}, "act": {"distance": 4.0, "speed": 0.4},
                  "comm": {"acked": 4.0}}
    x = m.assess(m.record_interval(m.start(), [Report("d1", "explorer", dead_laser, exp)]),
                 {"explorer": ("d1",)})
    # 0.9·0 + 0.1·(0.5·1 + 0.5·1) + 0·1 = 0.1 < TES_T = 0.15.
    assert x.pair("d1", "explorer").tes_ind == pytest.approx(0.1)
    assert x.pair("d1", "explorer").verdict is Verdict.PARTIAL_FAILURE


def test_team_success_function_matches_eq_12() -> None:
    from agents.coordination.monitoring import team_success

    w = np.array([0.9, 0.05, 0.05])
    ra = np.array([[6.0, 2, 0.2], [4, 4, 0.4]])
    exp = np.array([[10.0, 4, 0.4], [10, 4, 0.4]])
    value, judged = team_success(ra, exp, w, np.array([True, True]))
    assert value.tolist() == pytest.approx([0.295, 0.23])  # as in test_tes_eq_11_12
    assert judged.all()
    value, judged = team_success(ra, np.zeros_like(exp), w, np.array([True, True]))
    assert value.tolist() == [0.5, 0.5] and not judged.any()  # equal share 1/n
