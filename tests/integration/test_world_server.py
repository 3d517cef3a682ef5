"""The world-sim server over real Zenoh: faults injected into a running deployment through
the world, refused commands answered with a reason, and the run still completes."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from protocol.codec import decode, encode
from protocol.keys import Keys
from protocol.messages import Done, Fault, Rejected, WorldControl
from protocol.runtime.session import zenoh_config
from tests.integration.conftest import cli, reap

pytestmark = pytest.mark.integration

# Paced slowly enough (about 60 sim s of exploring at 5x, ~12 wall s) that the injections
# below, each a CLI start-up that can take a second or two on a loaded machine, land while
# the world is still stepping.
SCENARIO = """
name = "paced"
seed = 5
[world]
size_m = 9.6
obstacles = 0.05
bog = 0.0
[team]
quantities = { explorer = 2 }
[run]
timeout_s = 400
speed = 5
[feedback]
period_s = 10.0
"""


def test_faults_and_refusals_on_a_running_world(tmp_path: Path) -> None:
    scenario = tmp_path / "paced.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / "run"
    proc = subprocess.Popen(
        # insecure: an intruder without credentials must reach the world to be refused by it
        [sys.executable, "-m", "deploy.cli", "run", str(scenario), "--out", str(out), "--quiet",
         "--insecure"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "agents.json").is_file():
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            assert time.monotonic() < deadline, "the run never deployed"
            time.sleep(0.2)
        time.sleep(2.0)  # let the world start stepping
        for args in (("degrade", "d1", "--factor", "0.5"), ("sensor-fault", "d3")):
            done = cli("inject", *args, "--run-dir", str(out))
            assert done.returncode == 0, done.stderr
        bad = cli("inject", "degrade", "d1", "--factor", "1.5", "--run-dir", str(out))
        assert bad.returncode == 2 and "factor" in bad.stderr

        doc = json.loads((out / "agents.json").read_text())
        keys = Keys(doc["team_id"])
        rejected: list[Rejected] = []
        with zenoh.open(zenoh_config("client", connect=(doc["router"],))) as session:
            sub = session.declare_subscriber(
                keys.obs("intruder"),
                lambda s: rejected.append(
                    decode(s.payload.to_bytes(), team=doc["team_id"])  # type: ignore[arg-type]
                ),
            )
            # A robot the world does not know, and a fault for one.
            session.put(keys.act("intruder"), encode(Done(sender="intruder", step=1), "default"))
            ctl = WorldControl(sender="operator", action="faults",
                               faults=(Fault(robot="ghost", fault="drive"),))
            session.put(keys.world_control, encode(ctl, doc["team_id"]))
            t0 = time.monotonic()
            while not rejected and time.monotonic() - t0 < 10:
                time.sleep(0.1)
            sub.undeclare()
        assert rejected and "not a participant" in rejected[0].reason
        assert proc.wait(timeout=300) == 0
    finally:
        reap(proc)
    log = (out / "logs" / "world.log").read_text()
    assert "fault degrade (factor 0.50) on d1" in log
    assert "fault sensor (factor 1.00) on d3" in log
    assert "fault for unknown robot ghost refused" in log
    # the team stopped after the world finished: its tokens going then is no link failure
    assert "vanished" not in log, log
    results = json.loads((out / "results.json").read_text())
    assert results["explored_fraction"] > 0.5  # the world went on stepping
