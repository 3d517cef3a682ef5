"""The runtime foundation over real processes: deploy, CF by liveliness and by pulse
timeout, re-admission, a blocked event loop, malformed traffic, and clean shutdown."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import msgpack
import pytest

from deploy.launcher import Deployment, pid_alive
from protocol.codec import encode
from protocol.messages import SCHEMA_VERSION, Command, Event, Pulse
from protocol.runtime.session import AgentConfig, Runtime
from tests.integration.conftest import ROBOTS, cli, reap

pytestmark = pytest.mark.integration


def _cf(robot: str) -> object:
    return lambda e: e.event == "complete_failure" and e.robot == robot


def _cfs(d: Deployment) -> list[Event]:
    return [e for e in d.events if e.event == "complete_failure"]


async def _all_alive(d: Deployment, robots: tuple[str, ...] = ROBOTS, within: float = 10.0) -> None:
    deadline = time.monotonic() + within
    while True:
        table = await d.health()
        states = {e.robot: e.health for e in table.entries}
        if all(states.get(r) == "alive" for r in robots):
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"not all alive: {states}")
        await asyncio.sleep(0.1)


async def test_deploy_all_alive_and_status_agrees_with_manager(deployment: Deployment) -> None:
    d = deployment
    await _all_alive(d)
    doc = json.loads((d.run_dir / "agents.json").read_text())
    assert set(ROBOTS) | {"world", "router", "base"} <= set(doc["agents"])
    proc = await asyncio.to_thread(cli, "status", "--run-dir", str(d.run_dir), "--json")
    assert proc.returncode == 0, proc.stderr
    status = json.loads(proc.stdout)
    assert status["manager_answered"]
    table = {e.robot: e for e in (await d.health()).entries}
    for row in status["agents"]:
        if row["robot"] in table:
            assert row["health"] == table[row["robot"]].health == "alive"
            assert row["pid"] == d.children[row["robot"]].pid
    assert (d.run_dir / "events.jsonl").read_text().count('"alive"') >= len(ROBOTS) - 1


async def test_sigkill_gives_exactly_one_cf_by_liveliness(deployment: Deployment) -> None:
    d = deployment
    await _all_alive(d)
    proc = await asyncio.to_thread(cli, "inject", "kill", "d2", "--run-dir", str(d.run_dir))
    assert proc.returncode == 0, proc.stderr
    # Detected by the token vanishing, not by pulses timing out.  How fast is a benchmark's
    # business (`fcoord bench detection`); the CLI's own start-up on a loaded machine can
    # take longer than the detection itself.
    ev = await d.wait_event(_cf("d2"), within=5.0)  # type: ignore[arg-type]
    assert ev.cause == "liveliness"
    await asyncio.sleep(1.0)
    assert [e.robot for e in _cfs(d)] == ["d2"]
    await _all_alive(d, tuple(r for r in ROBOTS if r != "d2"))
    lines = [json.loads(x) for x in (d.run_dir / "events.jsonl").read_text().splitlines()]
    assert any(x["event"] == "complete_failure" and x["robot"] == "d2" for x in lines)


async def test_sigstop_fails_by_pulse_timeout_and_sigcont_readmits(deployment: Deployment) -> None:
    d = deployment
    await _all_alive(d)
    d.signal("d1", signal.SIGSTOP)
    ev = await d.wait_event(_cf("d1"), within=5.0)  # type: ignore[arg-type]
    assert ev.cause == "pulse-timeout"
    d.signal("d1", signal.SIGCONT)
    back = await d.wait_event(lambda e: e.event == "readmitted" and e.robot == "d1", within=10.0)
    assert back.wall_time > ev.wall_time
    await _all_alive(d)
    table = {e.robot: e for e in (await d.health()).entries}
    assert table["d1"].role == "spare"
    assert [e.robot for e in _cfs(d)] == ["d1"]


async def test_blocked_event_loop_fails_by_pulse_timeout(deployment: Deployment) -> None:
    d = deployment
    await _all_alive(d)
    proc = await asyncio.to_thread(
        cli, "inject", "stall", "d3", "--seconds", "1.5", "--run-dir", str(d.run_dir)
    )
    assert proc.returncode == 0, proc.stderr
    ev = await d.wait_event(_cf("d3"), within=5.0)  # type: ignore[arg-type]
    assert ev.cause == "pulse-timeout"  # the token stayed: only the pulses showed it
    await d.wait_event(lambda e: e.event == "readmitted" and e.robot == "d3", within=10.0)
    # 1.5 s, under the manager's hang_grace (2 s) with the token kept: coordination never
    # treated d3 as failed (no ``gone``), as a hang's lost token would have made it
    assert not [e for e in d.events if e.event == "gone" and e.robot == "d3"]


async def test_malformed_and_foreign_messages_are_counted_and_dropped(
    insecure_deployment: Deployment,
) -> None:
    d = insecure_deployment
    await _all_alive(d)
    k = d.keys
    team = d.options.team_id
    good = Pulse(sender="d1", tier="daughter", seq=1, sim_time=0.0).model_dump()
    bad_payloads = [
        b"\xc1\xc1 garbage",
        msgpack.packb({**good, "v": 42, "team": team}),
        msgpack.packb({**good, "v": SCHEMA_VERSION, "team": "other-team"}),
        msgpack.packb({**good, "v": SCHEMA_VERSION, "team": team, "seq": -5}),
        msgpack.packb({"v": SCHEMA_VERSION, "team": team, "kind": "teleport", "sender": "d1"}),
        b"\x00" * (5 * 1024 * 1024),
        encode(Command(sender="operator", target="d1", action="shutdown"), "other-team"),
    ]
    subscribed = [
        k.pulse("d1"),
        k.report("d1"),
        k.ack("gm"),
        k.cmd("d1"),
        k.operator_cmd("d1"),
        k.handover,
        k.clock,
        k.events,
    ]
    # Blocking puts: a burst with 5 MB payloads in it may overrun the default (dropping)
    # congestion control, and a message Zenoh drops is one no agent could count.
    rt = d.operator.rt
    for key in subscribed:
        for payload in bad_payloads:
            rt.put_raw(key, payload, block=True)
    # A well-formed pulse that lies about its sender.
    rt.put_raw(
        k.pulse("d1"), encode(Pulse(sender="d2", tier="daughter", seq=1, sim_time=0), team)
    )
    await asyncio.sleep(1.5)
    await _all_alive(d)
    table = await d.health()
    assert table.rejected.get(k.pulse("d1"), 0) >= len(bad_payloads)
    assert table.rejected.get(k.report("d1"), 0) >= len(bad_payloads)
    worker = {e.robot: e for e in table.entries}["d1"]
    assert worker.rejected >= 2 * len(bad_payloads)  # cmd + operator cmd (+ clock)
    log = (d.run_dir / "logs" / "d1.log").read_text()
    assert "dropped message on fcoord/default/manager/cmd/d1" in log
    assert _cfs(d) == []
    assert all(c.proc.poll() is None for n, c in d.children.items() if n != "base")


def _deployed(team: Path, run: Path) -> subprocess.Popen[str]:
    """``fcoord deploy TEAM`` started, once it has said it is deployed."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "deploy", str(team), "--run-dir", str(run)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            if line.startswith("deployed"):
                return proc
            assert time.monotonic() < deadline, "deploy did not get ready"
        raise AssertionError("deploy exited before it was deployed")
    except BaseException:
        reap(proc)
        raise


def test_sigterm_to_deploy_leaves_no_process(tmp_path: Path, small_team: Path) -> None:
    run = tmp_path / "run"
    proc = _deployed(small_team, run)
    try:
        pids = [a["pid"] for a in json.loads((run / "agents.json").read_text())["agents"].values()]
        # One worker hung: shutdown must still get rid of it.
        hung = json.loads((run / "agents.json").read_text())["agents"]["d1"]["pid"]
        os.kill(hung, signal.SIGSTOP)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    finally:
        reap(proc)
    time.sleep(0.2)
    assert [p for p in pids if pid_alive(p)] == []


def _ppid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def test_robots_are_forked_and_go_when_their_launcher_is_killed(
    tmp_path: Path, small_team: Path
) -> None:
    """Robot processes are forked from one server that imported the agents
    (deploy.forking): their parent is that server, not the launcher; a SIGKILLed launcher
    takes the server with it, and every robot and the router notice and stop."""
    run = tmp_path / "run"
    proc = _deployed(small_team, run)
    try:
        agents = json.loads((run / "agents.json").read_text())["agents"]
        pids = [a["pid"] for a in agents.values() if pid_alive(a["pid"])]  # (base has left)
        robots = [a["pid"] for a in agents.values() if a["tier"] not in ("router", "base")]
        assert len(robots) >= 3
        parents = {_ppid(p) for p in robots}
        assert len(parents) == 1 and proc.pid not in parents  # one fork server
        assert _ppid(parents.pop()) == proc.pid  # …the launcher's child
        proc.kill()
        proc.wait(timeout=10)
    finally:
        reap(proc)
    deadline = time.monotonic() + 15
    while [p for p in pids if pid_alive(p)] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [p for p in pids if pid_alive(p)] == []


def test_inject_unknown_robot_or_dead_run_dir_exits_2(tmp_path: Path) -> None:
    proc = cli("inject", "kill", "nobody", "--run-dir", str(tmp_path))
    assert proc.returncode == 2
    assert "not a run directory" in proc.stderr
    (tmp_path / "agents.json").write_text(
        json.dumps({"launcher_pid": 2**22 + 12345, "agents": {}, "team_id": "x", "router": ""})
    )
    proc = cli("status", "--run-dir", str(tmp_path))
    assert proc.returncode == 2
    assert "not running" in proc.stderr


async def test_inject_unknown_robot_in_live_run(deployment: Deployment) -> None:
    proc = await asyncio.to_thread(
        cli, "inject", "kill", "nobody", "--run-dir", str(deployment.run_dir)
    )
    assert proc.returncode == 2
    assert "no agent 'nobody'" in proc.stderr


@contextlib.asynccontextmanager
async def _answering_runtime() -> AsyncIterator[tuple[Runtime, Pulse]]:
    """A runtime on real Zenoh (peer mode on 127.0.0.1, its dispatch loop running) that
    answers queries on ``fcoord/test/answers`` with the pulse it yields beside itself."""
    from deploy.launcher import free_port

    rt = Runtime(AgentConfig(robot="gm", tier="grandmother", mode="peer", connect=(),
                             listen=(f"tcp/127.0.0.1:{free_port()}",), announce=False))  # fmt: skip
    await rt.open()
    loop = asyncio.create_task(rt.dispatch_loop())
    try:
        pulse = Pulse(sender="gm", tier="grandmother", seq=7, sim_time=1.5, incarnation=3)
        rt.serve_queries("fcoord/test/answers", lambda key, payload: pulse)
        yield rt, pulse
    finally:
        loop.cancel()
        await asyncio.gather(loop, return_exceptions=True)
        await rt.close()


async def test_a_query_hands_over_its_replies_once_answered_and_nothing_past_its_timeout() -> None:
    """Runtime.query over a real Zenoh session on 127.0.0.1: the replies of a queryable
    that answers (decoded), at once when nobody answers, and none, after the timeout,
    from one that holds the query without answering."""
    import zenoh

    held: list[zenoh.Query] = []
    async with _answering_runtime() as (rt, pulse):
        try:  # (the held queries go before the session closes, whatever happens)
            quiet = rt._session.declare_queryable(
                "fcoord/test/holds", zenoh.handlers.Callback(held.append, indirect=False))
            await asyncio.sleep(0.2)
            t0 = time.monotonic()
            got = await rt.query("fcoord/test/answers", within=2.0)
            assert got == [pulse] and time.monotonic() - t0 < 1.0
            t0 = time.monotonic()
            assert await rt.query("fcoord/test/nobody", within=2.0) == []
            assert time.monotonic() - t0 < 1.0  # no queryable: Zenoh ends the query at once
            t0 = time.monotonic()
            assert await rt.query("fcoord/test/holds", within=0.5) == []
            assert 0.4 < time.monotonic() - t0 < 1.5 and len(held) == 1
            quiet.undeclare()
        finally:
            held.clear()


async def test_a_query_cancelled_as_its_replies_arrive_ends_cancelled() -> None:
    """A cancel accepted by a pending query ends it, even when it lands in the loop
    iterations between the replies' hand-over and the query's wake-up (Python 3.11's
    ``asyncio.wait_for`` returned the replies then, swallowing the cancel: a cancelled
    health poll went on polling and ``fcoord watch`` hung at Ctrl-C).  Real Zenoh on
    127.0.0.1; cancels spread over the first loop iterations after each query starts."""
    async with _answering_runtime() as (rt, pulse):
        await asyncio.sleep(0.2)
        swallowed = cancelled = answered = 0
        for trial in range(300):
            task = asyncio.create_task(rt.query("fcoord/test/answers", within=2.0))
            for _ in range(trial % 30):  # let the query run a few iterations, then cancel
                await asyncio.sleep(0)
            await asyncio.sleep(0.0001 * (trial // 30))
            accepted = task.cancel()
            try:
                got = await task
            except asyncio.CancelledError:
                cancelled += 1
                continue
            if accepted:
                swallowed += 1
            else:
                assert got == [pulse]
                answered += 1
        assert swallowed == 0, f"{swallowed} of 300 accepted cancels swallowed"
        assert cancelled > 0
