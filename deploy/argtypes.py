"""Argument types and option groups shared by several sub-commands (parsing only)."""

from __future__ import annotations

import argparse
import os
from typing import Any


class CliError(Exception):
    """A user-facing error: printed without a traceback, exit code 2."""


def positive(kind: type[float] | type[int]) -> Any:
    """An argparse type: a number of ``kind`` that is > 0."""

    def parse(text: str) -> float | int:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not value > 0:  # also refuses nan
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def share(text: str) -> float:
    """An argparse type: a fraction in [0, 1)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def cpu_list(text: str) -> frozenset[int]:
    """An argparse type: CPU numbers as ``taskset -c`` takes them (``0``, ``0,1``, ``0-3``),
    each one this process may run on."""
    cpus: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected CPU numbers such as 0,1 or 0-3, got "
                                             f"{text!r}") from None  # fmt: skip
        if a < 0 or b < a:
            raise argparse.ArgumentTypeError(f"not a CPU range: {part.strip()!r}")
        cpus.update(range(a, b + 1))
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise argparse.ArgumentTypeError(
            f"CPU {min(cpus - allowed)} is not one this process may use "
            f"(allowed: {','.join(map(str, sorted(allowed)))})")  # fmt: skip
    return frozenset(cpus)


def cfg_pair(text: str) -> tuple[str, str]:
    """``KEY:VALUE`` (a JSON5 value) for an extra Zenoh config entry."""
    key, sep, value = text.partition(":")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE (JSON5 value), got {text!r}")
    return key, value


def add_timing(p: argparse.ArgumentParser) -> None:
    """Pulse period, miss limit and lease: the failure-detection timing of every agent."""
    p.add_argument("--pulse-period", type=positive(float), default=0.1, metavar="S",
                   help="pulse period in wall seconds (default 0.1)")  # fmt: skip
    p.add_argument("--miss-limit", type=positive(int), default=3, metavar="N",
                   help="missed pulses before complete failure (default 3)")  # fmt: skip
    p.add_argument("--lease-ms", type=positive(int), default=1000, metavar="MS",
                   help="Zenoh transport lease of every agent (default 1000)")  # fmt: skip
