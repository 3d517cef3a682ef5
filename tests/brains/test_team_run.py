"""The brains together in the in-test world (tests/brains/harness.py): a 1-planner,
3-explorer team (plus spares) of the default team file explores small generated worlds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.coordination import load_default_team
from agents.coordination.monitoring import Verdict
from tests.brains.harness import finished, team_harness

TEAM = load_default_team()


@pytest.fixture(scope="module")
def healthy() -> tuple[object, object]:
    h, mgr = team_harness(TEAM, size_m=8.0, obstacles=0.05, seed=1)
    h.run(600.0, stop=finished)
    return h, mgr


def test_explores_to_completion(healthy: tuple[object, object]) -> None:
    h, mgr = healthy
    assert finished(h), f"not finished after {h.now} sim s"
    assert h.now < 300.0
    # The manager's global map covers (nearly) all of the explorable area.
    assert h.coverage(mgr.map.states()) > 0.97
    # ... and what it holds is true (the scanner is exact): free is free, occupied occupied.
    states = mgr.map.states()
    assert not np.any((states == 0) & h.world.occupied)
    assert not np.any((states == 100) & ~h.world.occupied)


def test_devolution_and_records(healthy: tuple[object, object]) -> None:
    h, mgr = healthy
    devolved = h.events("devolved")
    assert len(devolved) == 1
    assert json.loads(devolved[0].record.detail) == {"planner": ["m1"],
                                                     "explorer": ["d1", "d3", "d2"]}
    assert len(h.events("exploration_complete")) == 1
    assert mgr.complete
    assert mgr.workers_employed["planner"] == {"m1"}
    assert {"d1", "d2", "d3"} <= mgr.workers_employed["explorer"]


def test_healthy_team_has_no_failures(healthy: tuple[object, object]) -> None:
    h, mgr = healthy
    assert h.events("failure_detected") == []
    for a in mgr.assessments:
        for p in a.pairs():
            assert p.verdict in (Verdict.OK, Verdict.NOT_JUDGED), p
            if p.task == "explorer" and p.otes_status.value == "judged":
                assert p.otes_ind >= 0.6, p


def test_every_patch_is_acknowledged(healthy: tuple[object, object]) -> None:
    from protocol.bodies import Patch, PatchAck

    h, _ = healthy
    sent = {(s, b.seq) for _, s, to, b in h.mail_log if isinstance(b, Patch) and to == "gm"}
    acked = {(to, b.seq) for _, s, to, b in h.mail_log if isinstance(b, PatchAck)}
    late = sent - acked
    # Patches sent in the very last superstep may still be in flight.
    assert len(late) <= 3


def test_same_inputs_same_outputs() -> None:
    def run() -> tuple[list[tuple[float, str, str, str, str]], bytes, float]:
        h, mgr = team_harness(TEAM, size_m=8.0, obstacles=0.05, seed=2)
        h.run(400.0, stop=finished)
        recs = [(r.now, r.record.event, r.record.robot, r.record.cause, r.record.detail)
                for r in h.records]
        return recs, mgr.map.states().tobytes(), h.now

    assert run() == run()


def test_the_explorers_early_stopping_fill_answers_as_the_whole_fill(
        monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """At every coverage decision of a team run, and at thresholds around the answer, the
    fill that stops once it has found enough (``_available_over``) says what comparing the
    whole fill's area (``available_m2``) says."""
    from agents.brains.explorer import ExplorerBrain

    real = ExplorerBrain._available_over
    asked: list[tuple[float, float]] = []

    def checked(self: ExplorerBrain, limit_m2: float) -> bool:
        got = real(self, limit_m2)
        area = self.available_m2()
        assert got == (area > limit_m2), (limit_m2, area)
        a = self.task.cell_size**2
        for near in (area, area - a, area + a, area / 2, 0.0, -1.0):
            assert real(self, near) == (area > near), (near, area)
        asked.append((limit_m2, area))
        return got

    monkeypatch.setattr(ExplorerBrain, "_available_over", checked)
    h, _ = team_harness(TEAM, size_m=8.0, obstacles=0.05, seed=2)
    h.run(600.0, stop=finished)
    assert finished(h)
    assert len(asked) > 20  # the decisions were many, and some found too little
    assert any(area <= limit for limit, area in asked) and any(area > limit
                                                                for limit, area in asked)
