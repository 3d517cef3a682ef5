"""One real experiment: `fcoord experiment table1` on a tiny world through real `fcoord run`
subprocesses (robots as tasks over real Zenoh).  Checks the plumbing, not the numbers."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from deploy.cli import main


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_tiny_real_table1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exp"
    argv = ["experiment", "table1", "--seeds", "1", "--jobs", "2", "--out", str(out),
            "--configs", "13,15", "--densities", "0.05", "--world-size", "6.4",
            "--timeout-scale", "0.004", "--hosting", "tasks", "--no-progress"]  # fmt: skip
    code = main(argv)
    printed = capsys.readouterr().out
    assert code == 0, printed
    with (out / "runs.csv").open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    a, b = (json.loads((out / "runs" / r["run_id"] / "results.json").read_text()) for r in rows)
    assert a["tr_feedback"] is True and b["tr_feedback"] is False
    # paired: the same partial failure (victim, time, mode) in both configurations
    strip = [{k: f[k] for k in ("robot", "kind", "sim_time_s")} for f in a["failures_injected"]]
    assert strip and strip == [
        {k: f[k] for k in ("robot", "kind", "sim_time_s")} for f in b["failures_injected"]
    ]
    for name in ("summary.json", "fig3_time.png", "fig3_area.png", "fig4_workers.png",
                 "paper_comparison.md"):  # fmt: skip
        assert (out / name).is_file(), name
