"""An authenticated team, for real: a deployment over real processes with its per-run
credentials and router access control (deploy.secrets, the default), probed from outside
with no credentials and with one robot's."""

from __future__ import annotations

import asyncio
import json
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from deploy.launcher import Deployment, DeployOptions
from deploy.operator import complete_failure_of
from deploy.secrets import credentials
from protocol.codec import decode, encode
from protocol.messages import Command, Pulse, WorldControl
from protocol.runtime.session import zenoh_config

pytestmark = pytest.mark.integration


def _open(endpoint: str, creds: Path | None = None) -> Any:
    conf = zenoh_config("client", (endpoint,))
    conf.insert_json5("connect/timeout_ms", "2000")
    conf.insert_json5("connect/exit_on_failure", "true")
    if creds is not None:
        for key, value in credentials(creds)[1]:
            conf.insert_json5(key, value)
    return zenoh.open(conf)


def test_sessions_without_credentials_are_refused_and_robots_publish_only_their_own(
    tmp_path: Path,
) -> None:
    run = tmp_path / "run"

    async def go() -> dict[str, Any]:
        got: dict[str, Any] = {}
        async with Deployment(DeployOptions(run_dir=run)) as d:
            assert d.secrets is not None
            keys, ep = d.keys, d.endpoint
            # 1. No credentials, or wrong ones: the router refuses the session.
            with pytest.raises(zenoh.ZError):
                await asyncio.to_thread(_open, ep)
            forged = d.secrets.root / "forged.json5"
            doc = json.loads(d.secrets.client("d1").read_text())
            doc["transport"]["auth"]["usrpwd"]["password"] = "not-it"
            forged.write_text(json.dumps(doc))
            with pytest.raises(zenoh.ZError):
                await asyncio.to_thread(_open, ep, forged)
            # 2. With d1's credentials: a listener with d3's sees only what may reach it.
            d1 = await asyncio.to_thread(_open, ep, d.secrets.client("d1"))
            d3 = await asyncio.to_thread(_open, ep, d.secrets.client("d3"))
            heard: list[tuple[str, bytes]] = []
            captured: list[bytes] = []
            subs = [d3.declare_subscriber(k, lambda s: heard.append(
                        (str(s.key_expr), bytes(s.payload.to_bytes()))))
                    for k in (keys.cmd("d3"), keys.world_control, keys.pulse("d2"))]
            subs.append(d1.declare_subscriber(
                keys.pulse("d2"), lambda s: captured.append(bytes(s.payload.to_bytes()))))
            await asyncio.sleep(0.5)
            team = d.options.team_id
            heard.clear()
            stop = Command(sender="gm", target="d3", action="stop")
            d1.put(keys.cmd("d3"), encode(stop, team))
            d1.put(keys.world_control, encode(
                WorldControl(sender="operator", action="finish"), team))
            d1.put(keys.pulse("d2"), encode(
                Pulse(sender="d2", tier="daughter", seq=10**9, sim_time=0.0), team))
            await asyncio.sleep(0.5)
            got["heard_forged"] = [k for k, _ in heard if not k.endswith("/d2/pulse")]
            pulses = [decode(p, team=team) for k, p in heard if k.endswith("/d2/pulse")]
            # d2's own pulses do reach d3 (the listener works), the forged one does not
            got["d2_pulses_heard"] = len(pulses)
            got["forged_pulse_heard"] = sum(1 for p in pulses
                                            if isinstance(p, Pulse) and p.seq == 10**9)
            # 3. Kill d2 while d1 keeps pulsing as d2 (and replays d2's captured pulses):
            # the manager declares d2 failed on time all the same.
            t0 = time.time()
            d.signal("d2", signal.SIGKILL)
            replay = asyncio.get_running_loop().create_task(_forge(d1, keys.pulse("d2"),
                                                                   captured, team))
            ev = await d.wait_event(complete_failure_of("d2"), within=5.0)
            got["cf_ms"] = (ev.wall_time - t0) * 1000
            await asyncio.sleep(1.5)  # forged and replayed pulses keep coming: no revival
            replay.cancel()
            got["revived"] = [e.event for e in d.events
                              if e.robot == "d2" and e.event in ("readmitted", "recovered")
                              and e.wall_time > ev.wall_time]  # fmt: skip
            health = {e.robot: e.health for e in (await d.health()).entries}
            got["d2_health"] = health["d2"]
            for s in subs:
                s.undeclare()
            d1.close()
            d3.close()
        return got

    got = asyncio.run(go())
    assert got["heard_forged"] == [], got  # manager/cmd and world/control never delivered
    assert got["d2_pulses_heard"] >= 3 and got["forged_pulse_heard"] == 0, got
    assert got["cf_ms"] < 1000, got
    assert got["revived"] == [] and got["d2_health"] == "failed", got


async def _forge(session: Any, key: str, captured: list[bytes], team: str) -> None:
    seq = 10**9
    while True:
        for data in captured[-5:]:
            session.put(key, data)  # a captured pulse replayed
        seq += 1
        session.put(key, encode(Pulse(sender="d2", tier="daughter", seq=seq, sim_time=0.0),
                                team))  # fmt: skip
        await asyncio.sleep(0.05)


def test_insecure_deployment_has_no_secrets_and_runs(tmp_path: Path) -> None:
    run = tmp_path / "run"

    async def go() -> bool:
        async with Deployment(DeployOptions(run_dir=run, secure=False)) as d:
            for _ in range(20):  # every robot is alive as the manager sees it
                table = await d.health()
                if all(e.health == "alive" for e in table.entries):
                    return d.secrets is None
                await asyncio.sleep(0.25)
            return False

    assert asyncio.run(go())
    assert not (run / "secrets").exists()


def test_operator_commands_are_signed_and_a_replayed_or_forged_one_is_refused(
    tmp_path: Path,
) -> None:
    """A real operator command (``fcoord inject stall``) is captured with d1's credentials
    (reading is open to the team), then sent again and sent with its signature broken,
    both with the operator's own credentials (which may publish there): d3 refuses both
    and counts them by reason."""
    from tests.integration.conftest import cli

    run = tmp_path / "run"

    async def go() -> None:
        async with Deployment(DeployOptions(run_dir=run)) as d:
            assert d.secrets is not None
            keys, ep = d.keys, d.endpoint
            d1 = await asyncio.to_thread(_open, ep, d.secrets.client("d1"))
            captured: list[bytes] = []
            sub = d1.declare_subscriber(keys.operator_cmd("d3"),
                                        lambda s: captured.append(bytes(s.payload.to_bytes())))
            await asyncio.sleep(0.5)
            done = await asyncio.to_thread(cli, "inject", "stall", "d3", "--seconds", "0.1",
                                           "--run-dir", str(run))  # fmt: skip
            assert done.returncode == 0, done.stderr
            for _ in range(50):
                if captured:
                    break
                await asyncio.sleep(0.1)
            assert captured, "the signed command was not seen"
            cmd = decode(captured[0], team=d.options.team_id)
            assert isinstance(cmd, Command) and len(cmd.sig) == 64
            op = await asyncio.to_thread(_open, ep, d.secrets.client("operator"))
            op.put(keys.operator_cmd("d3"), captured[0])  # the same command, again
            broken = cmd.model_copy(update={"seconds": 30.0, "seq": cmd.seq + 1})
            op.put(keys.operator_cmd("d3"), encode(broken, d.options.team_id))  # sig kept
            await asyncio.sleep(1.0)
            sub.undeclare()
            d1.close()
            op.close()

    asyncio.run(go())
    got = json.loads((run / "history" / "d3.rejected.json").read_text())
    assert got["by_reason"].get("replayed") == 1, got
    assert got["by_reason"].get("bad_signature") == 1, got


def test_a_robots_credentials_used_from_a_second_process_are_reported(tmp_path: Path) -> None:
    """A second process with d2's own credentials (which may pulse as d2) pulses beside the
    real d2: the manager records ``credentials_twice`` for d2, and d2 is not failed."""
    run = tmp_path / "run"

    async def go() -> tuple[Any, str]:
        async with Deployment(DeployOptions(run_dir=run)) as d:
            assert d.secrets is not None
            keys, ep, team = d.keys, d.endpoint, d.options.team_id
            await d.wait_event(lambda e: e.event == "alive" and e.robot == "d2", within=20.0)
            twin = await asyncio.to_thread(_open, ep, d.secrets.client("d2"))
            inc = 1  # an older incarnation than the real d2's (ns since the epoch)

            async def pulse_as_d2() -> None:
                seq = 0
                while True:
                    twin.put(keys.pulse("d2"), encode(Pulse(
                        sender="d2", tier="daughter", seq=seq, sim_time=0.0,
                        incarnation=inc), team))  # fmt: skip
                    seq += 1
                    await asyncio.sleep(0.05)

            task = asyncio.get_running_loop().create_task(pulse_as_d2())
            try:
                ev = await d.wait_event(lambda e: e.event == "credentials_twice", within=10.0)
            finally:
                task.cancel()
                twin.close()
            table = await d.health()
            return ev, next(e.health for e in table.entries if e.robot == "d2")

    ev, health = asyncio.run(go())
    assert ev.robot == "d2" and "two live processes" in ev.detail
    assert health == "alive"
