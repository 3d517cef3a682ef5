"""The world's superstep bookkeeping: who is due, and when mail is delivered."""

from __future__ import annotations

import math

import numpy as np

from protocol.bodies import (
    Achievement,
    AreaAssign,
    ExplorerState,
    Patch,
    PatchAck,
    Progress,
    TaskScores,
    wakes,
)
from worldsim.schedule import Scheduler, WatchMasks


def started(*names: str) -> Scheduler:
    s = Scheduler(names, quantum=0.5)
    for n in names:
        s.ready(n)
    for n in s.due(0.0):
        answer(s, n)  # sleep until something happens
    return s


def answer(
    s: Scheduler,
    name: str,
    sent: dict[str, int] | None = None,
    wake_at: float | None = None,
    lazy: dict[str, int] | None = None,
) -> None:
    """Release ``name`` and record its Done."""
    s.release(name)
    s.done(name, sent or {}, wake_at=wake_at, lazy=lazy)


def test_waking_mail_makes_its_receiver_due_one_quantum_later() -> None:
    s = started("a", "b")
    answer(s, "a", {"b": 2})
    assert s.next_time(1.0) == 1.5
    assert s.due(1.5) == ["b"]
    assert s.release("b") == {"a": 2}


def test_lazy_mail_waits_for_the_receivers_next_release() -> None:
    s = started("a", "b")
    answer(s, "a", {"b": 3}, lazy={"b": 3})
    assert s.due(1.5) == []
    assert s.next_time(1.5) == math.inf  # nothing would ever wake b
    # b wakes for its own reasons later, or for a waking mail: then it gets everything.
    answer(s, "a", {"b": 1})
    assert s.due(2.0) == ["b"]
    assert s.release("b") == {"a": 4}
    assert s.due(2.5) == []


def test_lazy_mail_rides_along_with_a_wake_time() -> None:
    s = started("a", "b")
    answer(s, "b", wake_at=10.0)
    answer(s, "a", {"b": 2}, lazy={"b": 2})
    assert s.next_time(1.0) == 10.0
    assert s.due(10.0) == ["b"]
    assert s.release("b") == {"a": 2}


def test_a_lazy_count_above_the_sent_count_cannot_hide_waking_mail() -> None:
    s = started("a", "b")
    answer(s, "a", {"b": 1}, lazy={"b": 5})  # nonsense: treated as all lazy
    assert s.due(1.0) == []
    answer(s, "a", {"b": 2}, lazy={"b": 1})
    assert s.due(1.0) == ["b"]


def test_mail_to_an_absent_agent_is_counted_for_its_return() -> None:
    """b is out of the barrier (cut off) while a mails it: b is not released meanwhile,
    and once readmitted it is released with every mail a numbered for it — so its
    per-sender floor stays in step with a's sequence (chaos: a robot back from a cut link
    was otherwise 3 mails behind its manager for the rest of the run)."""
    s = started("a", "b")
    answer(s, "a", {"b": 1})
    s.vanish("b")
    assert s.due(1.0) == []  # b's waking mail does not release it while it is away
    answer(s, "a", {"b": 2}, lazy={"b": 1})
    assert "b" not in s.due(2.0)
    s.readmit("b")
    assert "b" in s.due(2.0)
    assert s.release("b") == {"a": 3}


def test_which_mails_wake() -> None:
    assert wakes(AreaAssign(epoch=1, local_world=0))
    assert wakes(ExplorerState(local_world=0, done=True, x=0.0, y=0.0))
    assert wakes(Progress(unexplored_local_worlds=0, bog_local_worlds=0, finished=True))
    assert not wakes(Progress(unexplored_local_worlds=3, bog_local_worlds=0))
    assert not wakes(PatchAck(seq=1))
    assert not wakes(Patch(seq=1, cells=b"", states=b""))
    assert not wakes(Achievement(interval=1, t0=0.0, t1=10.0, entries=()))
    assert not wakes(TaskScores(epoch=1, scores={"d1": 0.5}))


def test_an_explorer_state_wakes_its_planner_only_when_it_asks_for_a_world() -> None:
    def state(world: int, done: bool, periodic: bool = False) -> ExplorerState:
        return ExplorerState(local_world=world, done=done, x=0.0, y=0.0, periodic=periodic)

    assert wakes(state(3, done=True))  # finished its world
    assert wakes(state(-1, done=False))  # has none
    assert not wakes(state(3, done=False))  # took the world it was given
    # the same, repeated at a T_m boundary: the planner looks again at its own boundary
    assert not wakes(state(3, done=True, periodic=True))
    assert not wakes(state(-1, done=False, periodic=True))


# -- a body's watch, as the world server keeps it ------------------------------------------------


def test_a_watch_fires_on_its_box_its_seen_cells_and_its_hit_cells_only() -> None:
    n = 100
    w = WatchMasks(n)
    none = np.zeros(0, np.int64)

    def cells(*c: int) -> np.ndarray:
        return np.asarray(c, dtype=np.int64)

    def raw(*c: int) -> bytes:
        return cells(*c).astype("<i4").tobytes()

    assert not w.fires(0.5, 0.5, cells(1, 2), cells(3))  # no watch yet
    w.set(raw(7), raw(20, 21), (2.0, 2.0, 3.0, 3.0))
    assert not w.fires(0.5, 0.5, cells(1, 2, 20), cells(3))  # 20 seen, but not hit
    assert w.fires(0.5, 0.5, cells(7), none)  # the goal seen
    assert w.fires(0.5, 0.5, cells(21), cells(21))  # an obstacle on the path
    assert w.fires(2.5, 2.9, none, none)  # inside the box
    assert not w.fires(3.0, 2.5, none, none)  # the box's far edges are outside
    # A new watch replaces the old one entirely; clearing leaves nothing behind.
    w.set(raw(9), b"", None)
    assert not w.fires(2.5, 2.5, cells(7), cells(21))
    assert w.fires(0.0, 0.0, cells(9), none)
    w.clear()
    assert not w.fires(0.0, 0.0, cells(9), none)
    assert not w.on and not w._seen_mask.any() and not w._hit_mask.any()
    # Cells off the grid are ignored, not an error.
    w.set(raw(-1, 10_000, 5), b"", None)
    assert w.fires(0.0, 0.0, cells(5), none)


def test_a_release_names_only_senders_past_what_was_taken_and_repeats_unanswered_ones() -> None:
    s = started("a", "b", "c")
    answer(s, "a", {"c": 2})
    answer(s, "b", {"c": 1})
    assert s.release("c") == {"a": 2, "b": 1}
    s.done("c", {}, wake_at=None)
    answer(s, "a", {"c": 1})
    assert s.release("c") == {"a": 3}  # b sent nothing new
    s.vanish("c")  # ... and c never answered that release
    s.readmit("c")
    assert s.release("c") == {"a": 3}  # handed again
