"""Whether this process may spend CPU on work nobody waits for, without taking it from
anyone: a standby stepping its replica (agents.tiers.grandmother) does it only then.

Two readings over the wall time since the last probe: this process's own CPU (other
agents hosted here, the world — they share our one thread) and, on Linux, the machine's
idle time from ``/proc/stat`` (other processes of the team on the same cores).  Wall time
and CPU time, never simulated time: what it decides is *when* a cache is filled, never
what any robot decides (DESIGN.md principle 5).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

PROC_STAT = Path("/proc/stat")
CLOCK_TICKS = float(os.sysconf("SC_CLK_TCK")) if hasattr(os, "sysconf") else 100.0
"""/proc/stat's ticks per second (fixed for the kernel: read once, not per probe)."""


def machine_times(path: Path = PROC_STAT) -> tuple[float, float] | None:
    """(idle, total) CPU seconds of the whole machine since boot, or None where the
    kernel does not say (not Linux, no /proc)."""
    try:
        with path.open("rb") as f:
            first = f.readline().split()
    except OSError:
        return None
    if len(first) < 5 or first[0] != b"cpu":
        return None
    try:
        ticks = [int(x) for x in first[1:9]]  # user nice system idle iowait irq softirq steal
    except ValueError:
        return None
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)
    return idle / CLOCK_TICKS, sum(ticks) / CLOCK_TICKS


@dataclass(slots=True)
class CpuProbe:
    """``spare()``: True when, since the last call, this process used less than
    ``own_busy`` of a core and the machine had at least ``free_cores`` idle."""

    own_busy: float = 0.5
    free_cores: float = 0.5
    wall: Callable[[], float] = time.monotonic
    own: Callable[[], float] = time.process_time
    machine: Callable[[], tuple[float, float] | None] = machine_times
    cores: int = field(default_factory=lambda: os.cpu_count() or 1)
    _last: tuple[float, float, tuple[float, float] | None] | None = None

    def reset(self) -> None:
        """Start the next window now (after work of our own that should not count)."""
        self._last = (self.wall(), self.own(), self.machine())

    def spare(self) -> bool:
        """Whether the window since the last call (or :meth:`reset`) had CPU to spare; the
        first call only starts a window and says False."""
        now = (self.wall(), self.own(), self.machine())
        last, self._last = self._last, now
        if last is None:
            return False
        dt = now[0] - last[0]
        if dt <= 0:
            return False
        if (now[1] - last[1]) / dt >= self.own_busy:
            return False
        if now[2] is None or last[2] is None:
            return True  # the machine does not say: our own process is all we know
        idle, total = now[2][0] - last[2][0], now[2][1] - last[2][1]
        if total <= 0:
            return True  # no tick yet in this window (coarse clock): nothing says busy
        return idle / total * self.cores >= self.free_cores
