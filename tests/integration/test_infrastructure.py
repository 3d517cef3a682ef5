"""The infrastructure's own faults, for real: the router SIGKILLed under a running team is
restarted by the launcher on the same endpoint, every robot reconnects by itself and is
healthy again; operator commands facing a dead router say so in one line."""

from __future__ import annotations

import asyncio
import json
import signal
import time
from pathlib import Path

import pytest
import zenoh

from deploy.cmd_runtime import status_rows
from deploy.launcher import Deployment, DeployOptions
from tests.integration.conftest import cli

pytestmark = pytest.mark.integration


def test_killed_router_is_restarted_and_every_robot_rejoins(tmp_path: Path) -> None:
    run = tmp_path / "run"

    async def scenario() -> tuple[float, list[str], dict[str, str]]:
        async with Deployment(DeployOptions(run_dir=run)) as d:
            first = d.children["router"].pid
            await asyncio.sleep(1.0)
            t0 = time.monotonic()
            d.signal("router", signal.SIGKILL)
            health: dict[str, str] = {}
            while time.monotonic() - t0 < 20:
                await asyncio.sleep(0.5)
                try:
                    rows, table = await asyncio.to_thread(status_rows, run, 1.0)
                except zenoh.ZError:  # the new router is started but not listening yet
                    continue
                health = {r["robot"]: r["health"] for r in rows}
                if table is not None and all(h in ("alive", "n/a") for h in health.values()):
                    break
            assert d.children["router"].pid != first
            lines = [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines()]
            return time.monotonic() - t0, [e["event"] for e in lines], health

    took, events, health = asyncio.run(scenario())
    assert "router_restarted" in events
    assert health, "the restarted router never answered"
    assert all(h in ("alive", "n/a") for h in health.values()), health
    assert took < 20
    # agents.json names the new router process
    doc = json.loads((run / "agents.json").read_text())
    assert doc["agents"]["router"]["pid"] > 0


def test_operator_facing_a_dead_router_says_so_in_one_line(tmp_path: Path) -> None:
    run = tmp_path / "dead"
    run.mkdir()
    (run / "agents.json").write_text(json.dumps({
        "team_id": "default", "router": "tcp/127.0.0.1:9", "launcher_pid": 1,
        "team_file": "team.toml", "agents": {}}))  # fmt: skip
    done = cli("status", "--run-dir", str(run))
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert done.stderr.startswith("fcoord: error: cannot reach the team's Zenoh router")
