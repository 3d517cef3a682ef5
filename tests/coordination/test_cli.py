"""``fcoord allocate`` and ``fcoord bench allocation``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.coordination.team import default_team_path
from deploy.cli import main


def test_allocate_json_shape(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["allocate", str(default_team_path()), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"capable", "task_order", "assignment", "utilisation",
                        "unassigned_robots"}
    assert out["task_order"] == ["planner", "explorer"]
    assert out["capable"]["planner"][0] == {"robot": "m1", "value": pytest.approx(6.15)}
    assert [e["robot"] for e in out["capable"]["explorer"]][:3] == ["d1", "d3", "d2"]
    assert out["assignment"] == {"planner": ["m1"], "explorer": ["d1", "d3", "d2"]}
    assert set(out["utilisation"]["m1"]["planner"]) == {"plan", "comm", "sense", "act"}
    assert out["unassigned_robots"] == ["d4", "d5", "d6", "m2"]


def test_allocate_default_team_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["allocate"]) == 0
    out = capsys.readouterr().out
    assert "planner: m1 6.150, m2 4.733" in out
    assert "Task order: planner, explorer" in out
    assert "Unassigned robots: d4, d5, d6, m2" in out


def test_allocate_bad_team_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "team.toml"
    bad.write_text('[[robots]]\nname = "a"\ntier = "boss"\n', encoding="utf-8")
    assert main(["allocate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: robots[0].tier:" in err


def test_bench_allocation_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "allocation", "--robots", "40", "--tasks", "4", "--repeat", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("devolve_ms_median", "reallocate_ms_median", "monitor_ms_median"):
        assert isinstance(out[key], float) and out[key] >= 0
    assert main(["bench", "allocation", "--repeat", "0"]) == 2
