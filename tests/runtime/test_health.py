"""The health lifecycle table, with hand-picked wall times (period 0.1 s, miss limit 3)."""

from __future__ import annotations

import pytest

from protocol.health import TRANSITIONS, Fact, Health, HealthTracker


def tracker() -> HealthTracker:
    return HealthTracker(("d1", "d2"), pulse_period=0.1, miss_limit=3)


def test_first_pulse_makes_alive_and_silence_fails_by_pulse_timeout() -> None:
    t = tracker()
    ev = t.on_pulse("d1", wall=10.0, sim=1.0)
    assert ev is not None and ev.event == "alive"
    # 0.14 s of silence: less than 1.5 periods (0.15 s): nothing.
    assert t.check(10.14, 1.0) == []
    # 0.2 s: more than 1.5 periods -> suspect.
    [ev] = t.check(10.2, 1.0)
    assert (ev.robot, ev.event) == ("d1", "suspect")
    # 0.31 s: more than 3 periods (0.3 s) -> complete failure by pulse timeout.
    [ev] = t.check(10.31, 2.0)
    assert (ev.event, ev.cause, ev.sim_time) == ("complete_failure", "pulse-timeout", 2.0)
    assert t.health("d1") is Health.FAILED


def test_token_delete_fails_at_once_with_cause_liveliness() -> None:
    t = tracker()
    t.on_token("d2", True, 1.0, 0.0)
    ev = t.on_token("d2", False, 1.01, 0.5)
    assert ev is not None and (ev.event, ev.cause) == ("complete_failure", "liveliness")
    # A second DELETE, or silence, records nothing more.
    assert t.on_token("d2", False, 1.02, 0.5) is None
    assert t.check(5.0, 1.0) == []


def test_pulse_after_failure_readmits() -> None:
    t = tracker()
    t.on_pulse("d1", 0.0, 0.0)
    t.check(1.0, 0.0)
    assert t.health("d1") is Health.FAILED
    ev = t.on_pulse("d1", 2.0, 3.0)
    assert ev is not None and ev.event == "readmitted"
    assert t.health("d1") is Health.ALIVE


def test_suspect_recovers_on_pulse() -> None:
    t = tracker()
    t.on_pulse("d1", 0.0, 0.0)
    t.check(0.2, 0.0)
    ev = t.on_pulse("d1", 0.21, 0.0)
    assert ev is not None and ev.event == "recovered"


def test_unknown_robots_are_ignored_and_unseen_robots_never_fail() -> None:
    t = tracker()
    assert t.on_pulse("world", 0.0, 0.0) is None
    assert t.check(100.0, 0.0) == []
    assert t.health("d2") is Health.UNKNOWN


def test_table_is_total_over_states_and_facts() -> None:
    for state in Health:
        for fact in Fact:
            judged = state in (Health.ALIVE, Health.SUSPECT)
            if not judged and fact in (Fact.PULSE_LATE, Fact.PULSE_TIMEOUT):
                continue  # check() judges pulse deadlines of ALIVE and SUSPECT robots only
            assert (state, fact) in TRANSITIONS, (state, fact)


@pytest.mark.parametrize(
    ("kw", "field"), [({"pulse_period": 0}, "pulse_period"), ({"miss_limit": 0}, "miss_limit")]
)
def test_bad_parameters_name_the_field(kw: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        HealthTracker(("d1",), **kw)  # type: ignore[arg-type]


def test_gone_ignores_late_pulses_that_come_back_but_not_lost_tokens() -> None:
    t = tracker()
    t.on_token("d1", True, 0.0, 0.0)
    t.on_pulse("d1", 0.0, 0.0)
    t.on_token("d2", True, 0.0, 0.0)
    t.on_pulse("d2", 0.0, 0.0)
    t.check(0.5, 0.0)  # both failed by pulse timeout at 0.5 s (token still there)
    assert t.gone(1.0, grace=2.0) == frozenset()  # not yet: it may be a slow host
    t.on_pulse("d1", 1.2, 0.0)  # d1 was only late: readmitted, never "gone"
    assert t.gone(3.0, grace=2.0) == {"d2"}  # d2 stayed silent for longer than the grace
    t.on_token("d1", False, 3.1, 0.0)  # d1's token goes: gone at once
    assert t.gone(3.1, grace=2.0) == {"d1", "d2"}


def test_forgive_discounts_the_observers_own_stall() -> None:
    t = tracker()
    t.on_pulse("d1", 0.0, 0.0)
    t.forgive(0.5)  # we were frozen for 0.5 s: d1's last pulse counts as seen at 0.5 s
    assert t.check(0.64, 0.0) == []  # 0.14 s of silence only
    [ev] = t.check(0.81, 0.0)
    assert ev.event == "complete_failure"


def test_a_burst_of_timeouts_is_our_own_late_inbox_once_per_silence() -> None:
    names = tuple(f"d{i}" for i in range(6))
    t = HealthTracker(names, pulse_period=0.1, miss_limit=3, burst=3, burst_grace=2.0)
    for r in names:
        t.on_pulse(r, 0.0, 0.0)
    # All six silent past the miss window at once: suspects, not failures (3 >= 6 // 2).
    events = t.check(0.35, 1.0)
    assert {e.event for e in events} == {"suspect"} and t.bursts == 1
    assert all(t.health(r) is Health.SUSPECT for r in names)
    # Their pulses were only queued: they arrive, nobody failed.
    for r in names[:4]:
        t.on_pulse(r, 0.5, 1.0)
    # The two still silent get the grace once, then time out.
    for r in names[:4]:
        t.on_pulse(r, 2.25, 2.0)
    assert t.check(2.3, 2.0) == []
    assert sorted(e.robot for e in t.check(2.36, 2.0)) == ["d4", "d5"]
    assert t.bursts == 1
    # A robot dying alone is declared on time, burst or no burst.
    t2 = HealthTracker(names, pulse_period=0.1, miss_limit=3)
    for r in names:
        t2.on_pulse(r, 0.0, 0.0)
    for r in names[1:]:
        t2.on_pulse(r, 0.3, 0.0)
    assert [(e.robot, e.event) for e in t2.check(0.31, 0.0)] == [("d0", "complete_failure")]


def test_no_burst_rule_with_burst_zero() -> None:
    names = ("d1", "d2", "d3", "d4")
    t = HealthTracker(names, pulse_period=0.1, miss_limit=3, burst=0)
    for r in names:
        t.on_pulse(r, 0.0, 0.0)
    assert [e.event for e in t.check(0.31, 0.0)] == ["complete_failure"] * 4


def test_token_losses_count_after_the_hold_and_a_burst_is_our_own_link() -> None:
    from protocol.health import TokenLosses

    losses = TokenLosses(population=8, hold=0.015)
    losses.lost("d1", 1.000)
    assert losses.due(1.010) == ([], [])  # still held
    assert losses.due(1.016) == ([("d1", 1.000)], [])  # a robot gone, seen at 1.000
    for i, r in enumerate(("d2", "d3", "d4", "d5")):
        losses.lost(r, 2.000 + i * 0.001)  # four of eight at once: our link dropped
    assert losses.due(2.020) == ([], ["d2", "d3", "d4", "d5"])
    losses.lost("d6", 2.010)  # a straggler of the same burst
    assert losses.due(2.030) == ([], [])
    losses.lost("d7", 3.000)
    losses.back("d7")  # its token came back within the hold
    assert losses.due(3.020) == ([], [])


def test_token_losses_say_when_a_loss_still_held_ripens() -> None:
    """A judge that came too early (an event loop whose timers run on their own clock, as
    uvloop's millisecond ones do) learns when to look again, and then counts the loss; with
    nothing held, or only a burst's stragglers, there is nothing to wait for."""
    from protocol.health import TokenLosses

    losses = TokenLosses(population=8, hold=0.015)
    assert losses.next_due() is None
    losses.lost("d1", 1.000)
    losses.lost("d2", 1.004)
    assert losses.due(1.0149) == ([], [])  # 0.1 ms early: nothing counts yet …
    assert losses.next_due() == pytest.approx(1.015)  # … but it is known when it will
    # (at exactly 1.015 the float difference is a hair short of the hold: the world's
    # timer looks 1 ms after next_due)
    assert losses.due(1.016) == ([("d1", 1.000)], [])
    assert losses.next_due() == pytest.approx(1.019)
    assert losses.due(1.020) == ([("d2", 1.004)], [])
    assert losses.next_due() is None
    for i, r in enumerate(("d3", "d4", "d5", "d6")):
        losses.lost(r, 2.000 + i * 0.001)
    assert losses.due(2.020) == ([], ["d3", "d4", "d5", "d6"])
    losses.lost("d7", 2.010)  # a straggler of that burst: ignored, not waited for
    assert losses.next_due() is None
