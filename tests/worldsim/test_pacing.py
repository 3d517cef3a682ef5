"""Pacing sim time against an injected wall clock."""

from __future__ import annotations

import pytest

from worldsim.pacing import Pacer, parse_speed


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_real_time_and_faster() -> None:
    clock = FakeClock()
    p = Pacer(1.0, clock)
    p.start(0.0)
    assert p.delay(0.5) == pytest.approx(0.5)
    clock.t += 0.2
    assert p.delay(0.5) == pytest.approx(0.3)
    fast = Pacer(20.0, clock)
    fast.start(10.0)
    assert fast.delay(12.0) == pytest.approx(0.1)


def test_max_never_sleeps_and_lag_reanchors() -> None:
    clock = FakeClock()
    assert Pacer("max", clock).delay(1e9) == 0.0
    p = Pacer(1.0, clock, max_lag_s=1.0)
    p.start(0.0)
    clock.t += 5.0  # the world fell 4 s behind at t=1
    assert p.delay(1.0) == 0.0
    assert p.delay(1.5) == pytest.approx(0.5)  # paced from the new anchor, no sprint


def test_first_delay_anchors() -> None:
    clock = FakeClock()
    p = Pacer(2.0, clock)
    assert p.delay(3.0) == 0.0
    assert p.delay(4.0) == pytest.approx(0.5)


def test_parse_speed() -> None:
    assert parse_speed("max") == "max" and parse_speed(" MAX ") == "max"
    assert parse_speed("20") == 20.0 and parse_speed("0.5") == 0.5
    for bad in ("0", "-1", "fast", "inf", "nan"):
        with pytest.raises(ValueError, match="speed"):
            parse_speed(bad)
    with pytest.raises(ValueError):
        Pacer(0.0, FakeClock())
