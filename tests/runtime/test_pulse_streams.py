"""Pulse freshness (Runtime._fresh_pulse): a replay is dropped quietly; a second live stream
of pulses under one robot's name — its credentials in two places — is noticed."""

from __future__ import annotations

from protocol.messages import Pulse
from protocol.runtime.session import AgentConfig, Runtime


def pulse(inc: int, seq: int) -> Pulse:
    return Pulse(sender="d2", tier="daughter", seq=seq, sim_time=0.0, incarnation=inc)


def test_a_replay_is_stale_but_not_a_second_stream() -> None:
    rt = Runtime(AgentConfig(robot="gm", tier="grandmother"))
    said: list[str] = []
    rt.on_doubled = said.append
    assert all(rt._fresh_pulse(pulse(100, s)) for s in range(5))
    assert not rt._fresh_pulse(pulse(100, 3))  # heard again / replayed
    assert rt._fresh_pulse(pulse(200, 0))  # restarted: a newer incarnation
    assert not rt._fresh_pulse(pulse(100, 4))  # the old process's last pulse, late
    assert said == [] and not rt.doubled


def test_an_older_stream_that_keeps_growing_is_a_second_live_process() -> None:
    rt = Runtime(AgentConfig(robot="gm", tier="grandmother"))
    said: list[str] = []
    rt.on_doubled = said.append
    rt._fresh_pulse(pulse(100, 0))
    rt._fresh_pulse(pulse(200, 0))  # a second process with d2's key starts
    assert not rt._fresh_pulse(pulse(100, 1))  # ... and the first goes on: both alive
    assert rt._fresh_pulse(pulse(200, 1))
    assert not rt._fresh_pulse(pulse(100, 2))
    assert said == ["d2", "d2"] and rt.doubled["d2"] == 2


def test_a_replayed_status_report_is_stale() -> None:
    from protocol.messages import Status

    rt = Runtime(AgentConfig(robot="gm", tier="grandmother"))

    def report(inc: int, seq: int) -> Status:
        return Status(sender="d1", tier="daughter", state="working", sim_time=0.0, seq=seq,
                      incarnation=inc)

    assert rt._fresh_report(report(5, 0)) and rt._fresh_report(report(5, 1))
    assert not rt._fresh_report(report(5, 1))  # captured and sent again
    assert not rt._fresh_report(report(4, 9))  # an older process's
    assert rt._fresh_report(report(6, 0))  # restarted
