"""Poor performance, partial and complete failures in the in-test world (paper §6, Table 1
columns F–H), with and without feedback (columns D–E)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.brains.common import decode_cells
from agents.brains.manager import ManagerBrain
from agents.coordination import load_default_team
from protocol.bodies import Assign, Patch, PatchAck
from tests.brains.harness import Fault, Harness, finished, team_harness

TEAM = load_default_team()
WORLD = {"size_m": 16.0, "obstacles": 0.05, "seed": 2}  # ~110 sim s to explore when healthy
T_M = 10.0


def run(*faults: Fault, until: float = 600.0, **switches: object) -> tuple[Harness, ManagerBrain]:
    h, mgr = team_harness(TEAM, faults=faults, **WORLD, **switches)  # type: ignore[arg-type]
    h.run(until, stop=finished)
    return h, mgr


def detections(h: Harness) -> list[tuple[float, str, str, str]]:
    return [(r.now, r.record.robot, r.record.cause, r.record.detail)
            for r in h.events("failure_detected")]


def explorers_after(h: Harness, robot: str) -> tuple[str, ...]:
    """The tasks ``robot`` was last assigned."""
    got = [b for _, s, to, b in h.mail_log if to == robot and isinstance(b, Assign)]
    return got[-1].tasks


def test_poor_performer_is_detected_ranked_last_and_replaced() -> None:
    h, mgr = run(Fault(0.0, "d3", "degrade", 0.3))
    found = [d for d in detections(h) if d[1] == "d3"]
    assert found and found[0][2] == "PP" and found[0][3] == "explorer"
    assert found[0][0] <= 3 * T_M + 1.0  # within a few T_m
    assert len(found) == 1  # recorded once
    # Ranked last for its task by V · OTES_ind (rule 4), so a spare took its place.
    assert mgr.allocation is not None
    row = [rr.robot for rr in mgr.allocation.ranked("explorer")]
    assert row[-1] == "d3"
    assert "explorer" not in explorers_after(h, "d3")
    joined = {r.record.robot for r in h.events("reallocation")
              if r.record.detail.startswith("joined")}
    assert joined & {"d4", "d5", "d6", "m2"}
    assert finished(h)
    assert h.coverage(mgr.map.states()) > 0.97
    assert mgr.employed_counts()["explorer"] >= 4


def test_poor_performance_that_starts_mid_run_is_detected_within_a_few_intervals() -> None:
    h, _ = run(Fault(30.0, "d1", "degrade", 0.3), tr_feedback=False,
               task_score_feedback=False, until=120.0)
    found = [d for d in detections(h) if d[1] == "d1"]
    assert found and found[0][2] == "PP"
    assert found[0][0] <= 30.0 + 4 * T_M + 1.0


def test_healthy_explorers_stay_above_otes_threshold_and_degraded_falls_below() -> None:
    _h, mgr = run(Fault(0.0, "d3", "degrade", 0.3), tr_feedback=False,
                 task_score_feedback=False, until=200.0)
    otes = mgr.team.monitoring.otes_threshold
    for a in mgr.assessments[:5]:
        for p in a.pairs():
            if p.task != "explorer" or p.otes_status.value != "judged":
                continue
            if p.robot == "d3":
                assert p.otes_ind < otes, (a.interval, p)
            else:
                assert p.otes_ind > otes, (a.interval, p)


def test_dead_sensor_is_a_partial_failure_and_loses_the_explorer_task() -> None:
    h, _mgr = run(Fault(20.0, "d2", "sensor"))
    found = [d for d in detections(h) if d[1] == "d2"]
    assert found[0][2] == "PF" and found[0][3] == "explorer"
    assert found[0][0] <= 20.0 + 2 * T_M + 1.0
    assert h.events("sensor_silent")  # the explorer noticed and held still
    assert "explorer" not in explorers_after(h, "d2")
    assert finished(h)


def test_stalled_drive_is_a_partial_failure() -> None:
    h, _ = run(Fault(20.0, "d3", "drive"))
    found = [d for d in detections(h) if d[1] == "d3"]
    assert found[0][2] == "PF" and found[0][0] <= 20.0 + 2 * T_M + 1.0
    assert "explorer" not in explorers_after(h, "d3")
    assert finished(h)


def test_killed_explorer_complete_failure_spare_employed_map_kept() -> None:
    h, mgr = run(Fault(25.0, "d1", "kill"))
    found = [d for d in detections(h) if d[1] == "d1"]
    assert [d[2] for d in found] == ["CF"]
    assert found[0][0] <= 25.0 + T_M + 1.0
    cf_moves = [r for r in h.events("reallocation") if r.record.robot == "d1"]
    assert len(cf_moves) == 1  # handled once
    assert mgr.employed_counts()["explorer"] >= 4
    assert finished(h)
    # Every cell the manager acknowledged from the killed robot is in the global map.
    acked = {b.seq for _, s, to, b in h.mail_log if s == "gm" and to == "d1"
             and isinstance(b, PatchAck)}
    cells = [decode_cells(b.cells) for _, s, to, b in h.mail_log
             if s == "d1" and to == "gm" and isinstance(b, Patch) and b.seq in acked]
    assert cells
    known = mgr.map.states().reshape(-1) != -1
    assert known[np.concatenate(cells)].all()


def test_switches_off_failures_recorded_but_nothing_reallocated() -> None:
    h, mgr = run(Fault(0.0, "d3", "degrade", 0.3), Fault(20.0, "d2", "sensor"),
                 Fault(25.0, "d1", "kill"), tr_feedback=False, task_score_feedback=False,
                 until=150.0)
    kinds = {(d[1], d[2]) for d in detections(h)}
    assert {("d3", "PP"), ("d2", "PF"), ("d1", "CF")} <= kinds
    assert h.events("reallocation") == []
    epochs = {b.epoch for _, s, _, b in h.mail_log if s == "gm" and isinstance(b, Assign)}
    assert epochs == {1}
    assert mgr.employed_counts() == {"explorer": 3, "planner": 1}
    from protocol.bodies import TaskScores

    assert not any(isinstance(b, TaskScores) for _, _, _, b in h.mail_log)


@pytest.mark.parametrize("fault", ["sensor", "drive"])
def test_partial_failure_tes_below_threshold(fault: str) -> None:
    _h, mgr = run(Fault(20.0, "d2", fault), tr_feedback=False, task_score_feedback=False,
                 until=60.0)
    tes_t = mgr.team.monitoring.tes_threshold
    after = [a.pair("d2", "explorer") for a in mgr.assessments if a.interval >= 4]
    assert after and all(p.tes_ind < tes_t for p in after)


@pytest.mark.parametrize("fault", ["drive", "sensor"])
def test_without_feedback_a_failed_explorers_world_stalls_the_run(fault: str) -> None:
    """A partly failed explorer keeps its local world; the others finish the rest and go
    idle.  (A killed one's world, in this small world, is mostly seen by the others and
    closes; in the Table 1 worlds it stalls too.)
    The planner then says exploration stalled (nobody explores, nothing to give out) and
    the manager ends it — the paper's runs without feedback end too, with less area."""
    from agents.brains.planner import STALL_PERIODS

    def ended(h: Harness) -> bool:
        return bool(h.events("exploration_complete") or h.events("exploration_stalled"))

    h, mgr = team_harness(TEAM, faults=(Fault(20.0, "d2", fault),), tr_feedback=False,
                          task_score_feedback=False, **WORLD)  # type: ignore[arg-type]
    h.run(1500.0, stop=ended)
    assert not h.events("exploration_complete")
    [stall] = h.events("exploration_stalled")
    [planner] = h.events("planner_stalled")
    assert "d2 holds" in planner.record.detail
    assert stall.now >= 20.0 + STALL_PERIODS * T_M
    assert mgr.complete  # the manager stops its feedback loop as for a completed run
    # With feedback the same failure is repaired and the run completes instead.
    h2, _ = run(Fault(20.0, "d2", fault), until=1500.0)
    assert h2.events("exploration_complete") and not h2.events("exploration_stalled")


def test_a_planner_hung_and_resumed_is_readmitted_then_planner_again_and_the_run_ends() -> None:
    """The swap chaos met: the planner hangs (CF), a spare plans, the old one comes back as
    a spare and is ranked planner again near the end — the team still finishes."""
    h, mgr = run(Fault(40.0, "m1", "hang"), Fault(60.0, "m1", "resume"), until=1500.0)
    assert [(r.record.robot, r.record.detail) for r in h.events("readmitted")] == [
        ("m1", "spare")]
    planners = [r.record.robot for r in h.events("reallocation")
                if "assigned planner" in r.record.detail]
    assert planners == ["m2", "m1"]  # m2 stood in, m1 took the task back
    assert finished(h) and h.coverage(mgr.map.states()) > 0.97
