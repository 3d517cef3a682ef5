"""The team survives its manager: real processes over Zenoh, real signals, and one checker
(deploy.history) reading what every robot recorded — nothing acknowledged lost, no two
managers accepted in one epoch."""

from __future__ import annotations

import asyncio
import csv
import json
from pathlib import Path
from typing import Any

import pytest

from deploy.cmd_failover import bench_team
from deploy.driver import RunOptions, run_sync
from deploy.scenario import parse_scenario
from tests.integration.conftest import SMALL_TEAM, cli, small_scenario

pytestmark = pytest.mark.integration


def failure(kind: str, robot: str, at: float) -> str:
    return f'[[failures]]\nkind = "{kind}"\nrobot = "{robot}"\nat_s = {at}\n'


def run(tmp_path: Path, text: str, hosting: str = "processes", name: str = "",
        drop: float = 0.0) -> tuple[dict[str, Any], Path]:  # fmt: skip
    out = tmp_path / f"run-{hosting}{name}"
    scenario = parse_scenario(text, source="test")
    opts = RunOptions(scenario=scenario, out=out, seed=3, hosting=hosting, base_dir=tmp_path,
                      draw_map=False, drop_mail=drop)  # fmt: skip
    return run_sync(opts), out


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines() if x.strip()]


def outside_timing(r: dict[str, Any]) -> dict[str, Any]:
    r = dict(r)
    r.pop("timing")
    r["failures_injected"] = [
        {k: v for k, v in f.items() if k != "detect_ms"} for f in r["failures_injected"]
    ]
    return r


def three_grandmothers(tmp_path: Path) -> Path:
    """The default team with a third grandmother, so two manager failures can be survived."""
    path = tmp_path / "three_gm.toml"
    path.write_text(bench_team(3), encoding="utf-8")
    return path


def test_killed_manager_is_taken_over_and_nothing_acknowledged_is_lost(tmp_path: Path) -> None:
    text = small_scenario(failure("complete_failure", "gm", 40), timeout=600)
    a, out = run(tmp_path, text, "processes")
    b, _ = run(tmp_path, text, "tasks")
    assert a["outcome"] == "complete" and not a["timed_out"]
    assert a["takeovers"] == [{"epoch": 2, "manager": "gm2", "from": "gm", "sim_time_s": 40.0}]
    h = a["history"]
    assert h["acked_cells"] > 0 and h["acked_cells_lost"] == 0
    assert h["split_brain"] == 0 and h["epochs"] == {"1": ["gm"], "2": ["gm2"]}
    ev = events(out)
    assert [e["event"] for e in ev if e["event"] in ("manager_failed", "takeover")] == [
        "manager_failed", "takeover"
    ]
    assert any(e["event"] == "exploration_complete" and e["term"] == 2 for e in ev)
    # the same run, whichever way the robots are hosted
    assert outside_timing(a) == outside_timing(b)


def test_hung_manager_is_taken_over_and_steps_down_when_resumed(tmp_path: Path) -> None:
    text = small_scenario(
        failure("hang", "gm", 20) + failure("resume", "gm", 35), timeout=600
    )
    r, out = run(tmp_path, text, "processes")
    assert r["outcome"] == "complete"
    assert [t["manager"] for t in r["takeovers"]] == ["gm2"]
    ev = events(out)
    down = [e for e in ev if e["event"] == "step_down"]
    assert len(down) == 1 and down[0]["robot"] == "gm" and down[0]["term"] == 1
    assert json.loads(down[0]["detail"])["newer"] == 2
    # no command of the old manager was accepted once epoch 2 existed, and nobody else's
    # in either epoch
    assert r["history"]["split_brain"] == 0
    assert r["history"]["epochs"] == {"1": ["gm"], "2": ["gm2"]}
    assert r["history"]["acked_cells_lost"] == 0
    # the world ignored the stale manager: every event after the takeover is epoch 2's
    t = next(e["wall_time"] for e in ev if e["event"] == "takeover")
    assert all(e["term"] == 2 for e in ev if e["wall_time"] > t and e["event"] != "step_down")


def test_a_manager_hung_to_the_end_leaves_its_successors_final_map_alone(
    tmp_path: Path,
) -> None:
    """gm is SIGSTOPped and never resumed: the launcher resumes it only to stop it, and it
    still believes itself epoch 1's active manager.  Its final map is older than gm2's;
    written over it, every cell acknowledged since the takeover read as lost."""
    text = small_scenario(failure("hang", "gm", 20), timeout=600)
    r, out = run(tmp_path, text, "processes")
    assert r["outcome"] == "complete"
    assert [t["manager"] for t in r["takeovers"]] == ["gm2"]
    h = r["history"]
    assert h["acked_cells"] > 0 and h["acked_cells_lost"] == 0, h
    # gm, resumed to be stopped, writes before gm2 (then gm2 writes over it) or after (then
    # it finds epoch 2's files and leaves them, and says so in its log): epoch 2's stay.
    assert json.loads((out / "final.json").read_text()) == {"manager": "gm2", "term": 2}


def test_a_standby_deaf_when_the_manager_died_takes_over_without_its_log_and_resyncs(
    tmp_path: Path,
) -> None:
    """The loss chaos found: gm2 stopped (SIGSTOP), gm acknowledged patches without it,
    then gm died and gm2 came back.  gm2 must not take over with its old replica as if it
    were whole; it takes over as a candidate, every worker sends its map again, and
    nothing gm acknowledged is lost."""
    text = small_scenario(
        failure("hang", "gm2", 20) + failure("complete_failure", "gm", 40)
        + failure("resume", "gm2", 40),
        timeout=900,
    )
    r, out = run(tmp_path, text, "processes")
    assert r["outcome"] == "complete", r
    assert [(t["manager"], t["from"]) for t in r["takeovers"]] == [("gm2", "gm")]
    ev = events(out)
    [takeover] = [e for e in ev if e["event"] == "takeover"]
    assert json.loads(takeover["detail"])["complete"] is False
    h = r["history"]
    assert h["acked_cells"] > 0 and h["acked_cells_lost"] == 0, h
    assert h["split_brain"] == 0 and h["epochs"] == {"1": ["gm"], "2": ["gm2"]}


def test_a_new_standby_is_appointed_after_the_first_dies(tmp_path: Path) -> None:
    team = three_grandmothers(tmp_path)
    text = small_scenario(
        failure("complete_failure", "gm2", 30) + failure("complete_failure", "gm", 50),
        timeout=600,
    ).replace("[team]\n", f'[team]\nfile = "{team.name}"\n')
    r, out = run(tmp_path, text, "tasks")
    assert r["outcome"] == "complete"
    assert [(t["manager"], t["from"]) for t in r["takeovers"]] == [("gm3", "gm")]
    assert any(e["event"] == "complete_failure" and e["robot"] == "gm2" for e in events(out))
    assert r["history"]["acked_cells_lost"] == 0 and r["history"]["split_brain"] == 0
    log = (out / "logs" / "agents.log").read_text()
    assert "gm3 appointed standby" in log


def test_the_driver_knows_the_manager_when_its_own_link_is_slow_to_open(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first manager says so once, when the base station hands over; the driver's link
    opens before the base starts, so it hears that even when opening takes a second (with
    the base started first, it missed it, and waited in vain for the killed manager to
    report its own failure: 'the manager never saw gm fail')."""
    from deploy.operator import Operator

    opened = Operator.open

    async def slow_open(self: Operator) -> None:
        await asyncio.sleep(1.0)
        await opened(self)

    monkeypatch.setattr(Operator, "open", slow_open)
    r, _ = run(tmp_path, small_scenario(failure("complete_failure", "gm", 30), timeout=600),
               "tasks")  # fmt: skip
    assert r["outcome"] == "complete"
    assert [(t["manager"], t["from"]) for t in r["takeovers"]] == [("gm2", "gm")]


def test_with_no_manager_capable_robot_left_the_run_ends_saying_so(tmp_path: Path) -> None:
    text = small_scenario(
        failure("complete_failure", "gm", 30) + failure("complete_failure", "gm2", 50),
        timeout=3000,
    )
    scenario = tmp_path / "no_manager.toml"
    scenario.write_text(text, encoding="utf-8")
    done = cli("run", str(scenario), "--hosting", "tasks", "--quiet", "--no-map",
               "--out", str(tmp_path / "out"))  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    assert "no manager-capable robot alive" in done.stdout
    r = json.loads((tmp_path / "out" / "results.json").read_text())
    assert r["outcome"] == "no_manager" and not r["timed_out"]
    assert r["ended_because"] == "no manager-capable robot alive"
    assert r["timing"]["sim_s"] == pytest.approx(50.0)  # it ended there, no waiting out
    assert r["history"]["acked_cells_lost"] == 0  # gm2 held all gm had acknowledged


def run_through(tmp_path: Path, failures: str) -> tuple[dict[str, Any], Path]:
    """The small scenario with ``failures``, hosted as processes (the faults are real
    signals): it must complete, with cells acknowledged, none lost and no split brain."""
    r, out = run(tmp_path, small_scenario(failures, timeout=600), "processes")
    assert r["outcome"] == "complete", r.get("ended_because")
    h = r["history"]
    assert h["acked_cells"] > 0 and h["acked_cells_lost"] == 0 and h["split_brain"] == 0
    return r, out


def test_the_last_grandmother_hung_is_resumed_at_once_and_the_team_goes_on(
    tmp_path: Path,
) -> None:
    # gm2 killed, then gm hung: no manager is live, so sim time stands still and gm's
    # resume, due at 60 s, would never come (the run ended no_manager); it comes at once.
    r, out = run_through(tmp_path, failure("complete_failure", "gm2", 20)
                         + failure("hang", "gm", 30) + failure("resume", "gm", 60))
    back = [f for f in r["failures_injected"] if f["kind"] == "resume"]
    assert back == [{"robot": "gm", "kind": "resume", "sim_time_s": 30.0, "planned_s": 60.0}]
    assert r["takeovers"] == []  # nobody could take over: gm goes on in its epoch
    assert r["history"]["epochs"] == {"1": ["gm"]}
    assert any(e["event"] == "exploration_complete" and e["sender"] == "gm"
               for e in events(out))  # fmt: skip


def test_a_manager_resumed_after_its_successor_died_steps_down_and_takes_over_again(
    tmp_path: Path,
) -> None:
    # gm hung, gm2 took over (epoch 2), gm2 killed: gm, resumed at once (the driver: nobody
    # else can manage), missed the takeover, and learns epoch 2 from the world's status;
    # fenced, it takes over as a candidate (epoch 3) and the workers resync its map.
    r, out = run_through(tmp_path, failure("hang", "gm", 20)
                         + failure("complete_failure", "gm2", 35) + failure("resume", "gm", 60))
    assert [(t["epoch"], t["manager"], t["from"]) for t in r["takeovers"]] == [
        (2, "gm2", "gm"), (3, "gm", "gm2")]
    assert r["history"]["epochs"] == {"1": ["gm"], "2": ["gm2"], "3": ["gm"]}
    ev = events(out)
    assert [e["robot"] for e in ev if e["event"] == "step_down"] == ["gm"]
    [took] = [e for e in ev if e["event"] == "takeover" and e["term"] == 3]
    assert json.loads(took["detail"])["complete"] is False  # no log: the workers resync


def test_with_both_grandmothers_away_the_newer_manager_comes_back_first(
    tmp_path: Path,
) -> None:
    # gm hung, gm2 took over (epoch 2), then gm2 hung too: no manager is live and sim time
    # stands still.  gm2, whose epoch is the latest and who holds the log, is resumed at
    # once and goes on; gm comes back when planned, steps down and stands by.  (Resuming gm
    # first, it stepped down to nobody, and a team too thin to hear a majority then ended
    # no_manager: chaos seed 29 run 1.)
    # (the run completes at about 50 s: gm's resume comes before that)
    r, out = run_through(tmp_path, failure("hang", "gm", 15) + failure("hang", "gm2", 25)
                         + failure("resume", "gm", 40) + failure("resume", "gm2", 70))
    back = sorted((f["robot"], f["sim_time_s"], f.get("planned_s"))
                  for f in r["failures_injected"] if f["kind"] == "resume")  # fmt: skip
    assert back == [("gm", 40.0, None), ("gm2", 25.0, 70.0)]
    assert [(t["epoch"], t["manager"], t["from"]) for t in r["takeovers"]] == [
        (2, "gm2", "gm")]
    assert r["history"]["epochs"] == {"1": ["gm"], "2": ["gm2"]}
    assert [e["robot"] for e in events(out) if e["event"] == "step_down"] == ["gm"]


def test_a_standby_short_of_a_majority_takes_over_once_the_hung_robots_are_back(
    tmp_path: Path,
) -> None:
    # d1-d4 hung, then gm killed: gm2 hears 5 robots of 10, too few for a takeover, and
    # sim time stands still without a manager, so the resumes due at 60 s would never come;
    # they come at once, and gm2 takes over with its whole log.
    hangs = "".join(failure("hang", f"d{i}", 20) + failure("resume", f"d{i}", 60)
                    for i in range(1, 5))  # fmt: skip
    r, _ = run_through(tmp_path, hangs + failure("complete_failure", "gm", 30))
    back = sorted((f["robot"], f["sim_time_s"], f.get("planned_s"))
                  for f in r["failures_injected"] if f["kind"] == "resume")  # fmt: skip
    assert back == [(f"d{i}", 30.0, 60.0) for i in range(1, 5)]
    assert [(t["manager"], t["from"], t["sim_time_s"]) for t in r["takeovers"]] == [
        ("gm2", "gm", 30.0)]


def test_one_percent_of_mail_dropped_gives_the_same_results(tmp_path: Path) -> None:
    text = small_scenario(timeout=600, size=19.2)  # enough mail that 1 % is a few
    clean, _ = run(tmp_path, text, "tasks", name="-clean")
    lossy, out = run(tmp_path, text, "tasks", name="-lossy", drop=0.01)
    log = (out / "logs" / "agents.log").read_text()
    assert log.count(" again for ") > 0  # mail was really lost and asked for again
    assert "never arrived" not in log
    assert outside_timing(lossy) == outside_timing(clean)


# the runtime tests' small team with a standby grandmother
TWO_GM_TEAM = SMALL_TEAM + """
[[robots]]
name = "gm2"
tier = "grandmother"
capabilities.proc = { benchmark = 90 }
"""


def test_deploy_survives_its_manager_status_answers_from_the_standby_and_ends_when_none_is_left(
    tmp_path: Path,
) -> None:
    import subprocess
    import sys
    import time

    from tests.integration.conftest import reap

    team = tmp_path / "team.toml"
    team.write_text(TWO_GM_TEAM, encoding="utf-8")
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "deploy", str(team), "--run-dir", str(run)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not (run / "agents.json").is_file() or cli("status", "--run-dir", str(run),
                                                          "--json").returncode != 0:  # fmt: skip
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.3)
        time.sleep(1.5)  # gm has appointed gm2 as its standby
        assert cli("inject", "kill", "gm", "--run-dir", str(run)).returncode == 0
        deadline = time.monotonic() + 15
        while True:
            st = json.loads(cli("status", "--run-dir", str(run), "--json").stdout)
            rows = {r["robot"]: r for r in st["agents"]}
            if st["manager"] == "gm2":
                break
            assert time.monotonic() < deadline, st
            time.sleep(0.3)
        assert st["manager_answered"] and st["epoch"] == 2
        assert rows["gm"]["health"] == "failed" and rows["d1"]["health"] == "alive"
        assert cli("inject", "kill", "gm2", "--run-dir", str(run)).returncode == 0
        out, _ = proc.communicate(timeout=20)  # it ends by itself, no Ctrl-C
    finally:
        reap(proc)  # type: ignore[arg-type]
    assert "gm2: takeover (epoch 2)" in out
    assert "no manager-capable robot alive" in out


@pytest.mark.timeout(300)  # two whole chaos runs, each a team over processes
def test_chaos_kills_and_hangs_workers_and_managers_and_says_what_held(tmp_path: Path) -> None:
    scenario = tmp_path / "small.toml"
    scenario.write_text(small_scenario(timeout=600), encoding="utf-8")
    out = tmp_path / "chaos"
    done = cli("chaos", str(scenario), "--runs", "2", "--kills", "1", "--hangs", "1",
               "--seed", "4", "--window", "10", "40", "--out", str(out),
               timeout=240)  # (two whole runs; a loaded machine takes its time)  # fmt: skip
    rows = list(csv.DictReader((out / "chaos.csv").read_text().splitlines()))
    assert len(rows) == 2, done.stdout + done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 2 and summary["acked_cells_lost"] == 0
    assert summary["split_brain"] == 0 and summary["false_cf"] == 0
    for r in rows:
        assert r["kills"] and r["hangs"]  # each run had its faults, by a real signal
        assert r["ok"] == "True", r["why"]
    assert done.returncode == 0 and "2 of 2 runs held" in done.stdout
    assert (out / "latencies.png").is_file()
