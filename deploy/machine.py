"""A reference for reading wall times across days: how fast this machine runs one fixed
piece of pure Python, measured beside a benchmark.

On the project's shared 2-core machine the same Table 1 took 408 s one day and 583 s the
next at the same commit, with identical results, and within one session a 10-million-step
Python loop took 1.44–1.90 s at one hour and 0.81 s an hour later.  A wall figure alone
cannot say whether a change or the machine moved; printed beside it, this one can (it is
a reference to compare by, not a correction applied to anything).
"""

from __future__ import annotations

import time

#: Steps of the reference loop: about 0.05–0.1 s on this machine.
LOOP_STEPS = 1_000_000


def python_loop_s(steps: int = LOOP_STEPS, repeat: int = 3) -> float:
    """Seconds of wall time for ``steps`` additions in a plain Python loop, the best of
    ``repeat`` tries (the best, as the least disturbed by whatever else runs)."""
    if steps < 1 or repeat < 1:
        raise ValueError(f"steps and repeat must be >= 1, got {steps} and {repeat}")
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        total = 0
        for i in range(steps):
            total += i
        best = min(best, time.perf_counter() - t0)
    if total != steps * (steps - 1) // 2:  # keeps the loop's work observable
        raise AssertionError("the reference loop miscounted")
    return round(best, 4)
