"""Pacing sim time against wall time: ``--speed 1`` (real time), ``--speed 20``, ``--speed max``.

The :class:`Pacer` never reads a clock itself: it is given a ``wall_clock`` function (seconds,
monotonic, e.g. ``time.monotonic`` in the server) and answers "how long should I sleep before
releasing sim time ``t``?".  It never tries to catch up more than ``max_lag_s`` of wall time:
if the world falls further behind (slow physics, a stalled barrier) it re-anchors.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

Speed = float | Literal["max"]


def parse_speed(text: str) -> Speed:
    """``"max"`` or a positive number (sim seconds per wall second); ``ValueError`` otherwise."""
    t = text.strip().lower()
    if t == "max":
        return "max"
    try:
        v = float(t)
    except ValueError as exc:
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}")
    return v


@dataclass(slots=True)
class Pacer:
    """Maps sim time to wall time at ``speed`` sim seconds per wall second."""

    speed: Speed
    wall_clock: Callable[[], float]
    max_lag_s: float = 1.0
    _wall0: float | None = None
    _sim0: float = 0.0

    def __post_init__(self) -> None:
        if self.speed != "max" and not (
            isinstance(self.speed, int | float) and math.isfinite(self.speed) and self.speed > 0
        ):
            raise ValueError(f"speed must be a positive number or 'max', got {self.speed!r}")
        if not self.max_lag_s >= 0:
            raise ValueError(f"max_lag_s must be >= 0 wall seconds, got {self.max_lag_s}")

    def start(self, sim_now: float) -> None:
        """Anchor: sim time ``sim_now`` corresponds to the wall clock's reading now."""
        self._wall0 = self.wall_clock()
        self._sim0 = sim_now

    def delay(self, sim_t: float) -> float:
        """Wall seconds to sleep before releasing sim time ``sim_t`` (0 at ``max`` speed)."""
        if self.speed == "max":
            return 0.0
        if self._wall0 is None:
            self.start(sim_t)
            return 0.0
        now = self.wall_clock()
        due = self._wall0 + (sim_t - self._sim0) / float(self.speed)
        wait = due - now
        if wait < -self.max_lag_s:
            # Too far behind: do not sprint to catch up; continue from here.
            self._wall0, self._sim0 = now, sim_t
            return 0.0
        return max(0.0, wait)
