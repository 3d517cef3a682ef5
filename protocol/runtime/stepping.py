"""Run a sans-IO brain in lock-step with the world's supersteps: the asyncio shell around
:class:`protocol.superstep.StepBook` (which holds every rule; read its docstring).

Per agent:

1. After subscribing, announce readiness with ``Done(step=-1)`` (repeated every
   ``ready_period`` until the first :class:`~protocol.messages.Tick` arrives).
2. On a new ``Tick(step=k, expect={sender: n})``: wait until the mails the world counted
   are here (deadline ``mail_wait``; a dead sender's mails may never come), step the brain
   on them with the observation, publish its mails stamped ``step=k``, then ``Done``.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from protocol.brain import Brain, StepInput, StepOutput
from protocol.messages import Mail, Message, Rejected, Tick
from protocol.runtime.session import Runtime
from protocol.superstep import StepBook, TickVerdict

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
    rejected: list[Rejected] = field(default_factory=list)
    resent: int = 0
    book: StepBook | None = None
    _ticks: asyncio.Queue[Tick] = field(default_factory=asyncio.Queue)
    _mail_arrived: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def step(self) -> int:
        return self.book.step if self.book is not None else -1

    async def run(self, rt: Runtime) -> None:
        book = self.book = StepBook(rt.name)
        rt.subscribe(rt.keys.obs(rt.name), self._on_tick)
        rt.subscribe(rt.keys.mail_to(rt.name), self._on_mail)
        rt.declare(rt.keys.act(rt.name))
        for peer in self.peers:
            rt.declare(rt.keys.mail(rt.name, peer))  # see Runtime.declare
        while self._ticks.empty():
            rt.publish(rt.keys.act(rt.name), book.ready())
            try:
                async with asyncio.timeout(self.ready_period):
                    tick = await self._ticks.get()
                    self._ticks.put_nowait(tick)
            except TimeoutError:
                continue
        while True:
            tick = await self._ticks.get()
            verdict = book.on_tick(tick)
            if verdict is TickVerdict.REPEAT:
                self._publish(rt)  # our answer was lost: the same mails and Done again
                self.resent += 1
            elif verdict is TickVerdict.RELEASE:
                await self._release(rt, book, tick)

    def _on_tick(self, key: str, message: Message) -> None:
        if isinstance(message, Tick):
            self._ticks.put_nowait(message)
        elif isinstance(message, Rejected):
            self.rejected.append(message)
            log.warning("the world refused %s: %s", message.what, message.reason)

    def _on_mail(self, key: str, message: Message) -> None:
        if isinstance(message, Mail) and self.book is not None and self.book.on_mail(message):
            self._mail_arrived.set()

    async def _collect(self, rt: Runtime, book: StepBook, expect: dict[str, int]) -> list[Mail]:
        try:
            async with asyncio.timeout(self.mail_wait):
                while book.missing(expect):
                    self._mail_arrived.clear()
                    await self._mail_arrived.wait()
        except TimeoutError:
            log.warning(
                "%s: step %d: mails never arrived: %s", rt.name, book.step, book.missing(expect)
            )
        return book.take(expect)

    async def _release(self, rt: Runtime, book: StepBook, tick: Tick) -> None:
        rt.sim_time = tick.sim_time
        mails = await self._collect(rt, book, tick.expect)
        failed, readmitted = self.health() if self.health else (frozenset(), frozenset())
        inp = book.input(tick, mails, failed, readmitted)
        # Awaited either way (see in_thread), so the order of steps is unchanged.
        if self.in_thread:
            out = await asyncio.to_thread(self.brain.step, inp)
        else:
            out = self.brain.step(inp)
        if self.on_output is not None:
            self.on_output(inp, out)
        book.answer(tick, out)
        self._publish(rt)

    def _publish(self, rt: Runtime) -> None:
        """Publish the last answer's mails and Done (receivers drop duplicate mails)."""
        assert self.book is not None and self.book.last is not None
        mails, done = self.book.last
        for m in mails:
            rt.publish(rt.keys.mail(rt.name, m.to), m)
        rt.publish(rt.keys.act(rt.name), done)
