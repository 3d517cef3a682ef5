"""Robot health as a lifecycle table: ``UNKNOWN → ALIVE ⇄ SUSPECT → FAILED → ALIVE``.

Pure: no Zenoh, no asyncio, no clock.  The manager feeds it facts with the wall time at
which it saw them (pulses and liveliness are wall-clock mechanisms, DESIGN.md principle
5) and the sim time at which to record any event.

* A pulse or a liveliness PUT makes an unseen robot ``ALIVE``.
* ``check(now)``: no pulse for more than ``suspect_after`` periods → ``SUSPECT``; for
  more than ``miss_limit`` periods → ``FAILED`` with cause ``pulse-timeout``.
* Many pulse timeouts at once (``burst`` or more, and half the robots seen or more) are
  the observer's own inbox running late — a starved process, its pulses queued — not the
  robots: each of those robots gets ``burst_grace`` more seconds, once per silence, before
  it times out (chaos on an overloaded machine: one such blip at start-up failed the whole
  team and left the manager with no standby).  A real mass failure is declared
  ``burst_grace`` later; a lost liveliness token still fails a robot at once.
* A liveliness DELETE → ``FAILED`` with cause ``liveliness`` at once.
* A pulse from a ``FAILED`` robot (it was hung and resumed, SIGCONT) → ``ALIVE`` again,
  recorded as ``readmitted``; the coordination layer takes it back as a spare.

Every move goes through :data:`TRANSITIONS`; a move not in the table raises
:class:`IllegalTransition` instead of being fixed up silently.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class Health(enum.Enum):
    UNKNOWN = "unknown"
    ALIVE = "alive"
    SUSPECT = "suspect"
    FAILED = "failed"


class Fact(enum.Enum):
    PULSE = "pulse"
    TOKEN_PUT = "token-put"
    TOKEN_DELETE = "token-delete"
    PULSE_LATE = "pulse-late"  # more than suspect_after periods without a pulse
    PULSE_TIMEOUT = "pulse-timeout"  # more than miss_limit periods without a pulse


class IllegalTransition(RuntimeError):
    pass


# (state, fact) -> (new state, event name or "" for none).
TRANSITIONS: dict[tuple[Health, Fact], tuple[Health, str]] = {
    (Health.UNKNOWN, Fact.PULSE): (Health.ALIVE, "alive"),
    (Health.UNKNOWN, Fact.TOKEN_PUT): (Health.ALIVE, "alive"),
    (Health.UNKNOWN, Fact.TOKEN_DELETE): (Health.UNKNOWN, ""),
    (Health.ALIVE, Fact.PULSE): (Health.ALIVE, ""),
    (Health.ALIVE, Fact.TOKEN_PUT): (Health.ALIVE, ""),
    (Health.ALIVE, Fact.PULSE_LATE): (Health.SUSPECT, "suspect"),
    (Health.ALIVE, Fact.PULSE_TIMEOUT): (Health.FAILED, "complete_failure"),
    (Health.ALIVE, Fact.TOKEN_DELETE): (Health.FAILED, "complete_failure"),
    (Health.SUSPECT, Fact.PULSE): (Health.ALIVE, "recovered"),
    (Health.SUSPECT, Fact.TOKEN_PUT): (Health.SUSPECT, ""),
    (Health.SUSPECT, Fact.PULSE_LATE): (Health.SUSPECT, ""),
    (Health.SUSPECT, Fact.PULSE_TIMEOUT): (Health.FAILED, "complete_failure"),
    (Health.SUSPECT, Fact.TOKEN_DELETE): (Health.FAILED, "complete_failure"),
    (Health.FAILED, Fact.PULSE): (Health.ALIVE, "readmitted"),
    (Health.FAILED, Fact.TOKEN_PUT): (Health.FAILED, ""),
    (Health.FAILED, Fact.TOKEN_DELETE): (Health.FAILED, ""),
}

CAUSES = {Fact.TOKEN_DELETE: "liveliness", Fact.PULSE_TIMEOUT: "pulse-timeout"}


@dataclass(frozen=True, slots=True)
class HealthEvent:
    """One recorded change: ``event`` is ``alive``/``suspect``/``recovered``/
    ``complete_failure``/``readmitted``; ``cause`` is ``liveliness`` or ``pulse-timeout``
    for complete failures, else the fact's name."""

    robot: str
    event: str
    cause: str
    wall_time: float
    sim_time: float


@dataclass(slots=True)
class _Entry:
    health: Health = Health.UNKNOWN
    last_pulse_wall: float = -1.0
    token: bool = False
    failed_at: float = -1.0  # wall time of the last move to FAILED
    grace_until: float = -1.0  # a burst's extra time (see the module docstring) ends here
    graced_pulse: float = -2.0  # ... given for the silence after this pulse (once each)


@dataclass(slots=True)
class HealthTracker:
    """Health of a set of robots.  ``pulse_period`` in wall seconds."""

    robots: tuple[str, ...]
    pulse_period: float = 0.1
    miss_limit: int = 3
    suspect_after: float = 1.5
    burst: int = 3  # timeouts at once that mean our own inbox is late (0: never)
    burst_grace: float = 2.0  # wall seconds more such robots get
    bursts: int = 0  # bursts forgiven so far
    _entries: dict[str, _Entry] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.pulse_period <= 0:
            raise ValueError(f"pulse_period must be > 0, got {self.pulse_period}")
        if self.miss_limit < 1:
            raise ValueError(f"miss_limit must be >= 1, got {self.miss_limit}")
        if not 0 < self.suspect_after <= self.miss_limit:
            raise ValueError(f"suspect_after must be in (0, miss_limit], got {self.suspect_after}")
        self._entries = {r: _Entry() for r in self.robots}

    def health(self, robot: str) -> Health:
        return self._entries[robot].health

    def has_token(self, robot: str) -> bool:
        return self._entries[robot].token

    def last_pulse(self, robot: str) -> float:
        return self._entries[robot].last_pulse_wall

    def forgive(self, seconds: float) -> None:
        """The observer itself was stalled for ``seconds``: do not count that against
        anyone's pulses (their pulses may be waiting in our inbox)."""
        for e in self._entries.values():
            if e.last_pulse_wall >= 0:
                e.last_pulse_wall += seconds

    def gone(self, wall: float, grace: float) -> frozenset[str]:
        """Robots to treat as completely failed for coordination: seen once and now without
        a liveliness token, or failed by pulse timeout for more than ``grace`` wall seconds.

        A robot whose pulses were merely late (a loaded machine) and came back within the
        grace never reaches the coordination layer, so a slow host cannot make two runs
        of the same scenario decide differently; a real hang (SIGSTOP) loses its token
        after its lease anyway, and a hang inside Python is caught by the grace.
        """
        out = set()
        for robot, e in self._entries.items():
            if e.health is Health.UNKNOWN:
                continue
            if not e.token and e.health is Health.FAILED:
                out.add(robot)
            elif e.health is Health.FAILED and wall - e.failed_at > grace:
                out.add(robot)
        return frozenset(out)

    def hearing(self, wall: float) -> frozenset[str]:
        """Robots heard within the miss window at wall time ``wall``: a pulse no older than
        ``miss_limit`` periods.  Unlike ``gone``, a burst's grace does not count as hearing a
        robot: cut off from the team, an observer times out the robots whose last pulses
        came first one by one (too few at once for a burst, so they fail outright) and
        gives the rest the grace.  Counted as heard, those were a majority for a cut
        standby: it took over from a live manager inside its partition (chaos, seed 16)."""
        window = self.miss_limit * self.pulse_period
        return frozenset(
            r for r, e in self._entries.items()
            if e.health in (Health.ALIVE, Health.SUSPECT) and e.last_pulse_wall >= 0
            and wall - e.last_pulse_wall <= window  # (forgive() may put it ahead of wall)
        )  # fmt: skip

    def snapshot(self) -> dict[str, Health]:
        return {r: e.health for r, e in self._entries.items()}

    def _apply(self, robot: str, fact: Fact, wall: float, sim: float) -> HealthEvent | None:
        entry = self._entries.get(robot)
        if entry is None:
            return None  # not a robot of this team (e.g. the world or the base station)
        try:
            new, event = TRANSITIONS[(entry.health, fact)]
        except KeyError:
            raise IllegalTransition(
                f"{robot}: {fact.value} in state {entry.health.value}"
            ) from None
        if new is Health.FAILED and entry.health is not Health.FAILED:
            entry.failed_at = wall
        entry.health = new
        if not event:
            return None
        return HealthEvent(robot, event, CAUSES.get(fact, fact.value), wall, sim)

    def on_pulse(self, robot: str, wall: float, sim: float) -> HealthEvent | None:
        entry = self._entries.get(robot)
        if entry is not None:
            entry.last_pulse_wall = wall
        return self._apply(robot, Fact.PULSE, wall, sim)

    def on_token(self, robot: str, present: bool, wall: float, sim: float) -> HealthEvent | None:
        entry = self._entries.get(robot)
        if entry is not None:
            entry.token = present
            if present and entry.health is Health.UNKNOWN:
                entry.last_pulse_wall = wall  # start the pulse clock at first sight
        return self._apply(robot, Fact.TOKEN_PUT if present else Fact.TOKEN_DELETE, wall, sim)

    def check(self, wall: float, sim: float) -> list[HealthEvent]:
        """Judge pulse deadlines at wall time ``wall``; return the events, robots by name."""
        out: list[HealthEvent] = []
        facts: dict[str, Fact] = {}
        for robot in sorted(self._entries):
            entry = self._entries[robot]
            if entry.health not in (Health.ALIVE, Health.SUSPECT) or entry.last_pulse_wall < 0:
                continue
            silent = wall - entry.last_pulse_wall
            if silent > self.miss_limit * self.pulse_period and wall >= entry.grace_until:
                facts[robot] = Fact.PULSE_TIMEOUT
            elif silent > self.suspect_after * self.pulse_period:
                facts[robot] = Fact.PULSE_LATE
        self._forgive_burst(facts, wall)
        for robot, fact in facts.items():
            ev = self._apply(robot, fact, wall, sim)
            if ev is not None:
                out.append(ev)
        return out

    def _forgive_burst(self, facts: dict[str, Fact], wall: float) -> None:
        """Turn a burst of first timeouts into lateness with ``burst_grace`` more time."""
        fresh = [
            r for r, f in facts.items()
            if f is Fact.PULSE_TIMEOUT
            and self._entries[r].graced_pulse != self._entries[r].last_pulse_wall
        ]  # fmt: skip
        seen = sum(e.health is not Health.UNKNOWN for e in self._entries.values())
        if not self.burst or len(fresh) < max(self.burst, seen // 2):
            return
        self.bursts += 1
        for r in fresh:
            entry = self._entries[r]
            entry.graced_pulse, entry.grace_until = entry.last_pulse_wall, wall + self.burst_grace
            facts[r] = Fact.PULSE_LATE


@dataclass(slots=True)
class TokenLosses:
    """Liveliness DELETEs held ``hold`` wall seconds before they count.

    When many tokens go within one hold (``burst`` or more, and half the ``population`` or
    more), it is the observer's own link to the router that dropped — a starved process
    outliving its lease, a router restart — not the robots: those losses (and stragglers
    of the same burst) are dropped, and pulses or a later DELETE judge the robots.  Found
    by ``fcoord chaos`` on an overloaded machine, where one such blip made a manager fail
    its whole team, and the world drop everyone from its barrier.
    """

    population: int
    hold: float = 0.015
    burst: int = 3
    _held: dict[str, float] = field(default_factory=dict)
    _ignore_until: float = float("-inf")

    def lost(self, robot: str, wall: float) -> None:
        self._held.setdefault(robot, wall)

    def back(self, robot: str) -> None:
        self._held.pop(robot, None)

    def next_due(self) -> float | None:
        """When the earliest loss still held ripens (wall seconds), or ``None``: a caller
        that judged too early — a timer of an event loop whose clock is not this one, as
        uvloop's millisecond timers are not ``time.monotonic`` — looks again then."""
        live = [t for t in self._held.values() if t > self._ignore_until]
        return min(live) + self.hold if live else None

    def due(self, wall: float) -> tuple[list[tuple[str, float]], list[str]]:
        """(losses that count now, each with the wall time it was seen; a burst taken for
        our own link), robots by name."""
        for r in [r for r, t in self._held.items() if t <= self._ignore_until]:
            del self._held[r]
        ripe = [t for t in self._held.values() if wall - t >= self.hold]
        if not ripe:
            return [], []
        first = min(ripe)
        together = sorted(r for r, t in self._held.items() if t - first <= self.hold)
        if len(together) >= max(self.burst, self.population // 2):
            self._ignore_until = max(self._held[r] for r in together) + self.hold
            for r in together:
                del self._held[r]
            return [], together
        counted = sorted((r, t) for r, t in self._held.items() if wall - t >= self.hold)
        for r, _ in counted:
            del self._held[r]
        return counted, []
