"""Running an experiment with an injected fake runner: outputs, resume, crashes, the CLI."""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.experiments.compare import (
    CLAIMS,
    Claim,
    holm_verdict,
    pairs,
    sign_verdict,
    size_verdict,
)
from deploy.experiments.configs import WorldSettings, baseline_configs
from deploy.experiments.execute import ForkRunner, SubprocessRunner, execute
from deploy.experiments.experiment import ExperimentError, run_experiment
from deploy.experiments.plan import Plan, baselines_plan, table1_plan
from deploy.experiments.stats import PairedEstimate, holm, paired_bootstrap
from deploy.scenario import load_scenario

from .fakes import FakeRunner

SMALL = WorldSettings(world_size_m=8.0, timeout_scale=0.02)


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def _plan(seeds: list[int] | None = None, rows: list[int] | None = None) -> Plan:
    return table1_plan(seeds or [1, 2, 3], rows=rows, settings=SMALL)


def test_outputs_from_fake_results(tmp_path: Path) -> None:
    plan = _plan()
    runner = FakeRunner()
    outcome = run_experiment(plan, tmp_path, runner, jobs=3, progress=None)
    # 20 rows × 2 densities × 3 seeds, and rows 3, 4, 9, 10 again with relative TS
    assert len(runner.calls) == 120 + 24 and outcome.failed == 0
    for name in ("runs.csv", "summary.json", "fig3_time.png", "fig3_area.png",
                 "fig4_workers.png", "paper_comparison.md"):  # fmt: skip
        p = tmp_path / name
        assert p.is_file() and p.stat().st_size > 0, name
    assert (tmp_path / "fig3_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = _csv(tmp_path / "runs.csv")
    assert len(rows) == 144
    r0 = rows[0]
    assert (r0["run_id"], r0["config"], r0["density"], r0["seed"], r0["status"]) == (
        "c01-d05-s1", "1", "0.05", "1", "ok",
    )  # fmt: skip
    for col in ("exploration_time_s", "explored_area_m2", "workers_employed.explorer",
                "timing.sim_seconds_per_wall_second", "lower_bound_s", "failures_detected",
                "failures_detected.count", "policy", "timed_out"):  # fmt: skip
        assert col in r0, col
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["wall_time_s"] >= 0 and summary["runs"]["ok"] == 144
    assert len(summary["groups"]) == 48
    g = next(g for g in summary["groups"] if g["config"] == "7" and g["density"] == 0.05)
    assert g["n"] == 3
    # fake: 350 × 0.8 × (1 + 0.05) × (1.01, 1.02, 1.03) → mean 294 × 1.02
    assert g["time_s"]["mean"] == pytest.approx(350 * 0.8 * 1.05 * 1.02, rel=1e-6)
    lo, hi = g["time_s"]["ci95"]
    assert lo < g["time_s"]["mean"] < hi
    md = (tmp_path / "paper_comparison.md").read_text()
    for c in CLAIMS:
        assert f"| {c.number} | {c.statement} |" in md
    # the fake saves exactly 20 % with TR: line 1 agrees in direction, −20.0 % measured
    line1 = next(ln for ln in md.splitlines() if ln.startswith("| 1 |"))
    assert "-20.0 % [-20.0 %, -20.0 %]" in line1 and "**agree**" in line1
    line4 = next(ln for ln in md.splitlines() if ln.startswith("| 4 |"))
    assert "**disagree**" in line4  # the fake adds 10 % area with TR: not "no change"
    line8 = next(ln for ln in md.splitlines() if ln.startswith("| 8 |"))
    assert "ratio 0.35" in line8 and "**agree**" in line8
    assert "| 2 | ground-truth area |" in md and "| 9 | TS relative to the team mean |" in md
    claims = json.loads((tmp_path / "claims.json").read_text())
    main = [c for c in claims if not c.get("second_measure")]
    assert [c["id"] for c in main] == [c.number for c in CLAIMS]
    second = [(c["id"], c["metric"], c["configs_a"]) for c in claims if c.get("second_measure")]
    assert second == [(2, "seen_area_m2", [1, 2]), (4, "seen_area_m2", [7, 8]),
                      (7, "seen_area_m2", [13, 14, 17, 18]), (10, "seen_area_m2", [3, 4]),
                      (9, "time_s", ["3r", "4r"]), (10, "area_m2", ["3r", "4r"]),
                      (11, "time_s", ["9r", "10r"])]  # fmt: skip
    # the fake's team map is 0.95 of its ground truth: the same +10 % with TR either way
    c2 = next(c for c in claims if c["id"] == 2 and c.get("second_measure"))
    assert c2["ours"] == pytest.approx(0.1) and c2["pairs"] == 12
    c1 = claims[0]
    assert c1["paper_value"] == -0.195 and c1["ours"] == pytest.approx(-0.2)
    assert c1["sign_verdict"] == "agree" and c1["pairs"] == 12  # 2 configs × 2 × 3 seeds
    assert c1["size_verdict"] == "disagree"  # a zero-width CI at −20 %: −19.5 % is outside
    assert c1["ci_low"] <= c1["ours"] <= c1["ci_high"]
    assert {"holm_sign_verdict", "p_holm", "timeouts_a", "timeouts_b", "statement"} <= set(c1)
    assert claims[8]["size_verdict"] is None  # claim 9: the paper gives only a direction
    doc = json.loads((tmp_path / "experiment.json").read_text())
    assert doc["commit"] == "unknown" or len(doc["commit"].split("+")[0]) == 40


def test_crashing_run_recorded_failed_others_go_on(tmp_path: Path) -> None:
    plan = _plan(seeds=[1, 2], rows=[1, 5])
    runner = FakeRunner(crash={("table1-c05-d10", 2)})
    outcome = run_experiment(plan, tmp_path, runner, jobs=2, progress=None)
    assert len(runner.calls) == 8
    assert outcome.failed == 1
    bad = next(r for r in outcome.records if r.status == "failed")
    assert bad.spec.run_id == "c05-d10-s2"
    assert "the world process died" in bad.error
    assert (tmp_path / bad.log).is_file()
    rows = {r["run_id"]: r for r in _csv(tmp_path / "runs.csv")}
    assert rows["c05-d10-s2"]["status"] == "failed"
    assert rows["c05-d10-s2"]["log"] == "runs/c05-d10-s2/fcoord-run.log"
    assert rows["c05-d10-s2"]["exploration_time_s"] == ""
    assert sum(r["status"] == "ok" for r in rows.values()) == 7
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["runs"]["failed"] == 1
    assert summary["failed_runs"][0]["run_id"] == "c05-d10-s2"
    g = next(g for g in summary["groups"] if g["config"] == "5" and g["density"] == 0.10)
    assert (g["runs"], g["n"], g["failed"]) == (2, 1, 1)
    # the failed run drops only its own pair
    xa, xb = pairs(outcome.records, [1], [5], "time_s")
    assert len(xa) == len(xb) == 3


def test_resume_skips_finished_runs(tmp_path: Path) -> None:
    plan = _plan(seeds=[1, 2], rows=[1, 5])
    first = FakeRunner(crash={("table1-c01-d05", 1)})
    run_experiment(plan, tmp_path, first, progress=None)
    assert len(first.calls) == 8
    with pytest.raises(ExperimentError, match="--resume"):
        run_experiment(plan, tmp_path, FakeRunner(), progress=None)
    second = FakeRunner()
    stream = io.StringIO()
    outcome = run_experiment(plan, tmp_path, second, resume=True, progress=stream)
    assert second.calls == [("table1-c01-d05", 1)]  # only the crashed one again
    assert outcome.failed == 0
    assert sum(r.resumed for r in outcome.records) == 7
    assert "8/8" in stream.getvalue() and "resumed 7" in stream.getvalue()
    assert not (tmp_path / "runs" / "c01-d05-s1" / "error.txt").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert len(summary["sessions"]) == 2 and summary["sessions"][1]["ran"] == 1
    # each session says how fast the machine ran a fixed piece of Python that day
    assert all(0 < x["machine_python_loop_s"] < 60 and 0 < x["machine_python_loop_end_s"] < 60
               for x in summary["sessions"])
    assert summary["wall_time_s"] == pytest.approx(
        sum(x["wall_time_s"] for x in summary["sessions"]), abs=1e-3
    )


def test_resume_refuses_runs_of_another_scenario(tmp_path: Path) -> None:
    run_experiment(_plan(seeds=[1], rows=[1]), tmp_path, FakeRunner(), progress=None)
    other = table1_plan([1], rows=[1], settings=WorldSettings(world_size_m=9.6))
    with pytest.raises(ExperimentError, match="different scenario"):
        run_experiment(other, tmp_path, FakeRunner(), resume=True, progress=None)


def test_run_directory_holds_the_scenario(tmp_path: Path) -> None:
    plan = _plan(seeds=[4], rows=[13])
    run_experiment(plan, tmp_path, FakeRunner(), progress=None)
    sc = load_scenario(tmp_path / "runs" / "c13-d05-s4" / "input.toml")
    assert sc == plan.runs[0].scenario


def test_baselines_outputs(tmp_path: Path) -> None:
    plan = baselines_plan(baseline_configs(), [1, 2], settings=SMALL)
    outcome = run_experiment(plan, tmp_path, FakeRunner(), jobs=2, progress=None)
    assert len(outcome.records) == 3 * 4 * 2 * 2
    for name in ("runs.csv", "summary.json", "fig_time.png", "fig_area.png",
                 "fig_workers.png", "comparison.md"):  # fmt: skip
        assert (tmp_path / name).is_file(), name
    md = (tmp_path / "comparison.md").read_text()
    assert "| PF | frontier-nearest | 4 |" in md
    assert "no significant difference" in md  # the fake ignores the policy


def _est(lo: float, hi: float, n: int = 10) -> PairedEstimate:
    return PairedEstimate(n, 1.0, 1.0, (lo + hi) / 2, lo, hi, 0.0, 0.0, 0.0)


def test_sign_and_size_verdicts_are_judged_apart() -> None:
    less = Claim(0, "", (1,), (2,), "time_s", "direction", -0.195)
    assert sign_verdict(less, _est(-0.3, -0.1))[0] == "agree"
    assert size_verdict(less, _est(-0.3, -0.1))[0] == "agree"  # −19.5 % inside
    # the right sign, 2.5–5 × the paper's size: sign agrees, size does not
    assert sign_verdict(less, _est(-0.99, -0.5))[0] == "agree"
    assert size_verdict(less, _est(-0.99, -0.5)) == ("disagree",
                                                     "the paper's -19.5 % lies above our CI")
    assert sign_verdict(less, _est(0.05, 0.2))[0] == "disagree"
    assert sign_verdict(less, _est(-0.2, 0.05))[0] == "inconclusive"
    assert sign_verdict(less, _est(-0.3, -0.1, n=1))[0] == "inconclusive"
    more = Claim(0, "", (1,), (2,), "area_m2", "direction", None, +1)
    assert sign_verdict(more, _est(0.01, 0.2))[0] == "agree"
    assert size_verdict(more, _est(0.01, 0.2))[0] is None  # the paper gives no size
    same = Claim(0, "", (1,), (2,), "area_m2", "no_change")
    assert sign_verdict(same, _est(-0.05, 0.04))[0] == "agree"
    assert sign_verdict(same, _est(0.05, 0.1))[0] == "disagree"
    ratio = Claim(0, "", (1,), (2,), "time_s", "ratio", 0.35)
    assert size_verdict(ratio, _est(-0.7, -0.6))[0] == "agree"
    assert size_verdict(ratio, _est(-0.5, -0.4))[0] == "disagree"
    assert sign_verdict(ratio, _est(-0.5, -0.4))[0] == "agree"  # faster, as the paper says


def test_holm_adjusts_step_down_and_decides_the_family_verdict() -> None:
    # hand-worked: sorted 0.01, 0.02, 0.04 → 3·0.01, max(0.03, 2·0.02), max(0.04, 1·0.04)
    adj = holm([0.04, 0.01, None, 0.02])
    assert adj[1] == pytest.approx(0.03) and adj[3] == pytest.approx(0.04)
    assert adj[0] == pytest.approx(0.04) and adj[2] is None
    less = Claim(0, "", (1,), (2,), "time_s", "direction", -0.195)
    assert holm_verdict(less, _est(-0.3, -0.1), 0.01) == "agree"
    assert holm_verdict(less, _est(-0.3, -0.1), 0.2) == "inconclusive"
    assert holm_verdict(less, _est(0.1, 0.3), 0.01) == "disagree"


def test_bootstrap_p_value_of_zero() -> None:
    assert paired_bootstrap([2.0] * 8, [1.0] * 8, n_boot=500).p_zero == 0.0
    p = paired_bootstrap([1.0, 1.2, 0.9, 1.1], [1.05, 1.0, 1.0, 1.1], n_boot=2000).p_zero
    assert p is not None and 0.2 < p <= 1.0


def test_execute_rejects_bad_jobs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="jobs"):
        execute([], tmp_path, FakeRunner(), jobs=0)


# --- the real subprocess machinery, with a stand-in for `fcoord run` -------------------------
class _ScriptRunner(SubprocessRunner):
    """Runs a tiny Python script in place of `fcoord run` (same process handling)."""

    def __init__(self, script: str, wall_limit_s: float = 30.0) -> None:
        super().__init__("processes", wall_limit_s)
        self.script = script

    def command(self, toml: Path, seed: int, out_dir: Path) -> list[str]:
        return [sys.executable, "-c", self.script, str(toml), str(seed), str(out_dir)]


WRITE_RESULTS = (
    "import json, sys, pathlib; out = pathlib.Path(sys.argv[3]);"
    "(out / 'results.json').write_text(json.dumps({'exploration_time_s': 1.0, 'seed': "
    "int(sys.argv[2])}))"
)


def test_subprocess_runner_reads_results_and_records_exit_codes(tmp_path: Path) -> None:
    plan = _plan(seeds=[1], rows=[1])
    ok = execute(plan.runs, tmp_path / "a", _ScriptRunner(WRITE_RESULTS))
    assert [r.status for r in ok] == ["ok", "ok"]
    assert ok[0].results == {"exploration_time_s": 1.0, "seed": 1}
    crash = "import sys; print('Traceback: kaboom', file=sys.stderr); sys.exit(3)"
    bad = execute(plan.runs, tmp_path / "b", _ScriptRunner(crash), jobs=2)
    assert [r.status for r in bad] == ["failed", "failed"]
    assert "exited with code 3" in bad[0].error and "kaboom" in bad[0].error
    assert "kaboom" in (tmp_path / "b" / bad[0].log).read_text()
    silent = execute(plan.runs[:1], tmp_path / "c", _ScriptRunner("pass"))
    assert "wrote no results.json" in silent[0].error


def test_subprocess_runner_kills_a_stuck_run(tmp_path: Path) -> None:
    plan = _plan(seeds=[1], rows=[1])
    recs = execute(plan.runs[:1], tmp_path, _ScriptRunner("import time; time.sleep(60)", 0.5))
    assert recs[0].status == "failed" and "killed" in recs[0].error
    assert recs[0].wall_s < 10


# --- runs forked from a server that has imported the run's code -----------------------------
def fake_cli(argv: list[str]) -> int:
    """Stands in for ``deploy.cli.main`` in forked runs (``ForkRunner(entry=...)``)."""
    import json as _json
    import subprocess as _sp
    import time as _time

    out = Path(argv[argv.index("--out") + 1])
    seed = int(argv[argv.index("--seed") + 1])
    print(f"forked run of {argv[0]} seed {seed}", flush=True)
    if seed == 2:  # crash
        raise RuntimeError("kaboom")
    if seed == 3:  # hang, with a "robot" of its own that must die with it
        child = _sp.Popen(["sleep", "60"])
        (out / "robot.pid").write_text(str(child.pid))
        _time.sleep(60)
    (out / "results.json").write_text(_json.dumps({"exploration_time_s": 1.0, "seed": seed}))
    return 0


def test_fork_runner_runs_records_crashes_and_kills_a_stuck_run_with_its_robots(
    tmp_path: Path,
) -> None:
    plan = _plan(seeds=[1, 2, 3], rows=[1])
    runner = ForkRunner("tasks", wall_limit_s=3.0,
                        entry="tests.experiments.test_experiment:fake_cli")  # fmt: skip
    recs = {r.spec.seed: r for r in execute(plan.runs[:3], tmp_path, runner, jobs=3)}
    assert recs[1].status == "ok" and recs[1].results == {"exploration_time_s": 1.0, "seed": 1}
    assert "forked run of run seed 1" in (tmp_path / recs[1].log).read_text()
    assert recs[2].status == "failed" and "exited with code 1" in recs[2].error
    assert "kaboom" in (tmp_path / recs[2].log).read_text()
    assert recs[3].status == "failed" and "killed" in recs[3].error
    robot = int((tmp_path / "runs" / recs[3].spec.run_id / "robot.pid").read_text())
    assert _dead(robot)  # killed with its run's process group


def _dead(pid: int, within_s: float = 5.0) -> bool:
    """Gone, or a zombie waiting for its new parent to reap it."""
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state == "Z":
            return True
        time.sleep(0.05)
    return False


# --- the command line ------------------------------------------------------------------------
def test_cli_table1_with_a_fake_runner(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import deploy.cmd_experiment as cmd

    fake = FakeRunner()
    monkeypatch.setattr(cmd, "ForkRunner", lambda **_kw: fake)
    out = tmp_path / "exp"
    argv = ["experiment", "table1", "--seeds", "2", "--jobs", "2", "--out", str(out),
            "--configs", "1,5,7-8", "--world-size", "8", "--timeout-scale", "0.02"]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "wall time" in captured.out and "16 of 16 runs ok" in captured.out
    assert "16/16" not in captured.err  # no bar off a terminal (tests/test_watch.py)
    assert len(fake.calls) == 16
    sc = load_scenario(out / "runs" / "c07-d10-s2" / "input.toml")
    assert sc.world.size_m == 8.0 and sc.run.timeout_s == pytest.approx(300.0)
    assert main(argv) == 2  # not again into the same directory without --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert len(fake.calls) == 16


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--configs", "0,3"], "1..20"),
        (["--seeds", "0"], "--seeds"),
        (["--jobs", "0"], "--jobs"),
        (["--timeout-scale", "0"], "--timeout-scale"),
        (["--densities", "0.95"], "density"),
    ],
)
def test_cli_user_errors_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    argv = ["experiment", "table1", "--out", str(tmp_path / "x"), *extra]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_cli_baselines_rejects_unknown_policy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["experiment", "baselines", "--out", str(tmp_path), "--policies", "paper,greedy"]
    assert main(argv) == 2
    assert "greedy" in capsys.readouterr().err


def test_comparison_uses_the_pairs_present_in_a_subset(tmp_path: Path) -> None:
    plan = _plan(seeds=[1, 2], rows=[1, 5, 7])
    run_experiment(plan, tmp_path, FakeRunner(), progress=None)
    md = (tmp_path / "paper_comparison.md").read_text()
    line1 = next(ln for ln in md.splitlines() if ln.startswith("| 1 |"))
    assert "| 4 |" in line1 and "only configurations 1, 5 were run" in line1
    line3 = next(ln for ln in md.splitlines() if ln.startswith("| 3 |"))
    assert "not run" in line3 and "**inconclusive**" in line3
