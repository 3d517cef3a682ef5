"""The event loop of fcoord's long-running processes: uvloop's (libuv), not the stdlib's.

A run is one asyncio loop per process handling thousands of small callbacks per second
(Zenoh's deliveries handed over with ``call_soon_threadsafe``, timers, the superstep
protocol's tasks); uvloop runs the same coroutines with less overhead per callback.
Measured on a Table 1 run (c06, tasks hosting, one run per core, eight pairs): 4.95 s
against 5.09 s of run wall, the same results.  The agents' processes and every run of a
scenario (``fcoord run``, ``fcoord demo`` with or without ``--watch``, and the experiments
and benches built on them) use it; one-shot commands (status, keys…) keep ``asyncio.run``.
"""

from __future__ import annotations

from collections.abc import Coroutine
from typing import Any, TypeVar

import uvloop

T = TypeVar("T")


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)`` on a uvloop event loop."""
    return uvloop.run(main)
