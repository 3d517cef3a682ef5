"""Manager failover as a pure state machine (DESIGN.md, "Manager failover"; STYLE habit 12).

The paper's level B holds "manager robot(s)", identified by manager task devolution from
the ``[manager]`` requirements.  Here the first of them manages and the next ones in
devolution order stand by: each standby holds a replica of everything the manager knows
(the shell ships it the manager brain's every input, see ``agents.tiers.grandmother``),
detects the manager's complete failure with the same liveliness + pulse machinery as for
workers, and takes over with the next *epoch* (term).  Every manager command carries its
epoch and every receiver obeys only the highest it has seen, so a stale manager (resumed
after SIGSTOP, back from a cut link) is fenced; when it sees a higher epoch it steps down.

Like etcd's ``raft`` package, this module does no I/O and reads no clock: the shell feeds
it facts (:meth:`Failover.handover`, :meth:`Failover.health`, :meth:`Failover.saw_term`,
:meth:`Failover.replica_offered`) and carries out the actions it returns.

Decisions the paper leaves open, taken here:

* Only robots of the manager tier (grandmothers) that meet ``[manager].requires`` stand by:
  a mother is a worker with a brain of its own, and hosting a manager replica beside it
  is not built.
* A standby takes over only if it holds the whole log (a standby still catching up would
  lose what the manager acknowledged before it was appointed) and no standby before it in
  devolution order is alive, so two standbys never take over one epoch.
* A robot that failed (completely) is appointed again once it is back: the world readmits
  a robot to its superstep barrier when a takeover names it.  (Until chaos runs on an
  overloaded machine showed one false failure at start-up leaving a team with no standby
  for the whole run, a robot that had failed once was never appointed again.)
* A standby that could not listen for longer than the miss window (its process stalled,
  SIGSTOP) is a candidate until the manager replicates to it again: its replica may lack
  what the manager acknowledged without it.
* The active manager's pulses name its standbys.  A standby its manager no longer names
  (dismissed while it could not hear, e.g. cut off or falsely failed) is a candidate again:
  it must not take over with a log it no longer receives.
* A takeover needs a majority: more than half of ``team`` (when given; every robot, this
  one included) alive in this robot's view.  A standby cut off from the rest sees everyone
  fail at once; without this rule it took over inside its partition with a replica that
  stopped growing when the manager dismissed it, and what the manager acknowledged
  meanwhile was lost when the link healed (chaos, a cut standby).  The shell counts only
  the robots it hears now (``has_majority(hearing)``): cut off, a standby fails the first
  robots to fall silent outright and gives the rest a burst's grace, and counted while in
  it they made its majority (chaos, seed 16).  The price: a team that loses its manager
  together with half its robots stays without one.
* A standby that loses the majority is a candidate again, as a deaf one is: the manager,
  if it lives, cannot reach it either, dismisses it and acknowledges without it.  Kept a
  standby, it took over the moment the link healed, its peers' pulses back before the
  manager's first one, with a log that had stopped growing at the cut: what the manager
  acknowledged meanwhile was lost (chaos, a cut standby, 176 cells).  Back in the majority
  it is a standby again once the manager replicates to it, and the shell gives a rejoined
  robot a miss window to hear the manager before it acts on the manager's failure at all.
* When the manager fails and none of the standbys its last pulse named is alive, the first
  live candidate in devolution order takes over anyway (``TakeOver.complete`` False): a
  team with a capable robot left is never headless.  It holds no log, so the new manager
  asks every worker to send its whole map again (``Assign.resync``); what the old manager
  acknowledged survives in the workers' maps (a planner holds its explorers' cells too).
  The shell gives a candidate longer than a standby before it acts, so a live standby's
  takeover (a newer epoch) reaches it first.
* A fenced manager is such a candidate too.  It stepped down for a newer epoch and holds
  none of its log, and until the new manager appoints it, it is nobody's standby.  When that
  manager fails first, the fenced one takes over without the log, as any candidate does.
  Kept out of it, a grandmother hung while its standby took over, and resumed after that
  standby had died, stood fenced beside a team with no manager.  The run ended
  ``no_manager`` (chaos, seed 4).
"""

from __future__ import annotations

import enum
from collections.abc import Collection
from dataclasses import dataclass, field


class Role(enum.Enum):
    CANDIDATE = "candidate"  # capable, not (yet) holding a replica
    STANDBY = "standby"  # holds the replica of the active manager of ``term``
    ACTIVE = "active"  # the manager of ``term``
    FENCED = "fenced"  # was active, saw a newer epoch: acts no more


@dataclass(frozen=True, slots=True)
class TakeOver:
    """Become the manager of ``term``; ``failed`` is the manager whose failure caused it."""

    term: int
    failed: str
    complete: bool = True  # False: a candidate without the log (the workers resync)


@dataclass(frozen=True, slots=True)
class StepDown:
    """A manager of a newer epoch exists: stop acting (our commands are fenced anyway)."""

    term: int
    manager: str


@dataclass(frozen=True, slots=True)
class Appoint:
    """Start replicating to ``robot`` (from the first entry)."""

    robot: str


@dataclass(frozen=True, slots=True)
class Dismiss:
    """Stop replicating to ``robot`` (it failed or stopped answering)."""

    robot: str


Action = TakeOver | StepDown | Appoint | Dismiss


@dataclass(slots=True)
class Failover:
    """One manager-capable robot's view: ``Failover(me, candidates, standbys)``.

    ``candidates`` are the standby-capable robots in devolution order (``me`` among them,
    or not when this robot may only ever be the first manager).
    """

    me: str
    candidates: tuple[str, ...]
    standbys: int = 1
    role: Role = Role.CANDIDATE
    term: int = 0
    manager: str = ""
    appointed: list[str] = field(default_factory=list)  # ACTIVE: our standbys, in order
    peers: tuple[str, ...] = ()  # STANDBY: every standby of our manager, in order
    alive: set[str] = field(default_factory=set)
    failed_once: set[str] = field(default_factory=set)
    caught_up: bool = False  # STANDBY: we hold every entry the manager has
    settled: bool = False  # appoint only once the first sightings are in (see settle)
    strikes: dict[str, int] = field(default_factory=dict)  # replications not answered
    named: tuple[str, ...] = ()  # the standbys our manager's last pulse named
    team: tuple[str, ...] = ()  # every robot (for the majority rule; empty: no rule)
    max_strikes: int = 3  # ... before a robot is never appointed again

    def __post_init__(self) -> None:
        if self.standbys < 0:
            raise ValueError(f"standbys must be >= 0, got {self.standbys}")

    @property
    def active(self) -> bool:
        return self.role is Role.ACTIVE

    # --- facts -----------------------------------------------------------------------------
    def handover(self, manager: str) -> list[Action]:
        """The base station named ``manager`` (epoch 1)."""
        if self.term:
            return []
        self.term, self.manager = 1, manager
        if manager == self.me:
            self.role = Role.ACTIVE
            return self._fill()
        return []

    def health(self, robot: str, alive: bool) -> list[Action]:
        """``robot`` is alive (a pulse or token) or has failed completely."""
        if alive:
            if robot in self.alive:
                return []
            self.alive.add(robot)
            self.failed_once.discard(robot)  # back: may stand by again (module docstring)
            return self._fill() if self.active else []
        self.alive.discard(robot)
        self.failed_once.add(robot)
        if self.active and robot in self.appointed:
            self.appointed.remove(robot)
            return [Dismiss(robot), *self._fill()]
        if self.role is Role.STANDBY and not self.has_majority():
            self.deaf()  # cut off with a minority: see the module docstring
            return []
        if (
            self.role is Role.STANDBY
            and robot == self.manager
            and self.caught_up
            and self._first_live_standby()
            and self.has_majority()
        ):
            return self._take_over(complete=True)
        if self.role is Role.STANDBY and robot in self.peers:
            return self.health(self.manager, False) if self.manager not in self.alive else []
        if (
            self.role in (Role.CANDIDATE, Role.FENCED)
            and robot == self.manager
            and self.term >= 1
            and self.me in self.candidates
            and not any(s in self.alive for s in self.named if s != self.me)
            and self._first_live_candidate()
            and self.has_majority()
        ):
            return self._take_over(complete=False)
        return []

    def deaf(self) -> None:
        """We heard nothing for longer than the miss window (our own process stalled): a
        standby's replica may lack what the manager acknowledged meanwhile, so it is a
        candidate until the manager replicates to it again."""
        if self.role is Role.STANDBY:
            self.role = Role.CANDIDATE
            self.caught_up = False
            self.peers = ()

    def manager_pulse(self, term: int, manager: str, standbys: tuple[str, ...]) -> None:
        """A pulse of the active manager of epoch ``term``, naming its standbys."""
        if term != self.term or manager != self.manager or self.active:
            return
        self.named = standbys
        if self.role is Role.STANDBY and self.me not in standbys:
            self.role = Role.CANDIDATE  # dismissed: our replica no longer grows
            self.caught_up = False
            self.peers = ()

    def unresponsive(self, robot: str) -> list[Action]:
        """An appointed standby did not answer a replication in time: dismissed, and
        appointed again (it may only have been slow) until it has missed ``max_strikes``."""
        if not self.active or robot not in self.appointed:
            return []
        self.appointed.remove(robot)
        self.strikes[robot] = self.strikes.get(robot, 0) + 1
        return [Dismiss(robot), *self._fill()]

    def saw_term(self, term: int, manager: str) -> list[Action]:
        """A manager of epoch ``term`` exists (its pulse, event or replication)."""
        if term <= self.term:
            return []
        was_active = self.active
        self.term, self.manager = term, manager
        self.appointed = []
        if was_active:
            self.role = Role.FENCED
            return [StepDown(term, manager)]
        if self.role is Role.STANDBY:
            self.role = Role.CANDIDATE  # a replica of the old manager: useless now
        return []

    def replica_offered(self, term: int, manager: str, standbys: tuple[str, ...]) -> bool:
        """``manager`` of epoch ``term`` replicates to us; accept (True) unless we know a
        newer epoch (the offerer is stale: refuse, and it steps down).  The shell then says
        whether we are :meth:`caught` up."""
        if term < self.term:
            return False
        if self.role is Role.FENCED and term == self.term and manager != self.manager:
            return False  # fenced by another manager of this epoch: not this one's standby
        if self.active and term == self.term:
            return False  # two managers of one epoch: never accept the other one
        self.saw_term(term, manager)
        self.term, self.manager = term, manager
        self.role = Role.STANDBY
        self.peers = standbys
        return True

    def settle(self) -> list[Action]:
        """The robots alive at the start have been seen: appoint standbys from now on, in
        devolution order (before, the first robot seen would have been appointed, however
        low it ranks)."""
        if self.settled:
            return []
        self.settled = True
        return self._fill() if self.active else []

    def caught(self, complete: bool) -> None:
        """After a replication: do we hold every entry the manager has?"""
        self.caught_up = self.role is Role.STANDBY and complete

    # --- helpers ---------------------------------------------------------------------------
    def _take_over(self, *, complete: bool) -> list[Action]:
        failed = self.manager
        self.term += 1
        self.manager = self.me
        self.role = Role.ACTIVE
        self.appointed = []
        self.named = ()
        self.settled = True  # everyone alive has long been seen
        return [TakeOver(self.term, failed, complete), *self._fill()]

    def has_majority(self, hearing: Collection[str] | None = None) -> bool:
        """More than half of ``team`` alive in our view (us included): we can hear the team.
        With ``hearing`` (the robots whose pulses are fresh now), only those of them count:
        a robot not yet judged failed is not one we hear (see ``HealthTracker.hearing``)."""
        if not self.team:
            return True
        alive = self.alive if hearing is None else self.alive & set(hearing)
        n = len(alive & set(self.team) - {self.me}) + (self.me in self.team)
        return 2 * n > len(self.team)

    def _first_live_candidate(self) -> bool:
        for c in self.candidates:
            if c == self.me:
                return True
            if c in self.alive and c != self.manager:
                return False
        return False

    def _first_live_standby(self) -> bool:
        for s in self.peers or (self.me,):
            if s == self.me:
                return True
            if s in self.alive:
                return False
        return True

    def _fill(self) -> list[Action]:
        out: list[Action] = []
        if not self.settled:
            return out
        for c in self.candidates:
            if len(self.appointed) >= self.standbys:
                break
            if c == self.me or c in self.appointed or c in self.failed_once:
                continue
            if self.strikes.get(c, 0) >= self.max_strikes:
                continue
            if c in self.alive:
                self.appointed.append(c)
                out.append(Appoint(c))
        return out


@dataclass(slots=True)
class ReplicaProgress:
    """How far each appointed standby holds the log (``upto``: entries ``[0, upto)``;
    ``-1``: appointed but not yet told, even of an empty log — it must hear of its
    appointment, with the team and the task, before the first release)."""

    upto: dict[str, int] = field(default_factory=dict)

    def appoint(self, robot: str) -> None:
        self.upto[robot] = -1

    def dismiss(self, robot: str) -> None:
        self.upto.pop(robot, None)

    def behind(self, log_length: int) -> list[tuple[str, int]]:
        """Standbys that lack entries (or their appointment), with the first index each
        lacks (``-1``: the appointment)."""
        return [(r, u) for r, u in sorted(self.upto.items()) if u < log_length or u < 0]

    def acked(self, robot: str, upto: int) -> None:
        if robot in self.upto:
            self.upto[robot] = max(self.upto[robot], upto)
