"""The live view attached to a real deployment: a worker killed with SIGKILL shows up as
failed, with the manager's complete-failure event, both in a view that was watching and in
``fcoord watch --once`` attached afterwards; a live ``fcoord watch`` detaches on Ctrl-C."""

from __future__ import annotations

import asyncio
import io
import signal
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console

from deploy.launcher import Deployment
from deploy.observe import Observer, TeamView
from deploy.watch import render
from tests.integration.conftest import ROBOTS, cli

pytestmark = pytest.mark.integration


async def _until(obs: Observer, ok: object, within: float, what: str) -> None:
    deadline = time.monotonic() + within
    while not ok(obs.view):  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {within} s: {obs.view}")
        await asyncio.sleep(0.05)


def _all_alive(v: TeamView) -> bool:
    return all(v.robots.get(r) is not None and v.robots[r].health == "alive" for r in ROBOTS)


def _d2_down(v: TeamView) -> bool:
    return v.robots["d2"].health == "failed" and any(
        e.event == "complete_failure" and e.robot == "d2" for e in v.events)


async def test_a_killed_worker_appears_failed_in_the_view(deployment: Deployment) -> None:
    d = deployment
    async with Observer.for_run(d.run_dir) as obs:
        await _until(obs, _all_alive, 20.0, "health table with every robot alive")
        d.signal("d2", signal.SIGKILL)
        await _until(obs, _d2_down, 10.0, "complete failure of d2")
        console = Console(record=True, width=120, file=io.StringIO())
        console.print(render(obs.view, width=120))
    text = console.export_text()
    for robot in ROBOTS:
        assert robot in text
    d2 = next(line for line in text.splitlines() if " d2 " in line and "daughter" in line)
    assert "failed" in d2
    assert "CF" in text and "d2 (liveliness)" in text
    # attached afterwards: the failure is in the health table and, from RUN/events.jsonl,
    # in the feed
    proc = await asyncio.to_thread(cli, "watch", "--run-dir", str(d.run_dir), "--once",
                                   "--width", "120", timeout=90.0)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for robot in ROBOTS:
        assert robot in proc.stdout
    d2 = next(line for line in proc.stdout.splitlines() if " d2 " in line and "daughter" in line)
    assert "failed" in d2
    assert "d2 (liveliness)" in proc.stdout
    # a live watch attaches and detaches on Ctrl-C with exit 0; the team does not notice
    watch = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "deploy.cli", "watch", "--run-dir", str(d.run_dir),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )
    try:
        assert watch.stderr is not None
        line = await asyncio.wait_for(watch.stderr.readline(), 60.0)
        assert b"attached" in line
        await asyncio.sleep(1.0)
        watch.send_signal(signal.SIGINT)
        stdout, stderr = await asyncio.wait_for(watch.communicate(), 30.0)
    finally:
        if watch.returncode is None:
            watch.kill()
            await watch.wait()
    out, err = stdout.decode(), stderr.decode()
    assert watch.returncode == 0, err
    assert "detached" in err and "d2" in out  # the last frame stays
    # (a loaded machine may delay a pulse now and then, so no claim on suspects here)
    gone = [c.name for c in d.children.values() if c.poll() is not None and c.name != "base"]
    assert gone == ["d2"]
    assert not [e for e in d.events if e.event == "complete_failure" and e.robot != "d2"
                and e.cause == "liveliness"]  # fmt: skip



async def test_a_watcher_attached_late_is_sent_the_map_and_the_local_worlds(
    tmp_path: Path,
) -> None:
    """The manager builds its map snapshots, and a planner its local worlds, only while
    someone watches (``Runtime.listened``): a view attached to a run (the default scenario,
    unrecorded, paced at 20× real time) that has gone on with nobody watching is still sent
    both, and sees the map grow."""
    out = tmp_path / "run"
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "deploy.cli", "run", "--speed", "20", "--no-record", "--no-map",
        "--quiet", "--hosting", "tasks", "--out", str(out),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while not (out / "agents.json").exists():
            if run.returncode is not None:
                raise AssertionError((await run.communicate())[1].decode())
            assert time.monotonic() < deadline, "the run wrote no agents.json"
            await asyncio.sleep(0.2)
        await asyncio.sleep(6.0)  # the team explores with nobody subscribed to the map
        async with Observer.for_run(out) as obs:
            await _until(obs, lambda v: v.grid is not None, 20.0, "map snapshot")
            await _until(obs, lambda v: bool(v.plans), 20.0, "planner's local worlds")
            assert obs.view.map_sim_time > 60.0  # (the run had been going for a while)
            first_t, first = obs.view.map_sim_time, int((obs.view.grid != -1).sum())
            await _until(obs, lambda v: v.map_sim_time > first_t, 20.0, "newer map snapshot")
            assert int((obs.view.grid != -1).sum()) > first > 0
            assert all(p.tiles for p in obs.view.plans.values())
    finally:
        if run.returncode is None:
            run.terminate()
        try:
            await asyncio.wait_for(run.communicate(), 30.0)
        except TimeoutError:
            run.kill()
            await run.communicate()
