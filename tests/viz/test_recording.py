"""The publisher, the MCAP recording and the replay, fed by hand (no team): frames, layouts,
channels and counts, worked out by hand."""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from deploy.observe import TeamView
from deploy.viz import scene
from deploy.viz.publish import Geometry, Publisher
from deploy.viz.record import (
    Recorder,
    RecordingError,
    final_map,
    iter_messages,
    read_summary,
    recorded_world,
)
from deploy.viz.replay import ReplayError, ReplayOptions, parse_failure, replay
from protocol.mapgrid import encode_grid
from protocol.messages import Event, HealthEntry, HealthTable, MapSnapshot, RobotObs, Tick

ROWS, COLS, RES = 20, 30, 0.5  # a 15 m × 10 m world


def test_map_frame_is_ros_y_up_from_the_lower_left_corner() -> None:
    assert scene.to_map(1.0, 2.0, 10.0) == (1.0, 8.0)
    q = scene.yaw_quaternion(0.0)
    assert scene.nanos(1.5) == 1_500_000_000 and scene.nanos(-1.0) == 0
    pose = scene.pose_in_frame(1.0, 2.0, math.pi / 2, 10.0, 3.0)  # facing worldsim +y: south
    assert pose is not None and q is not None
    # cell (row 0, col 1) of a 2-row grid: centre x 1.5 * s, y (2 - 0.5) * s in the map frame
    pts = scene.cell_points(np.array([1], dtype="<i4").tobytes(), 3, 0.1, 0.2)
    assert np.allclose(pts, [[0.15, 0.15, 0.0]])
    with pytest.raises(ValueError, match="int32"):
        scene.cell_points(b"abc", 3, 0.1, 0.2)


def test_grid_rows_run_up_and_come_back() -> None:
    states = np.array([[-1, 0, 100], [0, 0, -1]], dtype=np.int8)
    bog = np.array([[0, 1, 0], [0, 0, 0]], dtype=np.bool_)
    msg = scene.grid_message(states, 0.1, 2.0, bog)
    assert msg is not None
    data = np.zeros((2, 3, 3), dtype=np.uint8)
    data[..., 0] = states.view(np.uint8)
    data[..., 1] = bog
    data[..., 2] = [[55, 30, 100], [0, 0, 55]]  # shade: unknown, bog, occupied; free, unknown
    raw = data[::-1].tobytes()  # the bottom row (worldsim row 1) first
    assert raw == msg.encode()[-len(raw):]  # (the Grid's data field ends its encoding)
    assert np.array_equal(scene.grid_values(raw, 3, 9, 3, 0), states)
    assert np.array_equal(scene.grid_values(raw, 3, 9, 3, 1) != 0, bog)
    with pytest.raises(ValueError, match="rows of"):
        scene.grid_values(raw[:-1], 3, 9, 3)


def _snapshot(t: float, states: np.ndarray, final: bool = False) -> MapSnapshot:
    return MapSnapshot(sender="gm", sim_time=t, seq=int(t), rows=ROWS, cols=COLS,
                       resolution=RES, cells=encode_grid(states), final=final)  # fmt: skip


def _feed(pub: Publisher) -> tuple[TeamView, np.ndarray]:
    """A little run: d1 drives east for 10 s, scanning; gm's map grows; d2 fails at 6 s."""
    view = TeamView(team="default")
    states = np.full((ROWS, COLS), -1, dtype=np.int8)
    for k in range(11):
        t = float(k)
        for name, y in (("d1", 2.0), ("d2", 8.0)):
            if name == "d2" and t > 6:
                continue
            hit = np.array([5 * COLS + k], dtype="<i4").tobytes()
            obs = RobotObs(x=1.0 + k, y=y, heading=0.0, moving=True, hit_cells=hit)
            robot = view.robot(name)
            robot.x, robot.y, robot.heading, robot.obs = obs.x, obs.y, obs.heading, obs
            robot.trail.append((obs.x, obs.y))
            view.sim_time = t
            pub("obs", view, Tick(sender="world", step=k, sim_time=t, obs=obs))
        if k % 5 == 0:
            states[:, : 3 * (k + 1)] = 0
            states[5, k] = 100
            snap = _snapshot(t, states, final=k == 10)
            view.grid, view.resolution, view.map_sim_time = states.copy(), RES, t
            pub("map", view, snap)
    view.robot("d2").health = "failed"
    table = HealthTable(sender="gm", sim_time=7.0, entries=(
        HealthEntry(robot="d1", tier="daughter", health="alive", role="explorer"),
        HealthEntry(robot="d2", tier="daughter", health="failed", role="explorer")))  # fmt: skip
    pub("health", view, table)
    ev = Event(sender="gm", event="failure_detected", robot="d2", cause="CF",
               wall_time=time.time(), sim_time=6.5, detail="explorer")  # fmt: skip
    view.events.append(ev)
    pub("event", view, ev)
    return view, states


@pytest.fixture
def recording(tmp_path: Path) -> tuple[Path, np.ndarray]:
    path = tmp_path / "run.mcap"
    meta = {"scenario": "hand", "rows": str(ROWS), "cols": str(COLS), "resolution": str(RES),
            "start_x": "2.0", "start_y": "2.0", "start_radius": "0.5"}  # fmt: skip
    with Recorder(path, meta) as rec:
        pub = Publisher(Geometry(ROWS, COLS, RES), [rec.channels], trail_period_s=5.0)
        _, states = _feed(pub)
    return path, states


def test_recording_holds_every_channel_with_its_schema_and_count(
    recording: tuple[Path, np.ndarray],
) -> None:
    path, states = recording
    s = read_summary(path)
    assert s.complete and s.metadata["scenario"] == "hand"
    assert s.schemas == {
        "/map": "foxglove.Grid", "/tf": "foxglove.FrameTransforms",
        "/robots": "foxglove.SceneUpdate", "/events": "foxglove.Log",
        "/health": "foxglove.Log", "/team": "fcoord.Team",  # (/world: no message, no channel)
        "/robots/d1/pose": "foxglove.PoseInFrame", "/robots/d2/pose": "foxglove.PoseInFrame",
        "/robots/d1/hits": "foxglove.PointCloud", "/robots/d2/hits": "foxglove.PointCloud",
    }  # fmt: skip
    obs = 11 + 7  # d1 at 0..10 s, d2 at 0..6 s
    trails = 2  # at 1 s (the first with two points on a trail), then 5 sim s on: 6 s
    assert s.counts == {
        "/map": 3, "/tf": obs, "/robots": obs + trails, "/events": 1, "/health": 2,
        "/team": 1, "/robots/d1/pose": 11, "/robots/d2/pose": 7,
        "/robots/d1/hits": 11, "/robots/d2/hits": 7,
    }  # fmt: skip
    assert (s.start_s, s.end_s) == (0.0, 10.0)
    m = final_map(path)
    assert m.sim_time == 10.0 and m.resolution == RES and np.array_equal(m.states, states)
    poses = [(t, msg.pose.position.x, msg.pose.position.y)
             for _, t, msg in iter_messages(path, ["/robots/d1/pose"])]  # fmt: skip
    assert poses[3] == (3_000_000_000, 4.0, ROWS * RES - 2.0)  # y up in the map frame
    logs = [(msg.name, msg.message) for _, _, msg in iter_messages(path, ["/events"])]
    assert logs == [("d2", "failure_detected CF: explorer")]


def test_every_channel_reads_back_json_ones_as_bytes(
    recording: tuple[Path, np.ndarray],
) -> None:
    """All topics at once, from a file with a summary: the JSON ``/team`` channel comes
    back as bytes beside the protobuf ones (mcap's decoded reader raised
    DecoderNotFoundError on it)."""
    path, _ = recording
    msgs = list(iter_messages(path, None))
    assert len(msgs) == sum(read_summary(path).counts.values())
    team = [m for topic, _, m in msgs if topic == "/team"]
    assert len(team) == 1 and isinstance(team[0], bytes) and "robots" in json.loads(team[0])
    times = [t for _, t, _ in msgs]
    assert times == sorted(times)


def test_recorded_world_is_the_final_map_with_unknown_blocked(
    recording: tuple[Path, np.ndarray],
) -> None:
    path, states = recording
    w = recorded_world(path)
    assert (w.rows, w.cols, w.cell_size, w.start) == (ROWS, COLS, RES, (2.0, 2.0))
    assert np.array_equal(w.occupied, states != 0)


def test_a_recording_cut_short_is_read_up_to_its_last_flush(tmp_path: Path) -> None:
    """A SIGKILL leaves no summary: what was flushed is still read (a scan)."""
    path, cut = tmp_path / "run.mcap", tmp_path / "cut.mcap"
    with Recorder(path, {"scenario": "cut"}) as rec:
        pub = Publisher(Geometry(ROWS, COLS, RES), [rec.channels])
        _, states = _feed(pub)
        rec.flush()
        cut.write_bytes(path.read_bytes())  # the file as a hard exit would leave it
        view = TeamView(team="default")
        view.grid, view.resolution = np.zeros_like(states), RES
        pub("map", view, _snapshot(11.0, np.zeros_like(states)))  # after the flush: lost
    s, whole = read_summary(cut), read_summary(path)
    assert not s.complete and whole.complete and s.metadata["scenario"] == "cut"
    assert s.counts == {**whole.counts, "/map": whole.counts["/map"] - 1}
    m = final_map(cut)
    assert m.sim_time == 10.0 and np.array_equal(m.states, states)
    with pytest.raises(RecordingError, match="no such recording"):
        read_summary(tmp_path / "none.mcap")
    (tmp_path / "text.mcap").write_text("not a recording\n" * 10)
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_summary(tmp_path / "text.mcap")


def test_replay_gif_has_the_frames_asked_for(
    recording: tuple[Path, np.ndarray], tmp_path: Path
) -> None:
    path, _ = recording
    out = tmp_path / "v" / "run.gif"
    n = replay(path, ReplayOptions(out=out, fps=4, frames=7, size_px=200))
    assert n == 7 and out.stat().st_size > 1000
    with Image.open(out) as im:
        assert getattr(im, "n_frames", 1) == 7 and im.size == (200, 200)
        assert im.info["duration"] == 250  # ms per frame at 4 fps


def test_replay_mp4_has_the_frames_asked_for(
    recording: tuple[Path, np.ndarray], tmp_path: Path
) -> None:
    """MP4 through ffmpeg (the PATH's, else imageio-ffmpeg's static build): the frame count
    and duration ffmpeg reads back are the options'."""
    import imageio_ffmpeg

    path, _ = recording
    out = tmp_path / "run.mp4"
    n = replay(path, ReplayOptions(out=out, fps=5, frames=10, size_px=200))
    assert n == 10 and out.stat().st_size > 1000
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 10 and seconds == pytest.approx(2.0, abs=0.05)


def test_replay_options_and_failures_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ReplayError, match=r"\.gif or \.mp4"):
        ReplayOptions(out=tmp_path / "x.avi")
    with pytest.raises(ReplayError, match="frames"):
        ReplayOptions(out=tmp_path / "x.gif", frames=0)
    assert parse_failure("d2", "failure_detected PP: explorer", 3.0) is not None
    assert parse_failure("gm", "manager_failed liveliness", 3.0) is not None
    assert parse_failure("gm", "roles: {}", 3.0) is None


async def test_live_server_sends_the_last_map_to_a_late_subscriber() -> None:
    """Only what is logged after a subscribe reaches a client, so the server resends the
    map (it changes every few sim seconds) to whoever subscribes to /map."""
    import json as _json

    import websockets

    from deploy.viz.foxglove_live import LiveServer

    pub = Publisher(Geometry(ROWS, COLS, RES))
    live = LiveServer(pub, port=0)
    try:
        view = TeamView(team="default")
        states = np.zeros((ROWS, COLS), dtype=np.int8)
        view.grid, view.resolution = states, RES
        pub("map", view, _snapshot(5.0, states))  # before anyone listens
        url = f"ws://127.0.0.1:{live.port}"
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:  # type: ignore[list-item]
            frames = [_json.loads(await ws.recv()) for _ in range(2)]
            assert [f["op"] for f in frames] == ["serverInfo", "advertise"]
            ids = {c["topic"]: c["id"] for c in frames[1]["channels"]}
            await ws.send(_json.dumps({"op": "subscribe",
                                       "subscriptions": [{"id": 7, "channelId": ids["/map"]}]}))
            async with asyncio.timeout(5):
                while isinstance(data := await ws.recv(), str):
                    pass
            assert data[0] == 1 and data[1:5] == (7).to_bytes(4, "little")
            assert int.from_bytes(data[5:13], "little") == 5_000_000_000  # log time: sim time
    finally:
        live.stop()
