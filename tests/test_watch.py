"""The live view's frames from hand-built team views, and the progress bar's silence."""

from __future__ import annotations

import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from deploy.cli import main
from deploy.cmd_watch import backfill
from deploy.observe import RobotView, TeamView
from deploy.progress import RunBar, eta_s, wanted
from deploy.watch import feed_lines, map_chars, render
from protocol.messages import Event, WorldPlan, WorldStatus, WorldTile


def _event(event: str, robot: str, sim_time: float, cause: str = "", detail: str = "") -> Event:
    return Event(sender="gm", event=event, robot=robot, cause=cause, wall_time=time.time(),
                 sim_time=sim_time, detail=detail, term=1)  # fmt: skip


def _view() -> TeamView:
    """A 9.6 m world (96 × 96 cells of 0.1 m): the left half known (a wall down its middle),
    the right half unknown; gm manages, d2 was killed and detected."""
    grid = np.full((96, 96), -1, dtype=np.int8)
    grid[:, :48] = 0
    grid[10:80, 20:24] = 100
    view = TeamView(
        team="t1", sim_time=123.5, manager="gm", term=1, grid=grid, resolution=0.1,
        map_sim_time=120.0, health_answered=True,
        world=WorldStatus(sender="world", state="running", step=40, sim_time=123.5,
                          coverage=0.47),
    )  # fmt: skip
    rows = [("gm", "grandmother", "manager", "alive", "", None),
            ("m1", "mother", "planner", "alive", "planner", 1.0),
            ("d1", "daughter", "explorer", "alive", "explorer", 0.92),
            ("d2", "daughter", "explorer", "failed", "", None),
            ("d3", "daughter", "spare", "alive", "", None)]  # fmt: skip
    for i, (name, tier, role, health, task, tes) in enumerate(rows):
        view.robots[name] = RobotView(
            name, tier, role, health, task, tes=tes, otes=tes, ts=1.0 if tes else None,
            x=1.0 + i, y=2.0 + i, heading=0.5, trail=[(1.0, 1.0), (1.0 + i, 2.0 + i)],
        )
    view.plans["m1"] = WorldPlan(sender="m1", sim_time=120.0, seq=4, resolution=0.1, tiles=(
        WorldTile(world=0, row0=0, col0=0, row1=48, col1=48, state="done"),
        WorldTile(world=3, row0=48, col0=48, row1=96, col1=96, state="open", explorer="d1"),
    ))  # fmt: skip
    view.events = [
        _event("alive", "d2", 0.0),
        _event("complete_failure", "d2", 100.2, cause="liveliness"),
        _event("failure_detected", "d2", 110.0, cause="CF", detail="explorer"),
        _event("reallocation", "d3", 110.0, cause="CF", detail="joined: assigned explorer"),
    ]
    return view


def _text(renderable: object, width: int = 120) -> str:
    console = Console(record=True, width=width, file=io.StringIO())
    console.print(renderable)
    return console.export_text()


def test_frame_shows_every_robot_the_failure_and_the_explored_share() -> None:
    view = _view()
    text = _text(render(view, width=120))
    for name in view.robots:
        assert name in text
    assert "failed" in text  # d2's health
    d1 = next(line for line in text.splitlines() if " d1 " in line)
    assert "W3" in d1  # the local world its planner says it explores
    assert "FAILURE" in text and "d2 CF: complete failure in explorer" in text
    assert "realloc" in text and "d3 (CF) joined: assigned explorer" in text
    # explored share: the manager map's known cells over the world's (half of 96 × 96)
    assert "50.0 %" in text and "46.1 of 92.2 m²" in text
    assert "manager gm (epoch 1)" in text and "world running" in text
    assert "alive" not in text.split("events")[1]  # bookkeeping events stay out of the feed


def test_frame_fits_a_narrow_terminal() -> None:
    text = _text(render(_view(), width=80), width=80)
    assert all(len(line) <= 80 for line in text.splitlines())
    assert "FAILURE" in text and "d3" in text


def test_no_feed_with_no_events_asked_for() -> None:
    text = _text(render(_view(), events=0))
    assert "events" not in text and "map at 120 s" in text


def test_the_end_and_a_lost_manager_are_said_plainly() -> None:
    view = _view()
    view.manager_gone = True
    assert "MANAGER GONE" in _text(render(view))
    view.ended = "no_manager"
    assert "RUN ENDED at 123.5 sim s: no_manager" in _text(render(view))


def test_a_view_before_anything_arrived() -> None:
    text = _text(render(TeamView(team="t1")))
    assert "waiting for the manager's health table" in text
    assert "no map yet" in text and "? %" in text and "no events yet" in text


def test_coarse_map_keeps_the_frame_and_places_robots() -> None:
    # 8 × 8 cells of 1 m, rows 0-3 known with an obstacle block top-left; rows 4-7 unknown
    grid = np.full((8, 8), -1, dtype=np.int8)
    grid[:4] = 0
    grid[0:2, 0:2] = 100
    chars = map_chars(grid, 1.0, [("A", 6.5, 0.5), ("B", 0.5, 6.5)], rows=4, cols=8)
    text = ["".join(c for c, _ in line) for line in chars]
    assert text == ["██    A ",  # a character is 2 cells tall, 1 wide; y down, x along
                    "        ",
                    "░░░░░░░░",
                    "B░░░░░░░"]  # fmt: skip
    assert len(map_chars(grid, 1.0, [], rows=2, cols=8)) == 2  # 4 × 2 cells a character


def test_alike_events_share_a_line() -> None:
    events = [_event("readmitted", r, 135.0, cause="pulse") for r in ("m1", "d1", "d2")]
    events.append(_event("suspect", "d1", 139.0, cause="pulse-late"))  # (not in the feed)
    events.append(_event("takeover", "gm2", 140.0, detail="epoch 2"))
    lines = [t.plain for t in feed_lines(events, limit=10)]
    assert len(lines) == 2
    assert "m1, d1, d2 (pulse)" in lines[0] and "TAKEOVER   gm2 epoch 2" in lines[1]
    assert [t.plain for t in feed_lines(events, limit=1)] == [lines[1]]  # newest last


def test_backfill_takes_what_happened_before_attaching(tmp_path: Path) -> None:
    before = _event("failure_detected", "d2", 110.0, cause="CF", detail="explorer")
    live = _event("reallocation", "d3", 110.0, cause="CF")
    path = tmp_path / "events.jsonl"
    supervisor = {"sender": "launcher", "event": "gm_restarted", "robot": "gm",
                  "sim_time": -1.0, "wall_time": 1.0}  # fmt: skip
    path.write_text("\n".join([before.model_dump_json(), json.dumps(supervisor),
                               live.model_dump_json()]) + "\n")  # fmt: skip
    view = TeamView(team="t1", events=[live])
    assert backfill(view, path) == 2
    assert [e.event for e in view.events] == ["failure_detected", "reallocation"]


def test_watch_of_a_run_that_is_not_running_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["watch", "--run-dir", str(tmp_path), "--once"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a run directory" in err
    (tmp_path / "agents.json").write_text(json.dumps({"launcher_pid": 2**22 + 7}))
    assert main(["watch", "--run-dir", str(tmp_path)]) == 2
    assert "is not running" in capsys.readouterr().err


# --- progress ---------------------------------------------------------------------------------
class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True

    def plain(self) -> str:
        return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", self.getvalue())


def test_bar_is_wanted_only_on_a_terminal_and_not_quiet() -> None:
    assert wanted(False, _Tty(), _Tty())
    assert not wanted(True, _Tty(), _Tty())
    assert not wanted(False, _Tty(), io.StringIO())  # stdout piped: no bar
    assert eta_s(done=3, resumed=1, total=6, elapsed_s=20.0) == pytest.approx(30.0)
    assert eta_s(done=1, resumed=1, total=6, elapsed_s=20.0) is None


def test_a_bar_not_wanted_writes_nothing_and_lines_go_to_stdout(
    capsys: pytest.CaptureFixture[str],
) -> None:
    stream = io.StringIO()
    with RunBar(3, "chaos", enabled=False, stream=stream) as bar:
        bar.advance(failed=True)
        bar.print("FAIL run 0")
    assert stream.getvalue() == ""
    assert capsys.readouterr().out == "FAIL run 0\n"


def test_a_bar_on_a_terminal_counts_runs_and_failures() -> None:
    stream = _Tty()
    with RunBar(3, "chaos", enabled=True, stream=stream) as bar:
        bar.advance()
        bar.advance(failed=True)
        bar.print("FAIL run 1 [x]")
        bar.advance()
    out = stream.plain()
    assert "chaos" in out and "3/3" in out and "failed 1" in out and "ETA" in out
    assert "FAIL run 1 [x]" in out and "[progress" not in out  # a line above the bar, no markup
    bar_lines = [ln for ln in out.splitlines() if "3/3" in ln]
    assert bar_lines and all(ln.startswith("chaos") for ln in bar_lines)


def _experiment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *extra: str) -> None:
    import deploy.cmd_experiment as cmd
    from tests.experiments.fakes import FakeRunner

    monkeypatch.setattr(cmd, "ForkRunner", lambda **_kw: FakeRunner())
    argv = ["experiment", "table1", "--seeds", "1", "--out", str(tmp_path / "exp"),
            "--configs", "1,5", "--densities", "0.05", "--world-size", "8",
            "--timeout-scale", "0.02", "--no-relative-ts", *extra]  # fmt: skip
    assert main(argv) == 0


def test_experiment_bar_silent_off_a_terminal_and_with_quiet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _experiment(tmp_path / "a", monkeypatch)  # capsys: neither stream is a terminal
    out, err = capsys.readouterr()
    assert "2 of 2 runs ok" in out and "2/2" not in err and "ETA" not in err
    tty = _Tty()
    monkeypatch.setattr("sys.stdout", tty)
    monkeypatch.setattr("sys.stderr", tty)
    _experiment(tmp_path / "b", monkeypatch)
    assert "2/2" in tty.plain() and "ETA" in tty.plain()
    quiet = _Tty()
    monkeypatch.setattr("sys.stdout", quiet)
    monkeypatch.setattr("sys.stderr", quiet)
    _experiment(tmp_path / "c", monkeypatch, "--quiet")
    assert "2 of 2 runs ok" in quiet.plain() and "ETA" not in quiet.plain()
