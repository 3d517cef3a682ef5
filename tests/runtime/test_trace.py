"""Superstep trace points (protocol.runtime.trace), the hops joined from them
(deploy.hops), and the stepper's release: where its brain steps, and the order it
publishes an answer in."""

from __future__ import annotations

import asyncio
import os
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from deploy.hops import CHAIN, HOPS, WORLD_WIDE, TraceError, read_points, superstep_hops
from protocol.bodies import PatchAck
from protocol.brain import Brain, StepInput, StepOutput
from protocol.keys import Keys
from protocol.messages import Done, Mail, Message, Tick
from protocol.runtime import trace
from protocol.runtime.stepping import Stepper
from protocol.superstep import StepBook


@pytest.fixture(autouse=True)
def _fresh_trace(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.delenv(trace.ENV, raising=False)
    trace.reset()
    yield
    trace.reset()


def test_points_are_not_written_unless_a_directory_is_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    trace.point("w_release", 1)
    assert list(tmp_path.rglob("*.trace")) == []


def test_points_are_written_one_line_each_into_this_processes_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(trace.ENV, str(tmp_path / "t"))
    trace.point("w_release", 3)
    trace.point("w_tick", 3, "d1")
    lines = (tmp_path / "t" / f"{os.getpid()}.trace").read_text().splitlines()
    assert [x.split()[1:] for x in lines] == [["w_release", "3", "-"], ["w_tick", "3", "d1"]]
    first, second = (int(x.split()[0]) for x in lines)
    assert 0 < first <= second
    assert read_points(tmp_path / "t") == {("w_release", 3, ""): first,
                                           ("w_tick", 3, "d1"): second}  # fmt: skip




def _write(path: Path, rows: list[tuple[int, str, int, str]]) -> None:
    path.write_text("".join(f"{ns} {p} {s} {r or '-'}\n" for ns, p, s, r in rows))


MS = 1_000_000  # ns


def _chain(t: int, step: int, robot: str) -> list[tuple[int, str, int, str]]:
    """A whole chain from ``t`` (ns): each point 1 ms after the one before, but the
    brain's (the 5th hop), 10 ms."""
    return [(t + k * MS + (9 * MS if k > CHAIN.index("a_brain") else 0), p, step,
             "" if p in WORLD_WIDE else robot) for k, p in enumerate(CHAIN)]  # fmt: skip


def test_hops_of_a_release_are_split_along_the_robot_answering_last(tmp_path: Path) -> None:
    world: list[tuple[int, str, int, str]] = []
    robot: list[tuple[int, str, int, str]] = []
    t = 1000 * MS
    last = (len(CHAIN) - 1) + 9  # ms: the last point of a chain (w_cmds)
    # Superstep 1 releases d1 alone; physics to 100 ms.
    for row in _chain(t, 1, "d1"):
        (world if row[1].startswith("w_") else robot).append(row)
    robot.append((t + 50 * MS, "a_tick", 1, "d1"))  # a repeated tick: the first pass counts
    # Superstep 2 releases d1 and d2 (100 ms after 1 started) and lasts 400 ms; d1 answers
    # at 105 ms, d2 (whose chain the split follows) at 118.
    for row in _chain(t + 100 * MS, 2, "d2"):
        (world if row[1].startswith("w_") else robot).append(row)
    world += [(t + 101 * MS, "w_tick", 2, "d1"), (t + 105 * MS, "w_done", 2, "d1")]
    # Superstep 3 releases gm, fenced (no a_ready nor Done): timed, not split.  4 is last.
    world += [(t + 500 * MS, "w_release", 3, ""), (t + 501 * MS, "w_tick", 3, "gm"),
              (t + 900 * MS, "w_release", 4, ""), (t + 901 * MS, "w_tick", 4, "d1")]  # fmt: skip
    robot += [(t + 503 * MS, "a_tick", 3, "gm"), (t + 504 * MS, "a_release", 3, "gm")]
    _write(tmp_path / "1.trace", world)
    _write(tmp_path / "2.trace", robot)

    h = superstep_hops(read_points(tmp_path))
    assert h["single_release_supersteps"] == 2  # 1 and 3 (4, the last, has no end)
    assert h["multi_release_supersteps"] == 1
    assert h["single_release_wall_s"] == 0.1 + 0.4
    assert h["multi_release_wall_s"] == 0.4
    assert h["split"] == 1
    us = h["median_us"]
    assert list(us) == [name for name, _, _ in HOPS]
    assert us["brain"] == 10_000.0
    assert us["tick_transit"] == 1000.0  # not 49 ms: the repeated tick is not the first pass
    assert us["physics"] == (100 - last) * 1000.0
    assert sum(us.values()) == 100_000.0
    assert h["median_total_us"] == 100_000.0
    assert h["by_robot"] == {}  # fewer than MIN_PER_ROBOT single releases each
    multi = h["multi"]
    assert multi["split"] == 1 and multi["last_robot"] == {"d2": 1}
    assert multi["median_us"]["brain"] == 10_000.0
    assert multi["median_us"]["physics"] == (400 - last) * 1000.0
    assert sum(multi["median_us"].values()) == multi["median_total_us"] == 400_000.0


def test_a_shared_superstep_is_not_split_while_a_robot_has_not_answered(
    tmp_path: Path,
) -> None:
    t = 1000 * MS  # d2 answers, d1 was released (its tick) but has not
    rows = [*_chain(t, 1, "d2"), (t + 1 * MS, "w_tick", 1, "d1"),
            (t + 900 * MS, "w_release", 2, "")]
    _write(tmp_path / "1.trace", rows)
    h = superstep_hops(read_points(tmp_path))
    assert h["multi_release_supersteps"] == 1 and h["multi_release_wall_s"] == 0.9
    assert h["multi"]["split"] == 0 and h["multi"]["median_total_us"] is None


def test_a_malformed_trace_line_is_named_by_file_and_line(tmp_path: Path) -> None:
    (tmp_path / "7.trace").write_text("1 w_release 1 -\n2 w_tick one d1\n")
    with pytest.raises(TraceError, match=r"7\.trace:2: "):
        read_points(tmp_path)


class _Recorder:
    """A runtime's publishing face that records what was published, and what the
    stepper's outbox held at each put (a unit test of the shell, not of Zenoh)."""

    def __init__(self, stepper: Stepper) -> None:
        self.name = "d1"
        self.keys = Keys("t")
        self.config = SimpleNamespace(signing=None)
        self.sim_time = 0.0
        self.stepper = stepper
        self.puts: list[tuple[str, Message, int]] = []

    def publish(self, key: str, message: Message) -> None:
        held = sum(len(v) for v in self.stepper._outbox.values())
        self.puts.append((key, message, held))


class _Still(Brain):
    def step(self, inp: StepInput) -> StepOutput:
        return StepOutput()


def test_an_answer_publishes_its_done_first_with_every_mail_already_kept() -> None:
    stepper = Stepper(_Still())
    book = stepper.book = StepBook("d1")
    rt = _Recorder(stepper)
    tick = Tick(sender="world", step=4, sim_time=2.0)
    book.on_tick(tick)
    book.answer(tick, StepOutput(mails=(("gm", PatchAck(seq=1)), ("m1", PatchAck(seq=2)))))
    stepper._publish(rt)  # type: ignore[arg-type]
    kinds = [type(m) for _, m, _ in rt.puts]
    assert kinds == [Done, Mail, Mail]
    assert rt.puts[0][0] == rt.keys.act("d1")
    assert rt.puts[0][2] == 2  # both mails were in the outbox when the Done went out
    assert [m.to for _, m, _ in rt.puts[1:]] == ["gm", "m1"]  # type: ignore[attr-defined]


class _Timed(Brain):
    """Sleeps the given wall seconds per step, recording the thread each step ran on."""

    def __init__(self, waits: list[float]) -> None:
        self.waits = waits
        self.threads: list[bool] = []  # True: the event loop's (main) thread

    def step(self, inp: StepInput) -> StepOutput:
        self.threads.append(threading.current_thread() is threading.main_thread())
        time.sleep(self.waits[len(self.threads) - 1])
        return StepOutput()


def _release_all(stepper: Stepper, steps: int) -> None:
    async def go() -> None:
        book = stepper.book = StepBook("d1")
        rt = _Recorder(stepper)
        for k in range(1, steps + 1):
            tick = Tick(sender="world", step=k, sim_time=float(k))
            book.on_tick(tick)
            await stepper._release(rt, book, tick)  # type: ignore[arg-type]
        assert [type(m) for _, m, _ in rt.puts] == [Done] * steps

    asyncio.run(go())


def test_a_short_step_runs_on_the_event_loop_and_one_after_a_long_step_in_the_thread() -> None:
    # first: in the thread (nothing known yet); then inline while the one before was short;
    # the long 4th still inline (its predecessor was short); the 5th in the thread after it
    brain = _Timed([0.0, 0.0, 0.0, 0.08, 0.0, 0.0])
    stepper = Stepper(brain, inline_under=0.04)
    _release_all(stepper, 6)
    assert brain.threads == [False, True, True, True, False, True]
    assert stepper.threaded == 2 and stepper.releases == 6


def test_a_stepper_told_not_to_use_the_thread_steps_inline_always() -> None:
    brain = _Timed([0.0, 0.08, 0.0])
    stepper = Stepper(brain, in_thread=False, inline_under=0.04)
    _release_all(stepper, 3)
    assert brain.threads == [True, True, True]
    assert stepper.threaded == 0


class _Mailer(Brain):
    def step(self, inp: StepInput) -> StepOutput:
        return StepOutput(mails=(("d1", PatchAck(seq=1)),))


def test_a_fenced_manager_answers_its_release_with_a_done_and_nothing_else() -> None:
    # before_publish False (fenced by a newer epoch): no mail goes out, but the Done does,
    # or the world's barrier waits 30 s for it before dropping the robot (a chaos run)
    async def fenced(inp: StepInput, out: StepOutput) -> bool:
        return False

    async def go() -> list[tuple[str, Message, int]]:
        stepper = Stepper(_Mailer(), before_publish=fenced)
        book = stepper.book = StepBook("gm")
        rt = _Recorder(stepper)
        tick = Tick(sender="world", step=1, sim_time=1.0)
        book.on_tick(tick)
        await stepper._release(rt, book, tick)  # type: ignore[arg-type]
        return rt.puts

    puts = asyncio.run(go())
    assert [type(m) for _, m, _ in puts] == [Done]
    done = puts[0][1]
    assert isinstance(done, Done) and not done.commands
