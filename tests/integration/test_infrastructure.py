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


def test_a_run_whose_world_is_sigkilled_ends_at_once_naming_it(tmp_path: Path) -> None:
    """The world's state is the run, so it is not restarted; a dead world sends no status,
    and the driver, which used to wait for the next one until the run's wall limit, looks
    for the world between statuses and ends the run with an error that says what died."""
    from deploy.driver import RunError, RunOptions, run_sync
    from deploy.scenario import parse_scenario
    from tests.integration.conftest import small_scenario

    killed: list[float] = []

    async def kill_world(d: Deployment) -> None:
        await d.wait_event(lambda e: e.event == "devolved", within=60.0)
        await asyncio.sleep(0.5)
        d.signal("world", signal.SIGKILL)
        killed.append(time.monotonic())
        await asyncio.sleep(60.0)  # the driver must end the run long before this

    text = small_scenario(timeout=100_000).replace("[run]\n", '[run]\nspeed = 2.0\n')
    opts = RunOptions(scenario=parse_scenario(text, source="test"), out=tmp_path / "run",
                      seed=3, hosting="processes", draw_map=False, during=kill_world,
                      wall_limit_s=120)  # fmt: skip
    with pytest.raises(RunError, match=r"the world process died \(killed by SIGKILL\)"):
        run_sync(opts)
    assert killed and time.monotonic() - killed[0] < 10


def test_ctrl_c_on_a_run_stops_every_agent_and_says_so(tmp_path: Path) -> None:
    """SIGINT to ``fcoord run`` (a user's Ctrl-C): exit 130, one line, and no agent process
    of the run left behind (each is found by its pid in agents.json)."""
    import subprocess
    import sys

    from deploy.launcher import pid_alive
    from tests.integration.conftest import reap, small_scenario

    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario(timeout=100_000).replace("[run]\n",
                                                                '[run]\nspeed = 2.0\n'))
    out = tmp_path / "run"
    # A user's shell gives the run SIGINT's default action; a test runner started as a
    # background job (`cmd &` without job control) has SIGINT ignored, and an ignored
    # signal stays ignored across exec, so the run would never see the Ctrl-C.
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(scenario),
                             "--out", str(out), "--no-map"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)  # fmt: skip
    try:
        t0 = time.monotonic()
        while not (out / "events.jsonl").exists() or b"devolved" not in (
                out / "events.jsonl").read_bytes():  # fmt: skip
            assert time.monotonic() - t0 < 60 and proc.poll() is None, "the run never started"
            time.sleep(0.2)
        pids = [a["pid"] for a in json.loads((out / "agents.json").read_text())["agents"].values()]
        proc.send_signal(signal.SIGINT)
        stdout, err = proc.communicate(timeout=30)
    finally:
        reap(proc)
    assert proc.returncode == 130, f"exit {proc.returncode}; stdout:\n{stdout[-2000:]}\n" \
        f"stderr:\n{err[-3000:]}"
    assert "fcoord: interrupted" in err
    assert len(pids) > 5 and not [p for p in pids if pid_alive(p)]  # (a zombie is not)


def test_a_stopped_world_is_reported_and_the_run_goes_on_when_it_is_resumed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGSTOP the world: no status comes, the driver says so once (naming the stopped
    process and the cure), and when SIGCONT brings the world back the run carries on."""
    import deploy.driver
    from deploy.driver import RunOptions, run_sync
    from deploy.scenario import parse_scenario
    from tests.integration.conftest import small_scenario

    monkeypatch.setattr(deploy.driver, "WORLD_SILENT_S", 1.0)  # (15 s in a real run)
    alive_after: list[bool] = []

    async def stop_world(d: Deployment) -> None:
        await d.wait_event(lambda e: e.event == "devolved", within=60.0)
        await asyncio.sleep(0.5)
        d.signal("world", signal.SIGSTOP)
        await asyncio.sleep(2.5)
        d.signal("world", signal.SIGCONT)
        await asyncio.sleep(1.0)  # statuses again, then the run is finished by the driver
        alive_after.append(d.children["world"].poll() is None)

    text = small_scenario(timeout=100_000).replace("[run]\n", '[run]\nspeed = 2.0\n')
    opts = RunOptions(scenario=parse_scenario(text, source="test"), out=tmp_path / "run",
                      seed=3, hosting="processes", draw_map=False, during=stop_world,
                      wall_limit_s=120)  # fmt: skip
    r = run_sync(opts)
    err = capsys.readouterr().err
    assert alive_after == [True]  # the world process lived through it
    assert err.count("no status from the world for 1 s") == 1, err
    assert "is stopped: SIGCONT resumes it" in err and "the world is back" in err
    assert r["explored_fraction"] > 0  # the run went on to its end and wrote its results
