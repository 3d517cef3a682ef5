"""The exploring team, live: real processes (or tasks) over real Zenoh on 127.0.0.1.

Each test runs a small scenario end to end with ``deploy.driver`` — the same driver as
``fcoord run`` — and checks what the manager recorded and what the world saw.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from deploy.driver import RunOptions, run_sync
from deploy.hops import HOPS
from deploy.scenario import parse_scenario
from tests.integration.conftest import T_M, cli, small_scenario

pytestmark = pytest.mark.integration

def run(tmp_path: Path, text: str, hosting: str = "processes", seed: int = 3,
        progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    scenario = parse_scenario(text, source="test")
    out = tmp_path / f"run-{hosting}-{seed}"
    return run_sync(RunOptions(scenario=scenario, out=out, seed=seed, hosting=hosting,
                               progress=progress))  # fmt: skip


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines() if x.strip()]


def roles_after(out: Path, t: float) -> dict[str, list[str]]:
    """Who held which task after sim time ``t`` (the manager's last ``roles`` event)."""
    held: dict[str, list[str]] = {}
    for e in events(out):
        if e["event"] == "roles" and e["sim_time"] >= t:
            held = json.loads(e["detail"])["roles"]
    return held


def test_healthy_team_explores_to_completion(tmp_path: Path) -> None:
    r = run(tmp_path, small_scenario())
    assert not r["timed_out"], r
    assert r["explored_fraction"] > 0.9
    assert r["failures_detected"] == []
    assert r["workers_employed"]["planner"] == 1
    assert (tmp_path / "run-processes-3" / "map.png").stat().st_size > 10_000
    # Moving explorers were released by their watches (goal seen, path blocked, local
    # world reached), not by polling: the world server honours Watch over real Zenoh.
    truth = json.loads((tmp_path / "run-processes-3" / "truth.json").read_text())
    assert truth["watch_wakes"] > 0


def test_killed_explorer_is_replaced_and_its_acknowledged_cells_survive(tmp_path: Path) -> None:
    text = small_scenario(
        '[[failures]]\nkind = "complete_failure"\nrobot = "d3"\nat_s = 20\n', size=12.8
    )
    r = run(tmp_path, text)
    out = tmp_path / "run-processes-3"
    cf = [f for f in r["failures_detected"] if f["robot"] == "d3"]
    assert cf and cf[0]["kind"] == "CF" and cf[0]["sim_time_s"] <= 20 + 2 * T_M
    assert r["workers_employed"]["explorer"] >= 3  # a spare was brought in
    assert not r["timed_out"], r
    acked = np.load(out / "acked" / "d3.npy")
    states = np.load(out / "global_map.npy").ravel()
    assert acked.size > 0, "d3 had reported nothing before it died"
    assert np.all(states[acked] != -1), "the manager lost cells it had acknowledged from d3"
    # The world dropped d3 at the failure's own sim time, not when its wall-clock judgement
    # of the token's loss happened to land (its body would drive and scan on until then).
    truth = json.loads((out / "truth.json").read_text())
    assert truth["dropped"]["d3"] == 20.0, truth["dropped"]


def test_degraded_explorer_detected_as_poor_performer_and_replaced(tmp_path: Path) -> None:
    text = small_scenario(
        '[[failures]]\nkind = "poor_performance"\nrobot = "d1"\nat_s = 20\nfactor = 0.3\n',
        size=16.0,
    )
    r = run(tmp_path, text)
    out = tmp_path / "run-processes-3"
    pp = [f for f in r["failures_detected"] if f["robot"] == "d1" and f["kind"] == "PP"]
    assert pp, r["failures_detected"]
    # OTES sums the good intervals before the fault too, so it takes several T_m to sink.
    assert pp[0]["sim_time_s"] <= 20 + 12 * T_M
    assert "explorer" not in roles_after(out, pp[0]["sim_time_s"]).get("d1", [])
    assert r["workers_employed"]["explorer"] >= 3  # a spare took over


def test_dead_sensor_is_a_partial_failure_and_loses_the_explorer_task(tmp_path: Path) -> None:
    text = small_scenario(
        '[[failures]]\nkind = "partial_failure"\nrobot = "d1"\nmode = "sensor"\nat_s = 20\n',
        size=16.0,
    )
    shown: list[dict[str, Any]] = []
    r = run(tmp_path, text, progress=shown.append)
    out = tmp_path / "run-processes-3"
    pf = [f for f in r["failures_detected"] if f["robot"] == "d1" and f["kind"] == "PF"]
    assert pf, r["failures_detected"]
    # The progress shows the failure's moment once, with the area explored by then.
    at = [p for p in shown if p["at_breakpoint"]]
    assert [p["sim_time_s"] for p in at] == [20.0], shown
    assert isinstance(at[0]["coverage"], float) and at[0]["coverage"] > 0, at
    assert pf[0]["sim_time_s"] <= 20 + 3 * T_M
    assert "explorer" not in roles_after(out, pf[0]["sim_time_s"]).get("d1", [])


def test_switches_off_record_failures_but_never_reallocate(tmp_path: Path) -> None:
    text = small_scenario(
        '[[failures]]\nkind = "partial_failure"\nrobot = "d1"\nmode = "drive"\nat_s = 15\n',
        tr=False,
        ts=False,
        timeout=600,
        size=12.8,
    )
    r = run(tmp_path, text)
    assert any(f["robot"] == "d1" and f["kind"] == "PF" for f in r["failures_detected"])
    assert r["reallocations"] == 0
    assert r["workers_employed"]["explorer"] == 2


def test_same_seed_same_results_in_both_hostings(tmp_path: Path) -> None:
    text = small_scenario(
        '[[failures]]\nkind = "complete_failure"\nrobot = "d3"\nat_s = 20\n', timeout=400
    )
    a = run(tmp_path, text, hosting="processes")
    b = run(tmp_path, text, hosting="tasks")
    for r in (a, b):
        r.pop("timing")
        for f in r.get("failures_injected", []):
            f.pop("detect_ms", None)
    assert a == b


def test_a_hung_explorer_is_acted_on_as_a_killed_one_is(tmp_path: Path) -> None:
    """SIGSTOP leaves the robot's liveliness token alive until its session's lease runs
    out (wall time); the breakpoint holds sim time until the manager's coordination treats
    the robot as failed (its ``gone`` event), so the hang's run is the kill's run."""
    runs = {}
    for kind in ("hang", "complete_failure"):
        text = small_scenario(
            f'[[failures]]\nkind = "{kind}"\nrobot = "d3"\nat_s = 20\n', timeout=400
        )
        runs[kind] = run(tmp_path / kind, text)
    hung = events(tmp_path / "hang" / "run-processes-3")
    gone = [e for e in hung if e["event"] == "gone" and e["robot"] == "d3"]
    cf = next(e for e in hung if e["event"] == "complete_failure" and e["robot"] == "d3")
    assert cf["cause"] == "pulse-timeout"  # the token outlived the pulses ...
    assert [(e["cause"], e["sim_time"]) for e in gone] == [("liveliness", 20.0)]  # ... a lease
    assert gone[0]["wall_time"] > cf["wall_time"]
    for r in runs.values():
        r.pop("timing")
        for f in r.get("failures_injected", []):
            f.pop("detect_ms", None)
            f.pop("signal", None)
    assert runs["hang"] == runs["complete_failure"]


def test_bench_team_reports_its_rate_and_where_the_wall_time_went() -> None:
    done = cli("bench", "team", "--hosting", "tasks", "--timeout", "30")
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout)
    assert r["secure"] is True  # as the demo runs
    assert r["sim_s"] == 30.0 and r["timed_out"]
    assert r["sim_seconds_per_wall_second"] == pytest.approx(30.0 / r["run_wall_s"], rel=0.02)
    assert r["steps"] > 0 and r["releases"] >= r["steps"]
    # measured by the world, which starts stepping as soon as every robot is ready (during
    # the driver's set-up): both lie within set-up plus run
    assert r["wall_release_s"] > 0 and r["wall_physics_s"] > 0
    assert r["wall_release_s"] + r["wall_physics_s"] <= r["setup_wall_s"] + r["run_wall_s"]
    # the floor: a real round trip through a router process, times the supersteps
    assert 0 < r["zenoh_round_trip_ms"] <= r["zenoh_round_trip_p90_ms"] < 1000
    assert 0 < r["machine_python_loop_s"] < 60
    assert r["zenoh_floor_s"] == pytest.approx(r["steps"] * r["zenoh_round_trip_ms"] / 1e3,
                                               abs=1e-3)
    assert r["agents_messaging_wall_s"] == pytest.approx(
        r["agents_release_wall_s"] - r["agents_brain_wall_s"] - r["agents_mail_wait_s"],
        abs=2e-3)
    # the hops, from every robot's and the world's trace points: each superstep but the
    # last is timed, as a single or a shared release, and the single ones are split
    h = r["superstep_hops"]
    assert h["single_release_supersteps"] + h["multi_release_supersteps"] == r["steps"] - 1
    assert 0 < h["split"] <= h["single_release_supersteps"]
    assert set(h["median_us"]) == {name for name, _, _ in HOPS}
    assert all(v >= 0 for v in h["median_us"].values()) and h["median_us"]["brain"] > 0
    assert h["single_release_wall_s"] + h["multi_release_wall_s"] <= (
        r["setup_wall_s"] + r["run_wall_s"])
    # the shared ones along the chain of the robot answering last: each counted once
    m = h["multi"]
    assert m["split"] <= h["multi_release_supersteps"]
    assert sum(m["last_robot"].values()) == m["split"]
    if m["split"]:
        assert set(m["median_us"]) == {name for name, _, _ in HOPS}
        assert m["median_total_us"] > 0
    # agents hosted as tasks step their brains inline, never in the thread
    assert r["agents"] and all(a["threaded_steps"] == 0 for a in r["agents"].values())


def test_bench_team_insecure_runs_the_team_without_credentials() -> None:
    done = cli("bench", "team", "--hosting", "tasks", "--timeout", "10", "--insecure")
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout)
    assert r["secure"] is False and r["sim_s"] == 10.0 and r["steps"] > 0


def test_bench_team_accounts_for_each_process_cpu() -> None:
    # one process per robot, as the figure is taken: each is named from the log it writes
    done = cli("bench", "team", "--timeout", "15")
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout)
    c = r["cpu"]
    if c is None:
        pytest.skip("this kernel has no per-thread schedstat in /proc")
    assert c["cores"] == len(os.sched_getaffinity(0))
    for name in ("world", "router", "gm", "gm2", "m1", "d1", "d2", "d3"):
        assert c["core_s"][name] > 0, name  # every process of the team did some work
    assert set(c["waiting_for_core_s"]) == set(c["core_s"])
    assert c["total_core_s"] == pytest.approx(sum(c["core_s"].values()), abs=0.01)
    # no more work than the cores could do in the window (5 % for the interpolation)
    assert 0 < c["total_core_s"] <= c["cores"] * c["window_s"] * 1.05
    assert c["cores_bound_sim_s_per_wall_s"] == pytest.approx(
        r["sim_s"] * c["cores"] / c["total_core_s"], rel=0.01)
    # each process's CPU split between its Python and Zenoh's threads, by thread name:
    # the router is a Zenoh session and nothing else; the world runs Python of its own
    by = c["core_s_by_thread"]
    assert set(by) == set(c["core_s"]) | {"all"}
    for name, total in c["core_s"].items():
        assert sum(by[name].values()) == pytest.approx(total, abs=0.01), name
    assert by["router"]["zenoh"] > 0 and by["router"].get("python", 0.0) < 0.1 * by[
        "router"]["zenoh"]  # fmt: skip
    assert by["world"]["python"] > 0 and by["world"]["zenoh"] > 0
    assert sum(by["all"].values()) == pytest.approx(c["total_core_s"], abs=0.02)


def test_bench_team_on_one_cpu_runs_every_process_there() -> None:
    # the pinning is inherited by the router, the fork server and every robot: the cpu
    # block counts one core, and the run's processes together did no more than one core's
    # work (unpinned on two cores they keep 1.2-1.3 busy)
    cpu0 = str(min(os.sched_getaffinity(0)))
    done = cli("bench", "team", "--timeout", "40", "--cpus", cpu0)
    assert done.returncode == 0, done.stderr
    c = json.loads(done.stdout)["cpu"]
    if c is None:
        pytest.skip("this kernel has no per-thread schedstat in /proc")
    assert c["cores"] == 1
    assert c["total_core_s"] <= c["window_s"] * 1.05
