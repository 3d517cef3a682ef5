"""Network partitions for real: hosts as network namespaces (deploy.netns), one Zenoh router
per host linked router-to-router, and a host's link cut with ``ip link set … down`` and
healed again while the team runs.  Checked from the events and the recorded history.

Needs root and iproute2's ``ip`` (CI has both); skipped elsewhere, saying what is missing.
"""

from __future__ import annotations

import asyncio
import csv
import itertools
import json
import os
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



_LISTENER = """
import sys, time
import zenoh
from protocol.runtime.session import zenoh_config
session = zenoh.open(zenoh_config("client", connect=(sys.argv[1],), lease_ms=1000))
subscriber = session.declare_subscriber("fcoordtest/far/**", lambda sample: None)
print("ready", flush=True)
time.sleep(3600)
"""

_TALKER = """
import sys, time
import zenoh
from protocol.runtime.session import zenoh_config
session = zenoh.open(zenoh_config("client", connect=(sys.argv[1],), lease_ms=1000))
near = session.declare_publisher("fcoordtest/near")
far = session.declare_publisher("fcoordtest/far/x")
i = 0
while True:
    near.put(bytes(2048))
    if i % 8 == 0:
        far.put(bytes(200))
    i += 1
    time.sleep(0.0025)
"""


def _silence_after_cuts(rx_threads: int, n_hosts: int = 6) -> float:
    """Host a's router with ``rx_threads`` receiving threads, and ``n_hosts`` other hosts,
    each with its router and a listener to ``fcoordtest/far/**``.  On host a, a talker
    process publishes 2 kB to ``fcoordtest/near`` at about 400 Hz (and a little to the
    far hosts, so data for them is always in flight) and this process subscribes to it.
    Every other host's link is cut at once and left cut: the longest silence (s) heard on
    host a, from one of its processes to another, over the 12 s in which the links expire
    and are closed."""
    import subprocess
    import sys

    import zenoh

    from deploy.launcher import free_port, port_open
    from protocol.runtime.session import zenoh_config

    names = "bcdefghij"[:n_hosts]
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    procs: list[subprocess.Popen[bytes]] = []

    def start(cmd: list[str], *, pipe: bool = False) -> subprocess.Popen[bytes]:
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE if pipe
                                      else subprocess.DEVNULL))  # fmt: skip
        return procs[-1]

    try:
        with Hosts.create(list(names)) as hosts:
            port = free_port()
            router = [sys.executable, "-m", "deploy.router", "--lease-ms", "1000",
                      "--rx-threads", str(rx_threads)]  # fmt: skip
            start([*router, "--listen", f"tcp/127.0.0.1:{port}",
                   *(x for n in names for x in ("--listen", f"tcp/{hosts[n].address}:{port}"))])
            deadline = time.monotonic() + 10
            while not port_open(port):
                assert time.monotonic() < deadline, "host a's router did not start"
                time.sleep(0.05)
            for n in names:
                here = f"tcp/127.0.0.1:{free_port()}"
                prefix = hosts[n].prefix()
                start([*prefix, *router, "--listen", here,
                       "--connect", f"tcp/{hosts[n].address}:{port}"])  # fmt: skip
                time.sleep(0.3)
                listener = start([*prefix, sys.executable, "-c", _LISTENER, here], pipe=True)
                assert listener.stdout is not None
                assert listener.stdout.readline().strip() == b"ready", f"listener on {n}"
                listener.stdout.close()
            session = zenoh.open(zenoh_config("client", connect=(f"tcp/127.0.0.1:{port}",),
                                              lease_ms=1000))  # fmt: skip
            heard: list[float] = []
            sub = session.declare_subscriber("fcoordtest/near",
                                             lambda _s: heard.append(time.monotonic()))
            start([sys.executable, "-c", _TALKER, f"tcp/127.0.0.1:{port}"])
            time.sleep(2.0)  # the far hosts' subscriptions have reached host a
            assert heard, "host a heard nothing from its own talker before the cuts"
            t0 = time.monotonic()
            for n in names:
                hosts.cut(n)
            time.sleep(12.0)
            times = [t0, *(t for t in heard if t >= t0), time.monotonic()]
            sub.undeclare()
            session.close()  # type: ignore[no-untyped-call]
            return max(b - a for a, b in itertools.pairwise(times))
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_links_dying_together_do_not_stop_the_routers_other_links() -> None:
    # Each link whose peer went silent blocks one of the router's receiving threads for up
    # to 10 s as Zenoh closes it (SO_LINGER; deploy.router.receiving_threads): with Zenoh's
    # 2 threads, six hosts cut at once silenced host a's own processes to each other too.
    # The control shows the fault is real here; deploy.router's default is the cure.
    from deploy.router import RX_THREADS

    stalled = _silence_after_cuts(rx_threads=2)
    assert stalled > 5.0, (
        f"with 2 receiving threads host a went silent for only {stalled:.2f} s: has Zenoh "
        "stopped blocking in close (eclipse-zenoh/zenoh#2718)? Then deploy.router's "
        "RX_THREADS is no longer needed")
    silent = _silence_after_cuts(rx_threads=RX_THREADS)
    assert silent < 1.0, f"host a's router forwarded nothing for {silent:.2f} s after six cuts"
