"""Superstep bookkeeping for the world (pure: no Zenoh, no asyncio, no clock).

The world releases, at each superstep, the agents that are *due*: their wake time has
come, a body event happened to them (path finished or blocked), or mail is waiting for
them.  It then waits for ``Done`` from each released agent that is still live, records
the mails each one sent, and moves sim time to the next moment anything is due — the
physics runs in between with no round trip to any agent.

Mail takes one ``quantum`` of sim time: a mail sent at step *k* (time *t*) is delivered
at the first superstep at or after *t + quantum* — or, if its sender marked it lazy
(:func:`protocol.bodies.wakes`), at the receiver's first release at or after then for any
other reason: lazy mail never causes a superstep by itself.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

EPS = 1e-9


@dataclass(slots=True)
class Slot:
    name: str
    live: bool = True
    ready: bool = False
    wake_at: float = 0.0  # first release at t = 0
    event: bool = False


@dataclass(slots=True)
class Scheduler:
    agents: tuple[str, ...]
    quantum: float = 0.1  # sim seconds a mail takes
    slots: dict[str, Slot] = field(default_factory=dict)
    # Per receiver, per sender: the seq after the last mail the sender numbered for it (its
    # high-water mark).  A release hands the receiver these marks, not the mails counted
    # since its last release, so a receiver that missed a release (cut off, stopped while
    # released) takes up the mails it missed instead of lagging behind the sender for ever.
    marks: dict[str, dict[str, int]] = field(default_factory=lambda: defaultdict(dict))
    urgent: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # mails that wake
    waiting: set[str] = field(default_factory=set)  # released, Done not yet received
    # Per receiver, the marks it has taken up to: those of its last release it answered.
    # A release names only the senders past them (a receiver that never answered is handed
    # the same marks again at its next release).
    taken: dict[str, dict[str, int]] = field(default_factory=dict)
    _handed: dict[str, dict[str, int]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.quantum <= 0:
            raise ValueError(f"quantum must be > 0 sim seconds, got {self.quantum}")
        self.slots = {a: Slot(a) for a in self.agents}

    # --- facts ----------------------------------------------------------------------------
    def ready(self, name: str) -> None:
        slot = self.slots.get(name)
        if slot is not None:
            slot.ready = True

    def vanish(self, name: str) -> None:
        """The agent's token went: it is not released or waited for until it is readmitted.

        Mail sent to it meanwhile still raises its senders' marks (see :meth:`done`), and
        the agent, once back, takes every mail up to them (recovered from the senders'
        outboxes, or lost for good).  Counting mail per release instead put a returning
        robot behind its manager's sequence, for ever, by the mails sent while it was away
        or handed to it in a release it never answered: each release then gave it the
        *previous* mails, and the Assign that made it an explorer or a planner again waited
        unread while it slept as a spare (2 of 5 chaos runs stalled)."""
        slot = self.slots.get(name)
        if slot is not None:
            slot.live = False
        self.waiting.discard(name)
        self._handed.pop(name, None)  # not answered: its next release hands them again

    def readmit(self, name: str) -> None:
        """A participant dropped from the barrier is back (a takeover named it): release it
        again once it has said it is ready."""
        slot = self.slots.get(name)
        if slot is not None:
            slot.live = True

    def body_event(self, name: str) -> None:
        slot = self.slots.get(name)
        if slot is not None:
            slot.event = True

    def done(
        self,
        name: str,
        sent: dict[str, int],
        wake_at: float | None,
        lazy: dict[str, int] | None = None,
        upto: dict[str, int] | None = None,
    ) -> None:
        """``name`` finished its release: it sent ``sent[to]`` mails to each peer, of which
        ``lazy[to]`` need not wake the peer, numbered up to ``upto[to]`` (exclusive; when
        not given, the mark moves on by the count)."""
        slot = self.slots.get(name)
        if slot is None or name not in self.waiting:
            return
        self.waiting.discard(name)
        self.taken[name] = self._handed.pop(name, self.taken.get(name, {}))
        slot.wake_at = math.inf if wake_at is None else wake_at
        for to, n in sent.items():
            target = self.slots.get(to)
            if target is None or n <= 0:  # (absent or not: counted for its return)
                continue
            box = self.marks[to]
            mark = (upto or {}).get(to, box.get(name, 0) + n)
            box[name] = max(box.get(name, 0), mark)
            waking = max(n - (lazy or {}).get(to, 0), 0)
            if waking:
                self.urgent[to] += waking

    # --- decisions ------------------------------------------------------------------------
    def live(self) -> list[str]:
        return sorted(n for n, s in self.slots.items() if s.live and s.ready)

    def due(self, now: float) -> list[str]:
        out = []
        for name in self.live():
            s = self.slots[name]
            if s.wake_at <= now + EPS or s.event or self.urgent.get(name):
                out.append(name)
        return out

    def release(self, name: str) -> dict[str, int]:
        """Mark ``name`` released; return, per sender whose mark moved past what ``name``
        took at its last answered release, the mark up to which it must take that sender's
        mails (``Tick.expect``)."""
        s = self.slots[name]
        s.event = False
        self.waiting.add(name)
        self.urgent.pop(name, None)
        marks = self.marks.get(name, {})
        self._handed[name] = dict(marks)
        base = self.taken.get(name, {})
        return {s: m for s, m in sorted(marks.items()) if m > base.get(s, 0)}

    def next_time(self, now: float) -> float:
        """When the next superstep happens (``inf``: nothing will ever be due)."""
        soonest = math.inf
        for name in self.live():
            s = self.slots[name]
            if s.event or self.urgent.get(name):
                soonest = min(soonest, now + self.quantum)
            elif s.wake_at > now + EPS:
                soonest = min(soonest, s.wake_at)
            else:
                soonest = min(soonest, now + self.quantum)
        return soonest


class WatchMasks:
    """One body's watch (``Watch`` on the wire): wake its agent when a line scan sees any
    ``seen`` cell, ends on an obstacle in any ``hit`` cell, or is taken from inside ``box``
    (``x0, y0, x1, y1`` metres, far edges excluded).  Cells are flat indices as
    little-endian int32 bytes; ones off the grid are ignored.  The masks are kept and
    reused: setting a watch marks its cells, clearing unmarks only those.
    """

    __slots__ = ("_box", "_hit", "_hit_mask", "_seen", "_seen_mask")

    def __init__(self, n_cells: int) -> None:
        self._seen_mask = np.zeros(n_cells, np.bool_)
        self._hit_mask = np.zeros(n_cells, np.bool_)
        self._seen = np.zeros(0, np.int64)
        self._hit = np.zeros(0, np.int64)
        self._box: tuple[float, float, float, float] | None = None

    @property
    def on(self) -> bool:
        return bool(self._seen.size or self._hit.size or self._box is not None)

    def set(
        self, seen: bytes, hit: bytes, box: tuple[float, float, float, float] | None
    ) -> None:
        """Replace the watch (an empty one is none)."""
        self.clear()
        self._seen = self._cells(seen)
        self._hit = self._cells(hit)
        self._seen_mask[self._seen] = True
        self._hit_mask[self._hit] = True
        self._box = box

    def _cells(self, raw: bytes) -> npt.NDArray[np.int64]:
        c = np.frombuffer(raw, dtype="<i4").astype(np.int64)
        return c[(c >= 0) & (c < self._seen_mask.size)]

    def clear(self) -> None:
        self._seen_mask[self._seen] = False
        self._hit_mask[self._hit] = False
        self._seen = self._hit = np.zeros(0, np.int64)
        self._box = None

    def fires(
        self, x: float, y: float, seen: npt.NDArray[np.int64], hit: npt.NDArray[np.int64]
    ) -> bool:
        """Does a scan from ``(x, y)`` that saw ``seen`` and hit ``hit`` (flat cells)?"""
        if self._box is not None:
            x0, y0, x1, y1 = self._box
            if x0 <= x < x1 and y0 <= y < y1:
                return True
        return bool(
            (self._seen.size and seen.size and self._seen_mask[seen].any())
            or (self._hit.size and hit.size and self._hit_mask[hit].any())
        )
