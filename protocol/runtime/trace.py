"""Superstep trace points: where one release's wall time goes, hop by hop, across processes.

Off unless the environment names a directory in ``FCOORD_TRACE`` (``fcoord bench team``
sets it for its own run).  Then every process of the run appends one line per point to
``<dir>/<pid>.trace``: ``<CLOCK_MONOTONIC ns> <point> <step> <robot>``.  On one machine that
clock is shared by every process, so a point written by the world and one written by a
robot compare directly (:mod:`deploy.hops` joins them).  Off, a point costs one global
read and a branch; on, about 2 µs (a formatted, line-buffered write).

The points, in the order one release passes them (``world`` is the world process, the
others are the released robot's)::

    w_release  world: a superstep starts (the released robots are due)
    w_tick     world: the robot's tick built (its observation) and published
    a_tick     robot: the tick decoded and handed to the stepper
    a_release  robot: the stepper takes it up
    a_brain    robot: the brain's step starts (in its thread, or inline)
    a_stepped  robot: the brain's step ends
    a_back     robot: back on the event loop
    a_ready    robot: allowed to publish (the manager: its standby holds the release)
    a_done     robot: mails and Done published
    w_done     world: the robot's Done accepted
    w_dones    world: every released robot answered
    w_cmds     world: their commands applied (paths checked, plans started)

The time from ``w_cmds`` to the next ``w_release`` is the world's physics and sensing.
"""

from __future__ import annotations

import os
import time
from typing import TextIO

ENV = "FCOORD_TRACE"

_out: TextIO | None = None
_checked = False


def _open() -> TextIO | None:
    global _out, _checked
    _checked = True
    where = os.environ.get(ENV, "")
    if where:
        os.makedirs(where, exist_ok=True)
        _out = open(os.path.join(where, f"{os.getpid()}.trace"), "a", buffering=1,
                    encoding="ascii")  # fmt: skip
    return _out


def point(name: str, step: int, robot: str = "") -> None:
    """Record that ``robot``'s release at ``step`` passed ``name`` now (no-op when off)."""
    out = _out if _checked else _open()
    if out is not None:
        out.write(f"{time.monotonic_ns()} {name} {step} {robot or '-'}\n")


def reset() -> None:
    """Close and forget the file, so that the next point looks at ``FCOORD_TRACE`` again
    (the bench after its run, and tests)."""
    global _out, _checked
    if _out is not None:
        _out.close()
    _out, _checked = None, False
