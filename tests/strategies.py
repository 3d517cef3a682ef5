"""Hypothesis strategies for protocol messages, in one place."""

from __future__ import annotations

from hypothesis import strategies as st

from protocol import messages as m

names = st.from_regex(r"[A-Za-z0-9_\-]{1,16}", fullmatch=True)
sim_times = st.floats(min_value=0.0, max_value=1e9, allow_nan=False, allow_infinity=False)
wall_times = st.floats(min_value=0.0, max_value=1e11, allow_nan=False, allow_infinity=False)
counts = st.integers(min_value=0, max_value=2**62)
tiers = st.sampled_from(["grandmother", "mother", "daughter", "base", "world", "operator"])
short_text = st.text(max_size=40)

STRATEGIES: dict[type, st.SearchStrategy[object]] = {
    m.Pulse: st.builds(m.Pulse, sender=names, tier=tiers, seq=counts, sim_time=sim_times),
    m.Status: st.builds(
        m.Status,
        sender=names,
        tier=tiers,
        state=st.sampled_from(["idle", "working", "stopped"]),
        sim_time=sim_times,
        tasks=st.lists(names, max_size=3).map(tuple),
        rejected=counts,
    ),
    m.Command: st.builds(
        m.Command,
        sender=names,
        target=names,
        action=st.sampled_from(["stop", "resume", "shutdown", "stall"]),
        seconds=st.floats(min_value=0.0, max_value=60.0),
    ),
    m.Handover: st.builds(
        m.Handover,
        sender=names,
        manager=names,
        group_task=st.just("explore"),
        team_toml=short_text,
        seq=counts,
    ),
    m.HandoverAck: st.builds(m.HandoverAck, sender=names, seq=counts),
    m.Clock: st.builds(
        m.Clock,
        sender=names,
        sim_time=sim_times,
        speed=st.floats(min_value=0.0, max_value=1e6, allow_nan=False, allow_infinity=False),
    ),
    m.Event: st.builds(
        m.Event,
        sender=names,
        event=st.text(min_size=1, max_size=20),
        robot=names,
        cause=st.text(max_size=20),
        wall_time=wall_times,
        sim_time=sim_times,
        detail=short_text,
    ),
    m.HealthTable: st.builds(
        m.HealthTable,
        sender=names,
        sim_time=sim_times,
        entries=st.lists(
            st.builds(
                m.HealthEntry,
                robot=names,
                tier=tiers,
                health=st.sampled_from(["unknown", "alive", "suspect", "failed"]),
                role=st.text(max_size=10),
                last_pulse_age_s=st.floats(min_value=-1.0, max_value=1e6),
                rejected=counts,
            ),
            max_size=4,
        ).map(tuple),
        rejected=st.dictionaries(st.text(max_size=20), counts, max_size=3),
    ),
}


def message_strategy(cls: type) -> st.SearchStrategy[object]:
    try:
        return STRATEGIES[cls]
    except KeyError:
        raise AssertionError(f"no Hypothesis strategy for {cls.__name__}: add one") from None
