"""``fcoord world generate|info`` and ``fcoord bench world``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.cli import main
from tests.worldsim.helpers import ARENA_MAP, needs_arena


def test_generate_then_info_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "w7"
    args = ["world", "generate", "--obstacles", "0.10", "--bog", "0.05", "--seed", "7"]
    assert main([*args, "--out", str(out)]) == 0
    assert "world.yaml" in capsys.readouterr().out
    for name in ("world.yaml", "world.pgm", "world.bog.pgm", "world.png"):
        assert (out / name).exists()
    assert main(["world", "info", str(out / "world.yaml"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["width_m"] == pytest.approx(38.4) and info["cell_size_m"] == 0.1
    assert info["obstacle_pct"] == pytest.approx(10.0, abs=0.5)
    assert info["bog_pct"] == pytest.approx(5.0, abs=0.5)
    assert 0 < info["explorable_area_m2"] <= info["free_area_m2"] <= 38.4**2
    # a directory works too, and the text form names the figures
    assert main(["world", "info", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("obstacles", "bog", "free area", "explorable"):
        assert word in text


def test_generate_small_world(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["world", "generate", "--size", "4.8", "--cell", "0.2", "--seed", "1", "--json"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["rows"], info["cols"], info["cell_size_m"]) == (24, 24, 0.2)


@needs_arena
def test_info_on_a_movingai_map(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["world", "info", str(ARENA_MAP), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["rows"], info["cols"]) == (49, 49)


def test_user_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["world", "info", str(tmp_path / "none.yaml")]) == 2
    assert "no such world file" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: x.pgm\nresolution: -1\n", encoding="utf-8")
    assert main(["world", "info", str(bad)]) == 2
    assert f"{bad}:2:" in capsys.readouterr().err
    assert main(["world", "generate", "--obstacles", "2", "--out", str(tmp_path / "o")]) == 2
    assert "obstacle_density" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x", encoding="utf-8")
    assert main(["world", "generate", "--out", str(f)]) == 2


def test_bench_world_quick(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "world", "--json", "--quick"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rays_per_s"] > 0 and out["physics_sim_s_per_wall_s"] > 0
    assert out["physics_only_sim_s_per_wall_s"] > 0
    assert 0 < out["machine_python_loop_s"] < 60


@pytest.mark.parametrize(
    "args",
    [
        ["bench", "team", "--timeout", "-5"],
        ["bench", "team", "--timeout", "nan"],
        ["run", "--timeout", "nan"],
        ["run", "--timeout", "0"],
    ],
)
def test_a_timeout_that_is_not_positive_is_refused_before_anything_starts(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(args) == 2
    assert "--timeout must be > 0 sim seconds" in capsys.readouterr().err


def test_bench_team_reads_the_steppers_summaries(tmp_path: Path) -> None:
    from deploy.cmd_run import _agent_walls
    from protocol.runtime.stepping import STEP_SUMMARY

    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "d1.log").write_text(
        "2026-12-15 INFO fcoord.stepping: " + STEP_SUMMARY % ("d1", 278, 1.3654, 2.6221, 0.01, 3)
        + "\nother line\n",
        encoding="utf-8",
    )
    assert _agent_walls(logs) == {"d1": (278, 1.365, 2.622, 0.01, 3)}
    assert _agent_walls(tmp_path / "none") == {}
