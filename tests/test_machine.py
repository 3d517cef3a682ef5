"""The machine-speed reference printed beside benchmarks and experiment wall times."""

from __future__ import annotations

import pytest

from deploy.machine import python_loop_s


def test_the_reference_loop_is_timed_and_refuses_nonsense() -> None:
    t = python_loop_s(steps=200_000, repeat=2)
    assert 0 < t < 60
    for steps, repeat in ((0, 1), (1, 0), (-5, 3)):
        with pytest.raises(ValueError, match="must be >= 1"):
            python_loop_s(steps=steps, repeat=repeat)
