"""The README's "deploying across machines", on one host: two Zenoh routers on 127.0.0.1,
the second connected to the first, stand for two hosts.  The world, the manager, the
mothers and the base station are started by hand with ``fcoord agent`` against router A,
the daughters against router B — so everything between them crosses the router link — and
the run must come out as ``fcoord run`` gives it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import IO, Any

import pytest

from deploy.driver import RunOptions, run_sync
from deploy.launcher import free_port, port_open
from deploy.scenario import parse_scenario
from tests.integration.conftest import small_scenario

pytestmark = pytest.mark.integration


def _wait_port(port: int, within: float = 15.0) -> None:
    deadline = time.monotonic() + within
    while not port_open(port):
        assert time.monotonic() < deadline, f"no router on port {port} after {within} s"
        time.sleep(0.1)


def _truth(path: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return doc


def test_agents_started_by_hand_on_two_linked_routers_run_as_fcoord_run_does(
    tmp_path: Path,
) -> None:
    # The reference run writes what the README says to copy: scenario.json (naming the
    # world files) and team.toml.
    ref = tmp_path / "ref"
    scenario = parse_scenario(small_scenario(), source="test")
    run_sync(RunOptions(scenario=scenario, out=ref, seed=3, hosting="tasks", draw_map=False))
    team = ref / "team.toml"
    robots = tomllib.loads(team.read_text(encoding="utf-8"))["robots"]
    host_a = [r["name"] for r in robots if r["tier"] != "daughter"]
    host_b = [r["name"] for r in robots if r["tier"] == "daughter"]
    assert host_a and host_b

    out = tmp_path / "split"
    out.mkdir()
    pa, pb = free_port(), free_port()
    a, b = f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"
    procs: list[subprocess.Popen[bytes]] = []
    logs: list[IO[bytes]] = []

    def start(log: str, *args: str) -> None:
        f = (out / f"{log}.log").open("wb")
        logs.append(f)
        procs.append(subprocess.Popen([sys.executable, "-m", *args], stdout=f,
                                      stderr=subprocess.STDOUT))

    def agent(name: str, router: str, *extra: str) -> None:
        start(name, "deploy.cli", "agent", "--robot", name, "--team", str(team),
              "--connect", router, *extra)

    try:
        start("router-a", "deploy.router", "--listen", a)
        _wait_port(pa)
        start("router-b", "deploy.router", "--listen", b, "--connect", a)
        _wait_port(pb)
        agent("world", a, "--scenario", str(ref / "scenario.json"), "--out", str(out))
        for name in host_a:
            extra = ("--events", str(out / "events.jsonl")) if name == "gm" else ()
            agent(name, a, *extra)
        for name in host_b:
            agent(name, b)
        agent("base", a, "--scenario", str(ref / "scenario.json"))
        truth_file = out / "truth.json"
        deadline = time.monotonic() + 90
        while not truth_file.is_file():
            dead = [p.args for p in procs if p.poll() not in (None, 0)]
            assert not dead, f"exited early: {dead}"
            assert time.monotonic() < deadline, "the split deployment never finished"
            time.sleep(0.2)
        time.sleep(0.3)  # the manager's last event line
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in logs:
            f.close()

    got, want = _truth(out / "truth.json"), _truth(ref / "truth.json")
    assert got["finished"] == "complete"
    for k in ("sim_time_s", "steps", "releases", "seen_m2", "watch_wakes"):
        assert got[k] == want[k], k
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines() if x]
    assert any(e["event"] == "exploration_complete" for e in events)
