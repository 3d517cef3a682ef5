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
* A robot that has failed once (completely) is never appointed again: the world dropped it
  from the superstep barrier when its token went, so it could not act as manager.
"""

from __future__ import annotations

import enum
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
            return self._fill() if self.active else []
        self.alive.discard(robot)
        self.failed_once.add(robot)
        if self.active and robot in self.appointed:
            self.appointed.remove(robot)
            return [Dismiss(robot), *self._fill()]
        if (
            self.role is Role.STANDBY
            and robot == self.manager
            and self.caught_up
            and self._first_live_standby()
        ):
            failed = self.manager
            self.term += 1
            self.manager = self.me
            self.role = Role.ACTIVE
            self.appointed = []
            self.settled = True  # everyone alive has long been seen
            return [TakeOver(self.term, failed), *self._fill()]
        if self.role is Role.STANDBY and robot in self.peers:
            return self.health(self.manager, False) if self.manager not in self.alive else []
        return []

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
        if term < self.term or self.role is Role.FENCED:
            return False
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
