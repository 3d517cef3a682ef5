"""A standby steps its replica when CPU is spare, never more than REPLICA_LAG entries
behind, always in log order, and everything held before a takeover or a status reads it
(agents.tiers.grandmother.Manager._pace).  The brain is a recorder; the probe's clocks are
set by hand."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from agents.tiers.grandmother import REPLICA_LAG, REPLICA_PROBE_S, Manager
from protocol.brain import StepInput, StepOutput
from protocol.messages import ReplicaEntry
from protocol.runtime.load import CpuProbe


@dataclass(slots=True)
class Recorder:
    steps: list[int] = field(default_factory=list)

    def step(self, inp: StepInput) -> StepOutput:
        self.steps.append(inp.step)
        return StepOutput()


def probe(spare: bool) -> CpuProbe:
    """A probe whose every window was idle (``spare``) or fully busy in our own process."""
    clock = {"t": 0.0, "cpu": 0.0}

    def wall() -> float:
        clock["t"] += 0.05
        if not spare:
            clock["cpu"] += 0.05
        return clock["t"]

    return CpuProbe(wall=wall, own=lambda: clock["cpu"], machine=lambda: None)


def holding(n: int, spare: bool) -> tuple[Manager, Recorder]:
    m = Manager()
    brain = Recorder()
    m._brain = brain
    m._probe = probe(spare)
    m.log = [ReplicaEntry(index=i, term=1, step=i, now=float(i)) for i in range(n)]
    m._unapplied = n
    return m, brain


async def settle(looks: int) -> None:
    """Let the pacer take ``looks`` looks (and drain what they allow)."""
    for _ in range(looks):
        await asyncio.sleep(REPLICA_PROBE_S)
        for _ in range(3 * REPLICA_LAG):
            await asyncio.sleep(0)


def test_a_busy_standby_holds_its_entries_unstepped_then_steps_them_in_order() -> None:
    async def go() -> None:
        m, brain = holding(40, spare=False)
        m._pace()
        await settle(4)
        assert brain.steps == []  # nothing spare: nothing stepped
        m.apply_held()  # what a takeover does first
        assert brain.steps == list(range(40)) and m._unapplied == 0

    asyncio.run(go())


def test_beyond_the_lag_a_busy_standby_steps_down_to_it() -> None:
    async def go() -> None:
        m, brain = holding(REPLICA_LAG + 30, spare=False)
        m._pace()
        await settle(3)
        assert brain.steps == list(range(30))  # the oldest, in order, and no more
        assert m._unapplied == REPLICA_LAG

    asyncio.run(go())


def test_with_cpu_spare_the_standby_drains_everything_it_holds() -> None:
    async def go() -> None:
        m, brain = holding(25, spare=True)
        m._pace()
        await settle(3)
        assert brain.steps == list(range(25)) and m._unapplied == 0
        assert m._pacer is None  # and stops looking until more arrives

    asyncio.run(go())


def test_a_status_query_steps_what_is_held_letting_the_loop_run_between() -> None:
    async def go() -> None:
        m, brain = holding(10, spare=False)
        ticks = 0

        async def other() -> None:
            nonlocal ticks
            for _ in range(20):
                ticks += 1
                await asyncio.sleep(0)

        t = asyncio.create_task(other())
        await m._apply_held_yielding()
        assert brain.steps == list(range(10))
        assert ticks >= 5  # the other task ran while the replica was stepped
        await t

    asyncio.run(go())
