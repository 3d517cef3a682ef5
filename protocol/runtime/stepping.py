"""Run a sans-IO brain in lock-step with the world's supersteps: the asyncio shell around
:class:`protocol.superstep.StepBook` (which holds every rule; read its docstring).

Per agent:

1. After subscribing, announce readiness with ``Done(step=-1)`` (repeated every
   ``ready_period`` until the first :class:`~protocol.messages.Tick` arrives).
2. On a new ``Tick(step=k, expect={sender: n})``: wait until the mails the world counted
   are here, step the brain on them with the observation, publish its mails stamped
   ``step=k``, then ``Done``.

Mail is recovered, not just waited for: the world's count names exactly which seqs a
release needs, so a receiver that still misses some after ``recover_after`` asks their
sender for them (a query on ``<sender>/outbox/<receiver>``; every sender keeps what it
sent until the receiver says it has taken it), again with back-off until ``mail_wait``
(a dead sender's mails may never come).  This is the end-to-end ack and resend of the
superstep protocol; ``drop`` (a test hook) loses a share of mail at the sender on purpose.
"""

from __future__ import annotations

import asyncio
import logging
import random
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from protocol.brain import Brain, StepInput, StepOutput
from protocol.errors import RemoteProtocolError
from protocol.messages import Mail, MailBatch, MailRequest, Message, Rejected, Tick
from protocol.runtime import trace
from protocol.runtime.session import Runtime
from protocol.superstep import StepBook, TickVerdict

OUTBOX_LIMIT = 4096  # mails kept per recipient for resending (the oldest go first)
#: What a stepper logs as it stops (name, releases, then wall seconds: in the brain, tick to
#: done, waiting for mail; then the steps taken in the worker thread), for benchmarks to
#: split a release's time (``bench team``).
STEP_SUMMARY = (
    "%s: stepped %d releases: %.3f s wall in the brain, %.3f s tick to done, "
    "%.3f s waiting for mail, %d steps in the thread"
)


def mail_dropper(share: float, rng: random.Random) -> Callable[[Mail], bool] | None:
    """The drop test hook: lose each mail with probability ``share`` (``None`` for 0)."""
    if not 0.0 <= share < 1.0:
        raise ValueError(f"drop share must be in [0, 1), got {share}")
    if share == 0.0:
        return None
    return lambda _mail: rng.random() < share

log = logging.getLogger("fcoord.stepping")


@dataclass(slots=True)
class Stepper:
    brain: Brain
    ready_period: float = 0.05  # wall seconds (a lost first announcement costs one period)
    mail_wait: float = 5.0  # wall seconds to wait for mails the world says were sent
    health: Callable[[], tuple[frozenset[str], frozenset[str]]] | None = None
    on_output: Callable[[StepInput, StepOutput], None] | None = None
    # A long step goes to a worker thread (the default): a long planning step must not stop
    # this agent's pulses.  A short one steps on the event loop, as the hop into a thread and
    # back costs more than the step delays the pulses: with the compiled kernels a step takes
    # 0.5-1 ms and at most 5 ms on the default team, against pulses every 100 ms that are
    # suspected late after 150.  The previous step's wall is the guess at this one's: under
    # ``inline_under`` wall seconds it steps inline, else (and for the first step) in the
    # thread.  Agents hosted as tasks of one process share one GIL, and there a thread only
    # competes with the event loop for it (measured 25-30 % slower): ``in_thread=False``
    # steps inline always.
    in_thread: bool = True
    inline_under: float = 0.02
    peers: tuple[str, ...] = ()  # whose mail keys are declared early (see Runtime.declare)
    # Awaited after the brain stepped and before anything is published (the manager waits
    # here until its standby holds the release: primary-backup); False: answer with nothing
    # (a manager fenced by a newer epoch: no mail, no command, only the Done the world's
    # barrier waits for; with no Done a chaos run stood 30 s until the world dropped it).
    before_publish: Callable[[StepInput, StepOutput], Awaitable[bool]] | None = None
    term: int | None = None  # stamped on our mails while we are the active manager
    recover_after: float = 0.05  # wall seconds before asking a sender for missing mail
    drop: Callable[[Mail], bool] | None = None  # test hook: lose this mail at the sender
    rejected: list[Rejected] = field(default_factory=list)
    resent: int = 0
    recovered: int = 0  # mails that came by a resend request
    dropped: int = 0  # mails the drop hook lost
    duplicates: int = 0  # mails heard again (republished answers, replays): dropped
    releases: int = 0  # releases stepped
    brain_wall: float = 0.0  # wall seconds inside brain.step
    release_wall: float = 0.0  # wall seconds from a release's tick to its Done published
    mail_wall: float = 0.0  # ... of which waiting for the mails the tick counts
    threaded: int = 0  # steps taken in the worker thread (see in_thread)
    _last_step: float = float("inf")  # wall seconds of the previous brain step
    book: StepBook | None = None
    _outbox: dict[str, dict[int, Mail]] = field(default_factory=dict)
    _rt: Runtime | None = None
    _ticks: asyncio.Queue[Tick] = field(default_factory=asyncio.Queue)
    _mail_arrived: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def step(self) -> int:
        return self.book.step if self.book is not None else -1

    async def run(self, rt: Runtime) -> None:
        book = self.book = StepBook(rt.name)
        self._rt = rt
        rt.subscribe(rt.keys.obs(rt.name), self._on_tick, (Tick, Rejected))
        rt.subscribe(rt.keys.mail_to(rt.name), self._on_mail, (Mail,))
        rt.serve_queries(rt.keys.outbox(rt.name, "*"), self._on_mail_request)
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
        try:
            while True:
                tick = await self._ticks.get()
                verdict = book.on_tick(tick)
                if verdict is TickVerdict.REPEAT:
                    self._publish(rt)  # our answer was lost: the same mails and Done again
                    self.resent += 1
                elif verdict is TickVerdict.RELEASE:
                    await self._release(rt, book, tick)
        finally:
            # One line per agent, for benchmarks to split a release's wall time into the
            # brain's step and the rest (mail, thread hop, codec, publishing).
            log.info(STEP_SUMMARY, rt.name, self.releases, self.brain_wall, self.release_wall,
                     self.mail_wall, self.threaded)  # fmt: skip

    def _on_tick(self, key: str, message: Message) -> None:
        if isinstance(message, Tick):
            trace.point("a_tick", message.step, self._rt.name if self._rt else "")
            self._ticks.put_nowait(message)
        elif isinstance(message, Rejected):
            self.rejected.append(message)
            log.warning("the world refused %s: %s", message.what, message.reason)

    def _on_mail(self, key: str, message: Message) -> None:
        if not isinstance(message, Mail) or self.book is None:
            return
        if message.to != self.book.name:
            raise RemoteProtocolError(f"mail to {message.to!r} on our key", key=key,
                                      sender=message.sender, code="refused")
        if not self.book.on_mail(message):
            # Held or taken already: a republished answer (a repeated tick) or a replay,
            # byte for byte the same mail.  Idempotent, so dropped and counted apart.
            self.duplicates += 1
            return
        self._mail_arrived.set()

    def _on_mail_request(self, key: str, payload: bytes) -> MailBatch:
        """A receiver asks for mails again: the ones we still hold, in seq order."""
        assert self._rt is not None
        to = key.rsplit("/", 1)[-1]
        request = self._rt.decode(key, payload)
        if not isinstance(request, MailRequest) or request.sender != to:
            raise RemoteProtocolError("not a mail_request from the receiver", key=key, sender=to,
                                      code="wrong_kind")
        held = self._outbox.get(to, {})
        for seq in [s for s in held if s < request.floor]:
            del held[seq]
        wanted = sorted(set(request.seqs))
        return MailBatch(sender=self._rt.name, mails=tuple(held[s] for s in wanted if s in held))

    def _keep(self, mail: Mail) -> None:
        held = self._outbox.setdefault(mail.to, {})
        held[mail.seq] = mail
        while len(held) > OUTBOX_LIMIT:
            del held[min(held)]

    async def _collect(self, rt: Runtime, book: StepBook, expect: dict[str, int]) -> list[Mail]:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.mail_wait
        gap = self.recover_after
        ask_at = loop.time() + gap
        while book.missing(expect) and loop.time() < deadline:
            self._mail_arrived.clear()
            try:
                async with asyncio.timeout(max(0.0, min(ask_at, deadline) - loop.time())):
                    await self._mail_arrived.wait()
                continue
            except TimeoutError:
                pass
            if loop.time() >= ask_at:
                await self._recover(rt, book, expect, min(gap * 4, deadline - loop.time()))
                gap = min(2 * gap, 1.0)
                ask_at = loop.time() + gap
        if book.missing(expect):
            log.warning(
                "%s: step %d: mails never arrived: %s", rt.name, book.step, book.missing(expect)
            )
        return book.take(expect)

    async def _recover(
        self, rt: Runtime, book: StepBook, expect: dict[str, int], within: float
    ) -> None:
        """Ask each sender for the mails of this release that have not come."""
        floors = {s: w.start for s, w in book.wanted(expect).items()}
        for sender, seqs in sorted(book.missing_seqs(expect).items()):
            request = MailRequest(sender=rt.name, seqs=tuple(seqs), floor=floors[sender])
            replies = await rt.query(
                rt.keys.outbox(sender, rt.name), max(within, 0.01), payload=request
            )
            for reply in replies:
                if isinstance(reply, MailBatch):
                    for m in reply.mails:
                        if (m.sender == sender and m.to == rt.name and rt.verify(m)
                                and book.on_mail(m)):
                            self.recovered += 1
            log.info("%s: step %d: asked %s again for %s", rt.name, book.step, sender, seqs)

    async def _release(self, rt: Runtime, book: StepBook, tick: Tick) -> None:
        t_tick = time.perf_counter()
        trace.point("a_release", tick.step, rt.name)
        rt.sim_time = tick.sim_time
        mails = await self._collect(rt, book, tick.expect)
        self.mail_wall += time.perf_counter() - t_tick
        failed, readmitted = self.health() if self.health else (frozenset(), frozenset())
        inp = book.input(tick, mails, failed, readmitted)
        # Awaited either way (see in_thread), so the order of steps is unchanged.
        if self.in_thread and self._last_step >= self.inline_under:
            self.threaded += 1
            out = await asyncio.to_thread(self._timed_step, inp, rt.name)
        else:
            out = self._timed_step(inp, rt.name)
        trace.point("a_back", tick.step, rt.name)
        if self.on_output is not None:
            self.on_output(inp, out)
        if self.before_publish is not None and not await self.before_publish(inp, out):
            out = StepOutput()
        trace.point("a_ready", tick.step, rt.name)
        book.term = self.term
        book.answer(tick, out)
        self._publish(rt)
        trace.point("a_done", tick.step, rt.name)
        self.releases += 1
        self.release_wall += time.perf_counter() - t_tick

    def _timed_step(self, inp: StepInput, name: str) -> StepOutput:
        trace.point("a_brain", inp.step, name)
        t0 = time.perf_counter()
        out = self.brain.step(inp)
        self._last_step = time.perf_counter() - t0
        self.brain_wall += self._last_step
        trace.point("a_stepped", inp.step, name)
        return out

    def _publish(self, rt: Runtime) -> None:
        """Publish the last answer's Done, then its mails (receivers drop duplicate mails).

        The Done goes first: the world waits for it, and the next superstep cannot start
        before it, while a mail's receiver is released at the earliest by that next
        superstep — after the world's physics, by when the mail (put a few µs after the
        Done) has long arrived; if it has not, the receiver waits for it (and asks for it
        again, as for any late mail).  Every mail is in the outbox before the Done is out,
        so a receiver asking for one the world counted finds it.  Mails first, the Done
        queued behind them in the router: 290 µs from put to the world, against 180 for a
        tick (``fcoord bench team``, ``superstep_hops``)."""
        assert self.book is not None and self.book.last is not None
        mails, done = self.book.last
        out: list[Mail] = []
        for m in mails:
            if rt.config.signing is not None:  # the outbox keeps it signed, for recovery
                m = rt.config.signing.sign(m)  # type: ignore[assignment]
            self._keep(m)
            if self.drop is not None and self.drop(m):
                self.dropped += 1
                continue
            out.append(m)
        rt.publish(rt.keys.act(rt.name), done)
        for m in out:
            rt.publish(rt.keys.mail(rt.name, m.to), m)
