"""An agent's side of the superstep protocol as a pure state machine (DESIGN.md
principle 4), beside the world's side in :class:`worldsim.schedule.Scheduler`.

No I/O, no clock, no event loop: the shell (:class:`protocol.runtime.stepping.Stepper`)
feeds it what arrived — :meth:`StepBook.on_mail`, :meth:`StepBook.on_tick` — and asks it
what to hand the brain and what to publish.  The rules it keeps:

* A release ``Tick(step=k, expect={sender: m})`` is new when ``k`` is past the last step
  answered; the same ``k`` again means our answer was lost (answer again, unchanged); an
  older one is ignored.
* Mails are kept per sender, duplicates (a ``seq`` already held or taken) dropped; they
  may arrive out of order (a recovered mail comes after later ones).  A release takes
  every mail of each sender below its mark ``m`` (the seq after the last one the sender
  had numbered for us when the world released us) not yet taken, in (sender, seq) order;
  mails that arrived early (sent in the same superstep) wait for the next one.  Marks,
  not counts: a release we never answered (cut off, stopped) is made up at the next.
  So what a brain sees depends only on the world's step order, never on network timing.
* The answer stamps each outgoing mail with the step and a per-recipient ``seq``, and
  counts per recipient the mails sent and those that need not wake it
  (:func:`protocol.bodies.wakes`); the active manager's mails also carry its epoch.
* Fencing (DESIGN.md, "Manager failover"): mail stamped with a manager epoch older than
  the highest this agent has seen (on any mail, a manager's pulse, or the release itself:
  the world's tick names the epoch it knows) is dropped when taken, and counted.  The world
  holds sim time while no manager lives and learns the takeover before it releases anyone,
  so every release after it fences the same mails, whenever the new manager's pulses
  arrived; pulses still fence a stale manager the world has not heard about.  The first
  acceptance of each (epoch, manager) is kept in :attr:`StepBook.accepted`, the history a
  checker reads (two managers accepted in one epoch would be a split brain).
"""

from __future__ import annotations

import enum
from collections import defaultdict
from dataclasses import dataclass, field

from protocol.bodies import wakes
from protocol.brain import StepInput, StepOutput
from protocol.messages import Done, Mail, Tick


class TickVerdict(enum.Enum):
    RELEASE = "release"  # a new superstep: step the brain
    REPEAT = "repeat"  # our last answer was lost: publish it again
    STALE = "stale"  # an old release: nothing to do


@dataclass(slots=True)
class StepBook:
    """The superstep bookkeeping of the agent ``name``."""

    name: str
    step: int = -1  # the last step released to us
    last: tuple[tuple[Mail, ...], Done] | None = None  # our last answer
    _mail: dict[str, list[Mail]] = field(default_factory=lambda: defaultdict(list))
    _seq: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    _floor: dict[str, int] = field(default_factory=dict)  # every seq below was taken
    term: int | None = None  # our own epoch while we are the active manager
    term_seen: int = 0  # the highest manager epoch seen
    fenced: int = 0  # manager mails dropped for an old epoch
    accepted: list[tuple[int, str]] = field(default_factory=list)  # first (epoch, manager)

    def see_term(self, term: int) -> None:
        """A manager of epoch ``term`` exists (seen on a mail or a pulse)."""
        self.term_seen = max(self.term_seen, term)

    def _admit(self, mail: Mail) -> bool:
        if mail.term is None:
            return True
        if mail.term < self.term_seen:
            self.fenced += 1
            return False
        if (mail.term, mail.sender) not in self.accepted:
            self.accepted.append((mail.term, mail.sender))
        return True

    def ready(self) -> Done:
        """The readiness announcement, sent until the first release arrives."""
        return Done(sender=self.name, step=-1)

    def on_mail(self, mail: Mail) -> bool:
        """Keep ``mail`` unless it is a duplicate; ``True`` if it was kept."""
        box = self._mail[mail.sender]
        if mail.seq < self._floor.get(mail.sender, 0) or any(m.seq == mail.seq for m in box):
            return False
        box.append(mail)
        if mail.term is not None:
            self.see_term(mail.term)
        return True

    def on_tick(self, tick: Tick) -> TickVerdict:
        if tick.step == self.step and self.last is not None:
            return TickVerdict.REPEAT
        if tick.step <= self.step:
            return TickVerdict.STALE
        self.step = tick.step
        self.see_term(tick.term)  # before this release's mails are taken (module docstring)
        return TickVerdict.RELEASE

    def wanted(self, expect: dict[str, int]) -> dict[str, range]:
        """Per sender, the seqs of this release: from the last taken up to its mark."""
        out = {}
        for s, mark in expect.items():
            floor = self._floor.get(s, 0)
            if mark > floor:
                out[s] = range(floor, mark)
        return out

    def missing_seqs(self, expect: dict[str, int]) -> dict[str, list[int]]:
        """Per sender, the seqs the world counted that have not arrived (none: absent)."""
        out: dict[str, list[int]] = {}
        for sender, want in self.wanted(expect).items():
            held = {m.seq for m in self._mail[sender]}
            gone = [q for q in want if q not in held]
            if gone:
                out[sender] = gone
        return out

    def missing(self, expect: dict[str, int]) -> dict[str, int]:
        """Per sender, how many of the mails the world counted have not arrived yet."""
        return {s: len(q) for s, q in self.missing_seqs(expect).items()}

    def take(self, expect: dict[str, int]) -> list[Mail]:
        """The mails of this release: of each sender ``s``, those from the last taken up to
        its mark ``expect[s]``, in (sender, seq) order (fewer where some never came: those
        are lost for good, and mails a sender sent later wait for their own release)."""
        out: list[Mail] = []
        for sender, want in sorted(self.wanted(expect).items()):
            box = self._mail[sender]
            box.sort(key=lambda m: m.seq)
            out.extend(m for m in box if m.seq in want and self._admit(m))
            self._mail[sender] = [m for m in box if m.seq >= want.stop]
            self._floor[sender] = want.stop
        return out

    @staticmethod
    def input(
        tick: Tick,
        mails: list[Mail],
        failed: frozenset[str] = frozenset(),
        readmitted: frozenset[str] = frozenset(),
    ) -> StepInput:
        """What the brain is handed for ``tick``."""
        return StepInput(
            step=tick.step,
            now=tick.sim_time,
            mails=tuple((m.sender, m.body) for m in mails),
            obs=tick.obs,
            failed=failed,
            readmitted=readmitted,
        )

    def answer(self, tick: Tick, out: StepOutput) -> tuple[tuple[Mail, ...], Done]:
        """The brain's output as stamped mails and the ``Done`` for ``tick`` (kept as
        :attr:`last`, to repeat if the world asks again)."""
        sent: dict[str, int] = defaultdict(int)
        lazy: dict[str, int] = defaultdict(int)
        outbox: list[Mail] = []
        for to, body in out.mails:
            seq = self._seq[to]
            self._seq[to] = seq + 1
            outbox.append(
                Mail(sender=self.name, to=to, step=tick.step, seq=seq, body=body, term=self.term)
            )
            sent[to] += 1
            if not wakes(body):
                lazy[to] += 1
        done = Done(
            sender=self.name,
            step=tick.step,
            sent=dict(sent),
            lazy=dict(lazy),
            upto={to: self._seq[to] for to in sent},
            commands=out.commands,
            wake_at=out.wake_at,
            watch=out.watch,
        )
        self.last = (tuple(outbox), done)
        return self.last
