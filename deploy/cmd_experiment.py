"""Experiment sub-commands (not yet written)."""

from __future__ import annotations

from typing import Any


def register(sub: Any, bench_sub: Any) -> None:
    """Add this module's sub-commands to ``sub`` and benchmarks to ``bench_sub``."""
    del sub, bench_sub
