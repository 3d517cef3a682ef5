"""The sensitivity experiment: one parameter moved at a time, on the same worlds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.experiments.configs import WorldSettings
from deploy.experiments.experiment import run_experiment
from deploy.experiments.sensitivity import (
    SETTINGS,
    Setting,
    sensitivity_plan,
    varied_scenario,
)

from .fakes import FakeRunner

SMALL = WorldSettings(world_size_m=8.0, timeout_scale=0.02)


def test_each_setting_moves_one_parameter_and_keeps_the_world() -> None:
    base = varied_scenario(13, 0.05, 2, Setting("default"), SMALL)
    tm = varied_scenario(13, 0.05, 2, Setting("T_m", 5.0), SMALL)
    otes = varied_scenario(13, 0.05, 2, Setting("OTES_T", 0.5), SMALL)
    early = varied_scenario(13, 0.05, 2, Setting("window", (0.05, 0.15)), SMALL)
    assert (base.feedback.period_s, tm.feedback.period_s) == (10.0, 5.0)
    assert base.feedback.otes_threshold is None and otes.feedback.otes_threshold == 0.5
    assert tm.world == base.world and otes.random_failures == base.random_failures
    assert early.random_failures.window_s[1] < base.random_failures.window_s[1]
    assert early.feedback == base.feedback
    with pytest.raises(ValueError, match="unknown setting"):
        varied_scenario(13, 0.05, 2, Setting("speed", 2.0), SMALL)


def test_plan_and_report_from_fake_results(tmp_path: Path) -> None:
    plan = sensitivity_plan([1, 2], settings=SMALL, chosen=SETTINGS[:3])
    assert len(plan.runs) == 3 * 6 * 2  # settings × rows 7, 11, 13, 15, 17, 19 × seeds
    assert plan.runs[0].run_id == "default-c07-d05-s1"
    assert len({r.run_id for r in plan.runs}) == len(plan.runs)
    outcome = run_experiment(plan, tmp_path, FakeRunner(), jobs=2, progress=None)
    assert outcome.failed == 0
    rows = json.loads((tmp_path / "sensitivity.json").read_text())
    assert {(r["setting"], r["claim"]) for r in rows} == {
        (s.key, c) for s in SETTINGS[:3] for c in (3, 5, 6)}
    # the fake saves exactly 20 % of the time with TR feedback, whatever the setting
    assert all(r["ours"] == pytest.approx(-0.2) and r["pairs"] == 2 for r in rows)
    md = (tmp_path / "sensitivity.md").read_text()
    assert "| T_m = 5 s | -20.0 % [-20.0, -20.0] (2) |" in md
