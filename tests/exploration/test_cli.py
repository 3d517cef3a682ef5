"""``fcoord path`` and ``fcoord bench astar``: JSON shape, text output, user errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.cli import main
from tests.exploration.helpers import ARENA_MAP, ARENA_SCEN, needs_arena


@needs_arena
def test_path_json_shape(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["path", "--map", str(ARENA_MAP), "--scen", str(ARENA_SCEN), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"n", "max_abs_error", "ms_per_query_median", "results"} <= set(out)
    assert out["n"] == len(out["results"]) > 100
    assert out["max_abs_error"] <= 1e-4
    assert out["ms_per_query_median"] > 0
    first = out["results"][0]
    assert set(first) == {"line", "length", "optimal"}
    assert isinstance(first["line"], int)


@needs_arena
def test_path_text_and_two_tier(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["path", "--map", str(ARENA_MAP), "--scen", str(ARENA_SCEN), "--two-tier", "7"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "optimal" in text and "|diff|" in text
    assert "two-tier / flat length" in text


def test_path_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n.\n", encoding="ascii")
    scen = tmp_path / "s.scen"
    scen.write_text("version 1\n", encoding="ascii")
    assert main(["path", "--map", str(bad), "--scen", str(scen)]) == 2
    assert "bad.map" in capsys.readouterr().err
    good = tmp_path / "good.map"
    good.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n..\n", encoding="ascii")
    scen.write_text("version 1\n0\tg.map\t2\t2\t0\t0\t5\t5\t1.0\n", encoding="ascii")
    assert main(["path", "--map", str(good), "--scen", str(scen)]) == 2
    assert "outside" in capsys.readouterr().err
    assert main(["path", "--map", str(tmp_path / "missing.map"), "--scen", str(scen)]) == 2


def test_path_reports_no_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = tmp_path / "split.map"
    m.write_text("type octile\nheight 1\nwidth 3\nmap\n.@.\n", encoding="ascii")
    scen = tmp_path / "split.scen"
    scen.write_text("version 1\n0\tsplit.map\t3\t1\t0\t0\t2\t0\t2.0\n", encoding="ascii")
    assert main(["path", "--map", str(m), "--scen", str(scen), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unsolved"] == 1 and out["results"][0]["length"] is None


@needs_arena
def test_bench_astar_json(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("networkx", reason="the bench extra is not installed")
    args = ["bench", "astar", "--map", str(ARENA_MAP), "--queries", "20", "--rounds", "1"]
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("ms_per_query_median", "networkx_ms_per_query_median", "speedup_vs_networkx"):
        assert out[key] > 0
    assert out["n"] == 20
    assert out["max_length_diff"] < 1e-9  # same graph, same optimum
    assert main(["bench", "astar", "--rounds", "0"]) == 2
