"""Run a sans-IO brain in lock-step with the world's supersteps (DESIGN.md principle 4).

Protocol, per agent:

1. After subscribing, announce readiness with ``Done(step=-1)`` (repeated every
   ``ready_period`` until the first :class:`~protocol.messages.Tick` arrives).
2. On ``Tick(step=k, expect={sender: n})``: wait until ``n`` undelivered mails from each
   sender are here (deadline ``mail_wait``; a dead sender's mails may never come), hand
   them to the brain in (sender, seq) order with the observation, publish the brain's
   mails stamped ``step=k``, then ``Done(step=k, sent=…, commands=…, wake_at=…)``.

Mails that arrive early (sent by a peer in the same superstep) stay queued for the next
release, so what a brain sees depends only on the world's step order, never on network
timing: that is what makes runs deterministic across hostings.
"""

from __future__ import annotations

import asyncio
import logging
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

from protocol.bodies import wakes
from protocol.brain import Brain, StepInput, StepOutput
from protocol.messages import Done, Mail, Message, Rejected, Tick
from protocol.runtime.session import Runtime

log = logging.getLogger("fcoord.stepping")


@dataclass(slots=True)
class Stepper:
    brain: Brain
    ready_period: float = 0.05  # wall seconds (a lost first announcement costs one period)
    mail_wait: float = 5.0  # wall seconds to wait for mails the world says were sent
    health: Callable[[], tuple[frozenset[str], frozenset[str]]] | None = None
    on_output: Callable[[StepInput, StepOutput], None] | None = None
    # Step the brain in a worker thread (the default): a long planning step must not stop
    # this agent's pulses.  Agents hosted as tasks of one process share one GIL, and there a
    # thread only competes with the event loop for it (measured 25-30 % slower); they step
    # inline, and a step (milliseconds) delays the pulses by far less than the miss grace.
    in_thread: bool = True
    peers: tuple[str, ...] = ()  # who this agent may mail (their keys are declared early)
    step: int = -1
    rejected: list[Rejected] = field(default_factory=list)
    resent: int = 0
    _last: tuple[list[Mail], Done] | None = None
    _ticks: asyncio.Queue[Tick] = field(default_factory=asyncio.Queue)
    _mail: dict[str, list[Mail]] = field(default_factory=lambda: defaultdict(list))
    _mail_arrived: asyncio.Event = field(default_factory=asyncio.Event)
    _seq: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    _last_seq: dict[str, int] = field(default_factory=dict)

    async def run(self, rt: Runtime) -> None:
        rt.subscribe(rt.keys.obs(rt.name), self._on_tick)
        rt.subscribe(rt.keys.mail_to(rt.name), self._on_mail)
        rt.declare(rt.keys.act(rt.name))
        for peer in self.peers:
            rt.declare(rt.keys.mail(rt.name, peer))  # see Runtime.declare
        while self._ticks.empty():
            rt.publish(rt.keys.act(rt.name), Done(sender=rt.name, step=-1))
            try:
                async with asyncio.timeout(self.ready_period):
                    tick = await self._ticks.get()
                    self._ticks.put_nowait(tick)
            except TimeoutError:
                continue
        while True:
            tick = await self._ticks.get()
            if tick.step == self.step and self._last is not None:
                self._resend(rt)  # our answer was lost: the same mails and Done again
                continue
            if tick.step <= self.step:
                continue  # an old release
            await self._release(rt, tick)

    def _on_tick(self, key: str, message: Message) -> None:
        if isinstance(message, Tick):
            self._ticks.put_nowait(message)
        elif isinstance(message, Rejected):
            self.rejected.append(message)
            log.warning("the world refused %s: %s", message.what, message.reason)

    def _on_mail(self, key: str, message: Message) -> None:
        if isinstance(message, Mail):
            last = self._last_seq.get(message.sender, -1)
            if message.seq <= last:
                return  # duplicate
            self._last_seq[message.sender] = message.seq
            self._mail[message.sender].append(message)
            self._mail_arrived.set()

    async def _collect(self, rt: Runtime, expect: dict[str, int]) -> list[Mail]:
        def short() -> dict[str, int]:
            return {s: n - len(self._mail[s]) for s, n in expect.items() if len(self._mail[s]) < n}

        try:
            async with asyncio.timeout(self.mail_wait):
                while short():
                    self._mail_arrived.clear()
                    await self._mail_arrived.wait()
        except TimeoutError:
            log.warning("%s: step %d: mails never arrived: %s", rt.name, self.step, short())
        out: list[Mail] = []
        for sender in sorted(expect):
            box = self._mail[sender]
            box.sort(key=lambda m: m.seq)
            take, self._mail[sender] = box[: expect[sender]], box[expect[sender] :]
            out.extend(take)
        return out

    async def _release(self, rt: Runtime, tick: Tick) -> None:
        self.step = tick.step
        rt.sim_time = tick.sim_time
        mails = await self._collect(rt, tick.expect)
        failed, readmitted = self.health() if self.health else (frozenset(), frozenset())
        inp = StepInput(
            step=tick.step,
            now=tick.sim_time,
            mails=tuple((m.sender, m.body) for m in mails),
            obs=tick.obs,
            failed=failed,
            readmitted=readmitted,
        )
        # Awaited either way (see in_thread), so the order of steps is unchanged.
        if self.in_thread:
            out = await asyncio.to_thread(self.brain.step, inp)
        else:
            out = self.brain.step(inp)
        if self.on_output is not None:
            self.on_output(inp, out)
        sent: dict[str, int] = defaultdict(int)
        lazy: dict[str, int] = defaultdict(int)
        outbox: list[Mail] = []
        for to, body in out.mails:
            seq = self._seq[to]
            self._seq[to] = seq + 1
            outbox.append(Mail(sender=rt.name, to=to, step=tick.step, seq=seq, body=body))
            sent[to] += 1
            if not wakes(body):
                lazy[to] += 1
        done = Done(
            sender=rt.name,
            step=tick.step,
            sent=dict(sent),
            lazy=dict(lazy),
            commands=out.commands,
            wake_at=out.wake_at,
            watch=out.watch,
        )
        self._last = (outbox, done)
        self._resend(rt, count=False)

    def _resend(self, rt: Runtime, count: bool = True) -> None:
        """Publish the last release's mails and Done (receivers drop duplicate mails)."""
        assert self._last is not None
        mails, done = self._last
        for m in mails:
            rt.publish(rt.keys.mail(rt.name, m.to), m)
        rt.publish(rt.keys.act(rt.name), done)
        if count:
            self.resent += 1
