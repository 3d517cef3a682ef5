"""Network partitions for real: hosts as network namespaces (deploy.netns), one Zenoh router
per host linked router-to-router, and a host's link cut with ``ip link set … down`` and
healed again while the team runs.  Checked from the events and the recorded history.

Needs root and iproute2's ``ip`` (CI has both); skipped elsewhere, saying what is missing.
"""

from __future__ import annotations

import asyncio
import csv
import json
import time
from pathlib import Path
from typing import Any

import pytest

from deploy.driver import RunOptions, run_sync
from deploy.launcher import Deployment
from deploy.netns import Hosts, unavailable
from deploy.operator import complete_failure_of, takeover_from
from deploy.scenario import parse_scenario
from protocol.messages import Event
from tests.integration.conftest import cli, small_scenario

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(unavailable() is not None, reason=f"partitions: {unavailable()}"),
]


def _run(tmp_path: Path, placement: dict[str, str], during: Any) -> dict[str, Any]:
    text = small_scenario(timeout=100_000).replace("[run]\n", '[run]\nspeed = 2.0\n')
    scenario = parse_scenario(text, source="test")
    with Hosts.create(sorted(set(placement.values()))) as hosts:
        opts = RunOptions(scenario=scenario, out=tmp_path / "run", seed=3, hosting="processes",
                          draw_map=False, during=during, hosts=hosts,
                          placement=tuple(sorted(placement.items())), wall_limit_s=240)
        return run_sync(opts)


async def _cut_heal(d: Deployment, host: str, gone: Any, back: Any, got: dict[str, Any],
                    hosts: Hosts) -> None:  # fmt: skip
    await d.wait_event(lambda e: e.event == "devolved", within=60.0)
    await asyncio.sleep(3.0)
    t0 = time.time()
    hosts.cut(host)
    ev: Event = await d.wait_event(gone, within=10.0)
    got["cut_ms"] = (ev.wall_time - t0) * 1000
    await asyncio.sleep(3.0)
    t1 = time.time()
    hosts.heal(host)
    ev = await d.wait_event(back, within=15.0)
    got["heal_ms"] = (ev.wall_time - t1) * 1000
    await asyncio.sleep(3.0)
    got["events"] = list(d.events)


def _cut_heal_run(tmp_path: Path, robot: str, gone: Any, back: Any) -> tuple[dict[str, Any],
                                                                            dict[str, Any]]:
    """A run with ``robot`` alone on host b, cut off once the team works and healed: the
    run's results, and what :func:`_cut_heal` measured (``cut_ms``, ``heal_ms``, ``events``)."""
    got: dict[str, Any] = {}

    async def during(d: Deployment) -> None:
        hosts = d.options.hosts
        assert hosts is not None
        await _cut_heal(d, "b", gone, back, got, hosts)

    return _run(tmp_path, {robot: "b"}, during), got


def test_cut_worker_host_is_a_complete_failure_and_rejoins_as_spare(tmp_path: Path) -> None:
    r, got = _cut_heal_run(tmp_path, "d1", complete_failure_of("d1"),
                           lambda e: e.event in ("alive", "recovered", "readmitted")
                           and e.robot == "d1")  # fmt: skip
    evs: list[Event] = got["events"]
    # d1 (an explorer, alone on host b) was declared completely failed, by lost pulses or
    # its token going with the router link, and its explorer task given to another robot.
    cf = [e for e in evs if e.event == "complete_failure" and e.robot == "d1"]
    assert cf, [(e.event, e.robot) for e in evs]
    assert got["cut_ms"] < 3000  # ~0.3 s by pulses; a bench measures it (bench reliability)
    realloc = [e for e in evs if e.event == "reallocation" and "explorer" in (e.detail or "")]
    assert realloc, "d1's explorer task was not reallocated"
    # Healed: it is back, as a spare (no task), and nobody else was declared failed.
    assert got["heal_ms"] < 5000
    others = {e.robot for e in evs if e.event == "complete_failure"} - {"d1"}
    assert not others, f"false complete failures: {others}"
    # ... and stepped by the world again (before, a robot cut once was never released
    # again, so a task given to it later hung the team until the timeout)
    assert "d1 is back at sim" in (tmp_path / "run" / "logs" / "world.log").read_text()
    h = r["history"]
    assert h["acked_cells_lost"] == 0 and not h["split_brain"]


def test_cut_manager_host_standby_takes_over_and_old_manager_steps_down(
    tmp_path: Path,
) -> None:
    r, got = _cut_heal_run(tmp_path, "gm", takeover_from("gm"),
                           lambda e: e.event == "step_down" and e.robot == "gm")
    evs: list[Event] = got["events"]
    take = [e for e in evs if e.event == "takeover"]
    assert take and take[0].robot == "gm2" and take[0].term == 2
    assert got["cut_ms"] < 5000  # pulse timeout + 0.5 s; measured in bench reliability
    assert r["takeovers"][0]["manager"] == "gm2"
    h = r["history"]
    assert h["acked_cells_lost"] == 0
    assert not h["split_brain"], h["split_brain"]  # gm, back, obeyed epoch 2 and stepped down


def test_a_standby_cut_off_and_healed_stands_by_again_and_never_takes_over(
    tmp_path: Path,
) -> None:
    """The loss chaos found: gm2, the standby, alone on host b, is cut off; gm dismisses it
    and acknowledges without it.  At the heal its peers' pulses came back before gm's, and
    gm2 took over from a live gm with the log it held at the cut: what gm acknowledged
    meanwhile was lost.  Now gm2 is a candidate while it cannot hear the majority, gives
    the manager a miss window once it can, and is appointed again by gm."""
    r, got = _cut_heal_run(tmp_path, "gm2", complete_failure_of("gm2"),
                           lambda e: e.event == "readmitted" and e.robot == "gm2")
    evs: list[Event] = got["events"]
    assert not [e for e in evs if e.event in ("takeover", "manager_failed")], r["takeovers"]
    assert r["takeovers"] == [] and r["history"]["epochs"] == {"1": ["gm"]}
    h = r["history"]
    assert h["acked_cells"] > 0 and h["acked_cells_lost"] == 0, h
    log = (tmp_path / "run" / "logs" / "gm.log").read_text()
    assert log.count("gm2 appointed standby") >= 2  # at the start, and again after the heal


@pytest.mark.timeout(300)  # two whole chaos runs, each a team over processes
def test_chaos_with_link_cuts_of_a_worker_and_a_manager_says_what_held(tmp_path: Path) -> None:
    scenario = tmp_path / "small.toml"
    scenario.write_text(small_scenario(timeout=600), encoding="utf-8")
    out = tmp_path / "chaos"
    done = cli("chaos", str(scenario), "--runs", "1", "--kills", "0", "--hangs", "0",
               "--cuts", "2", "--seed", "4", "--window", "5", "10", "--hold", "10",
               "--out", str(out), timeout=240)  # seed 4: m2 and gm, the manager, are cut
    rows = list(csv.DictReader((out / "chaos.csv").read_text().splitlines()))
    assert len(rows) == 1, done.stdout + done.stderr
    [row] = rows
    assert len(row["cuts"].split()) == 2
    assert row["ok"] == "True", row["why"]
    cut_ms = json.loads(row["partition_cf_ms"]) + json.loads(row["takeover_ms"])
    assert len(cut_ms) == 2  # each cut was noticed (a CF, or a takeover for a manager)
    assert len(json.loads(row["rejoin_ms"])) == 2  # and each healed robot came back
    summary = json.loads((out / "summary.json").read_text())
    assert summary["acked_cells_lost"] == 0 and summary["split_brain"] == 0
    assert summary["false_cf"] == 0
