"""Which grandmother's answer `fcoord status` shows (deploy.operator.speaking_table)."""

from __future__ import annotations

import pytest

from deploy.operator import speaking_table
from protocol.messages import HealthTable


def table(sender: str, term: int, role: str) -> HealthTable:
    return HealthTable(sender=sender, sim_time=0.0, entries=(), term=term, role=role)  # type: ignore[arg-type]


def test_the_active_manager_of_the_newest_epoch_speaks() -> None:
    stale = table("gm", 1, "active")  # hung, resumed, not yet told
    new = table("gm2", 2, "active")
    standby = table("gm3", 2, "standby")
    assert speaking_table([stale, standby, new]) is new
    assert speaking_table([standby, table("gm4", 0, "candidate")]) is standby  # none active
    assert speaking_table([]) is None


def test_takeover_from_matches_only_a_takeover_past_the_epoch_given() -> None:
    from deploy.cmd_failover import step_down_of
    from deploy.operator import takeover_from
    from protocol.messages import Event

    def ev(event: str, robot: str, term: int, detail: str = "") -> Event:
        return Event(sender=robot, event=event, robot=robot, wall_time=1.0, sim_time=0.0,
                     detail=detail, term=term)  # fmt: skip

    first = ev("takeover", "gm7", 3, '{"epoch": 3, "from": "gm6"}')
    # gm6 was hung at epoch 2, stepped down, stood by, managed again from epoch 5, is hung
    assert takeover_from("gm6")(first) and takeover_from("gm6", 2)(first)
    assert not takeover_from("gm6", 5)(first)
    assert takeover_from("gm6", 5)(ev("takeover", "gm8", 6, '{"epoch": 6, "from": "gm6"}'))
    assert not takeover_from("gm6", 5)(ev("takeover", "gm8", 6, '{"epoch": 6, "from": "gm"}'))
    assert step_down_of("gm6", 5)(ev("step_down", "gm6", 5))
    assert not step_down_of("gm6", 5)(ev("step_down", "gm6", 2))


def test_wait_event_since_skips_what_came_before_the_fault() -> None:
    """A robot hung, resumed and hung again: the second fault waits for a new ``gone``,
    not the first one's (events before ``since`` do not count)."""
    import asyncio

    from deploy.operator import Operator, gone_of
    from protocol.messages import Event

    def gone(robot: str, sim: float) -> Event:
        return Event(sender="gm", event="gone", robot=robot, wall_time=1.0, sim_time=sim)

    async def main() -> None:
        op = Operator("tcp/127.0.0.1:9")  # never opened: events are fed by hand
        op._on_event("k", gone("d3", 20.0))
        assert (await op.wait_event(gone_of("d3"), 0.1)).sim_time == 20.0  # already seen
        since = len(op.events)
        waiting = asyncio.ensure_future(op.wait_event(gone_of("d3"), 1.0, since))
        await asyncio.sleep(0.01)
        assert not waiting.done()
        op._on_event("k", gone("d1", 50.0))  # another robot's
        await asyncio.sleep(0.01)
        assert not waiting.done()
        op._on_event("k", gone("d3", 50.0))
        assert (await waiting).sim_time == 50.0
        with pytest.raises(TimeoutError):  # both of d3's events came before ``since``
            await op.wait_event(gone_of("d3"), 0.05, len(op.events))

    asyncio.run(main())
