"""A real run seen with the field's tools: ``fcoord run --foxglove 0`` as its own process (a
real team over real Zenoh on 127.0.0.1), a WebSocket client on the live server while it runs,
then the run's ``run.mcap``, its replay and its map_server map read back.

One run (the small scenario of the integration tests, with d3 killed at 20 sim s) serves
every test of the module.
"""

from __future__ import annotations

import asyncio
import base64
import json
import re
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image

from deploy.driver import make_world
from deploy.scenario import parse_scenario
from deploy.viz.record import final_map, iter_messages, read_summary, recorded_world
from tests.integration.conftest import cli, small_scenario
from worldsim.files import load_team_map, load_world

pytestmark = pytest.mark.integration

KILL = '[[failures]]\nkind = "complete_failure"\nrobot = "d3"\nat_s = 20\n'
SIZE = 12.8
CELLS = 128


@dataclass
class Seen:
    """What the WebSocket client saw: serverInfo, the advertised channels, messages."""

    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id → advertise entry
    counts: dict[str, int] = field(default_factory=dict)  # topic → messages received
    first: dict[str, bytes] = field(default_factory=dict)  # topic → first payload
    log_times: list[int] = field(default_factory=list)


@dataclass
class LiveRun:
    out: Path
    returncode: int
    stdout: str
    stderr: str
    seen: Seen


async def _watch(url: str, seen: Seen) -> None:
    """Subscribe to every channel as it is advertised; count messages until the run ends
    (the server stops and the connection closes)."""
    subs: dict[int, str] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"],  # type: ignore[list-item]
                                  max_size=None) as ws:  # fmt: skip
        async for frame in ws:
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    seen.server_info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        seen.channels[ch["id"]] = ch
                        sub = len(subs) + 1
                        subs[sub] = ch["topic"]
                        new.append({"id": sub, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != 0x01:  # message data: opcode, subscription id, log time, payload
                continue
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = subs[sub]
            seen.counts[topic] = seen.counts.get(topic, 0) + 1
            seen.first.setdefault(topic, bytes(frame[13:]))
            seen.log_times.append(log_time)


async def _run(out: Path, toml: Path) -> LiveRun:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "deploy.cli", "run", str(toml), "--out", str(out), "--quiet",
        "--foxglove", "0", stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    seen = Seen()
    lines: list[str] = []
    try:
        async with asyncio.timeout(120):
            while True:
                line = (await proc.stdout.readline()).decode()
                assert line, f"the run ended before serving Foxglove: {lines}"
                lines.append(line)
                found = re.search(r"Foxglove: (ws://127\.0\.0\.1:\d+)", line)
                if found:
                    break
        watcher = asyncio.create_task(_watch(found.group(1), seen))
        async with asyncio.timeout(240):
            rest, err = await proc.communicate()
        try:
            async with asyncio.timeout(10):
                await watcher
        except (TimeoutError, websockets.ConnectionClosed):
            watcher.cancel()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    return LiveRun(out, proc.returncode or 0, "".join(lines) + rest.decode(), err.decode(), seen)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> LiveRun:
    tmp = tmp_path_factory.mktemp("live")
    toml = tmp / "small.toml"
    toml.write_text(small_scenario(KILL, size=SIZE), encoding="utf-8")
    run = asyncio.run(_run(tmp / "run", toml))
    assert run.returncode == 0, run.stdout + run.stderr
    return run


@pytest.mark.timeout(400)
def test_live_server_advertises_the_channels_and_sends_map_and_poses(live_run: LiveRun) -> None:
    seen = live_run.seen
    assert seen.server_info.get("op") == "serverInfo"
    topics = {ch["topic"]: ch for ch in seen.channels.values()}
    expected = {"/map": "foxglove.Grid", "/tf": "foxglove.FrameTransforms",
                "/robots": "foxglove.SceneUpdate", "/events": "foxglove.Log",
                "/health": "foxglove.Log", "/world": "foxglove.Log", "/team": "fcoord.Team",
                "/local_worlds": "foxglove.SceneUpdate"}
    for topic, schema in expected.items():
        assert topics[topic]["schemaName"] == schema, topic
    poses = [t for t in topics if t.startswith("/robots/") and t.endswith("/pose")]
    assert poses and all(topics[t]["schemaName"] == "foxglove.PoseInFrame" for t in poses)
    assert seen.counts.get("/map", 0) >= 1, seen.counts
    assert seen.counts.get("/local_worlds", 0) >= 1, seen.counts
    assert sum(seen.counts.get(t, 0) for t in poses) >= 1, seen.counts
    # The map as a Foxglove panel would read it: decoded with the advertised schema.
    ch = topics["/map"]
    map_schema = Schema(id=1, name=ch["schemaName"], encoding=ch["schemaEncoding"],
                    data=base64.b64decode(ch["schema"]))  # fmt: skip
    decode = DecoderFactory().decoder_for(ch["encoding"], map_schema)
    assert decode is not None
    grid = decode(seen.first["/map"])
    assert grid.column_count == CELLS and grid.frame_id == "map"
    assert len(grid.data) == CELLS * CELLS * grid.cell_stride
    assert [f.name for f in grid.fields] == ["occupancy", "bog", "shade"]


def test_recording_reads_back_with_the_final_map_of_the_run(live_run: LiveRun) -> None:
    out = live_run.out
    s = read_summary(out / "run.mcap")
    assert s.complete
    for topic, schema in {"/map": "foxglove.Grid", "/tf": "foxglove.FrameTransforms",
                          "/robots": "foxglove.SceneUpdate", "/events": "foxglove.Log",
                          "/health": "foxglove.Log", "/world": "foxglove.Log",
                          "/local_worlds": "foxglove.SceneUpdate"}.items():
        assert s.schemas.get(topic) == schema, (topic, s.counts, s.schemas)
    results = json.loads((out / "results.json").read_text())
    explorers = results["workers_employed_names"]["explorer"]
    for robot in explorers:
        assert s.schemas[f"/robots/{robot}/pose"] == "foxglove.PoseInFrame"
        assert s.counts[f"/robots/{robot}/pose"] > 0
        assert s.counts[f"/robots/{robot}/hits"] > 0
    assert s.counts["/map"] >= 2 and s.counts["/events"] > 0 and s.counts["/world"] >= 2
    assert 0.0 <= s.start_s <= s.end_s <= results["timing"]["sim_s"] + 1e-6
    assert (s.metadata["rows"], s.metadata["cols"]) == (str(CELLS), str(CELLS))
    m = final_map(out / "run.mcap")
    assert np.array_equal(m.states, np.load(out / "global_map.npy"))
    failures = [msg.message for _, _, msg in iter_messages(out / "run.mcap", ["/events"])
                if msg.name == "d3" and msg.message.startswith("failure_detected")]  # fmt: skip
    assert failures and failures[0].startswith("failure_detected CF")


def test_recording_shows_the_local_worlds_and_who_explored_them(live_run: LiveRun) -> None:
    """The planner's tiles cover the task area without overlap, and every explorer the run
    employed is drawn holding a local world at some point."""
    out = live_run.out
    results = json.loads((out / "results.json").read_text())
    explorers = set(results["workers_employed_names"]["explorer"])
    held: set[str] = set()
    updates = 0
    for _, _, update in iter_messages(out / "run.mcap", ["/local_worlds"]):
        updates += 1
        for entity in update.entities:
            assert entity.id.startswith("worlds/") and entity.frame_id == "map"
            assert len(entity.lines) == len(entity.texts) > 0
            area = 0.0
            for line in entity.lines:
                xs = [p.x for p in line.points]
                ys = [p.y for p in line.points]
                assert len(xs) == 4 and 0.0 <= min(xs) < max(xs) <= SIZE
                assert 0.0 <= min(ys) < max(ys) <= SIZE
                area += (max(xs) - min(xs) + 0.16) * (max(ys) - min(ys) + 0.16)  # inset back
            assert area == pytest.approx(SIZE * SIZE, rel=1e-6)
            for text in entity.texts:
                held |= set(text.text.split()) & explorers
    assert updates >= 2
    assert held == explorers, (held, explorers)


def test_replay_writes_a_gif_with_the_frames_asked_for(live_run: LiveRun) -> None:
    gif = live_run.out / "replay.gif"
    r = cli("replay", str(live_run.out), "--out", str(gif), "--frames", "6", "--fps", "3",
            "--size", "240")  # fmt: skip
    assert r.returncode == 0, r.stderr
    with Image.open(gif) as im:
        assert getattr(im, "n_frames", 1) == 6 and im.size == (240, 240)
    mp4 = live_run.out / "run.mp4"
    r = cli("replay", str(live_run.out), "--out", str(mp4), "--frames", "6", "--size", "240")
    assert r.returncode == 0, r.stderr
    assert mp4.stat().st_size > 1000


def test_final_map_as_map_server_pair_and_recorded_map_as_world(live_run: LiveRun) -> None:
    out = live_run.out
    states = np.load(out / "global_map.npy")
    back, meta = load_team_map(out / "global_map.yaml")
    assert np.array_equal(back, states) and meta.mode == "trinary"
    world = load_world(out / "global_map.yaml")
    assert np.array_equal(world.occupied, states != 0)
    from_recording = recorded_world(out / "run.mcap")
    assert np.array_equal(from_recording.occupied, world.occupied)
    assert from_recording.start == world.start
    # `fcoord run --world run.mcap` explores this world: the scenario's world file as the run
    sc = parse_scenario(small_scenario(size=SIZE), source="test")
    sc = sc.model_copy(update={"world": sc.world.model_copy(
        update={"file": str(out / "run.mcap")})})  # fmt: skip
    assert np.array_equal(make_world(sc, 3, None).occupied, world.occupied)
    r = cli("world", "info", str(out / "run.mcap"), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["map"]["source"] == "recording"
    assert info["map"]["known_pct"] == pytest.approx(100 * np.mean(states != -1), abs=1e-3)
