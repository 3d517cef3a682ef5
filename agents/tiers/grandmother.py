"""Level B: the grandmother — the active manager, or a standby ready to take over.

Every grandmother reads the base station's handover (the group task and the team).  The
one it names manages (epoch 1): it tracks every other robot's health through
:class:`protocol.health.HealthTracker`, fed by pulses and liveliness PUT/DELETE, records
events (complete failure with cause ``liveliness`` or ``pulse-timeout``, re-admission as a
spare, takeovers, …) as JSON lines and on ``manager/events``, answers ``manager/status``
queries with its health table, and steps the manager brain with the world.

Failover (:mod:`agents.coordination.failover` decides; this shell carries it out):

* **Primary–backup.**  The manager's standbys (the next ``[manager] standbys`` capable
  grandmothers) each hold a replica: the manager ships every input its brain was handed
  (:class:`~protocol.messages.ReplicaEntry`, a query on ``<standby>/replica``) and
  publishes that release's mails — acknowledgements of patches among them — only once
  each standby has answered that it holds it.  A standby steps its own copy of the brain on
  the same entries, so it knows the allocation, the monitoring windows, the global map and
  every acknowledged patch — when CPU is spare, never more than ``REPLICA_LAG`` entries
  behind, and all of them before a takeover (``Manager._pace``).  A new standby is sent
  the log from its first entry.
* **Takeover.**  A standby that sees the manager fail (its token goes, or its pulses stop
  for ``miss_limit`` periods plus ``takeover_grace``) and is the first live standby takes
  over with the next epoch: its replica becomes the brain, its first step tells every
  worker its tasks again (so they mail the new manager and resend what was never
  acknowledged), its pulses carry the epoch, and it appoints a new standby.
* **Fencing.**  The manager's mails and events carry its epoch; receivers drop older
  ones.  A manager that sees a newer epoch (a pulse, an event, a refused replication)
  steps down: it publishes nothing from then on and records ``step_down``.
"""

from __future__ import annotations

import asyncio
import fcntl
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from agents.coordination.failover import (
    Action,
    Appoint,
    Dismiss,
    Failover,
    ReplicaProgress,
    Role,
    StepDown,
    TakeOver,
)
from agents.coordination.team import (
    TeamConfig,
    TeamConfigError,
    parse_team,
    select_manager,
    standby_candidates,
)
from protocol.bodies import GroupTask, Patch, PatchAck
from protocol.brain import Brain, IdleBrain, StepInput, StepOutput
from protocol.codec import encode
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.health import Health, HealthEvent, HealthTracker, TokenLosses
from protocol.mapgrid import encode_grid
from protocol.messages import (
    Event,
    Handover,
    HandoverAck,
    HealthEntry,
    HealthTable,
    Mail,
    MapSnapshot,
    Message,
    Pulse,
    ReplicaAck,
    ReplicaEntry,
    Replicate,
    Status,
    WorldStatus,
)
from protocol.runtime.history import History, distinct_cells
from protocol.runtime.load import CpuProbe
from protocol.runtime.session import Runtime
from protocol.runtime.stepping import Stepper

log = logging.getLogger("fcoord.manager")

DOUBLED_EVERY_S = 10.0  # wall seconds between two credentials_twice events of one robot
EPOCHS_PER_TERM = 2**32  # a manager of term t numbers its allocations from t · 2³² on
MAP_PERIOD_S = 5.0  # sim seconds between the active manager's map snapshots (views, recordings)
REPLICA_CHUNK = 64  # log entries per replication query, at most
REPLICA_BYTES = 2 * 1024 * 1024  # ... and about this many bytes (the codec caps at 4 MiB)
REPLICA_LAG = 256  # entries a standby may hold unstepped while no CPU is spare
REPLICA_PROBE_S = 0.05  # wall seconds between two looks for spare CPU


def _fits(msg: Replicate, team: str) -> bool:
    try:
        return len(encode(msg, team)) <= REPLICA_BYTES
    except LocalProtocolError:  # over the codec's own cap
        return False


def default_manager_brain(name: str, team: TeamConfig, task: GroupTask) -> Brain:
    from agents.brains.manager import ManagerBrain

    return ManagerBrain(name, team, task)


BrainFactory = Callable[[str, TeamConfig, GroupTask], Brain]


@dataclass(slots=True)
class Manager:
    events_path: Path | None = None
    pulse_period: float = 0.1
    miss_limit: int = 3
    check_period: float = 0.01  # wall seconds between pulse-deadline checks
    hang_grace: float = 2.0  # wall seconds a pulse-timeout must last to reach coordination
    takeover_grace: float = 0.5  # ... and to make a standby take over (token loss: at once)
    candidate_delay: float = 1.5  # wall seconds since the manager's last pulse before a
    # candidate (no live standby) takes over: a live standby's takeover reaches it first
    replica_timeout: float = 1.0  # wall seconds a standby has to answer a replication
    settle_after: float = 0.3  # wall seconds of first sightings before appointing standbys
    delete_hold: float = 0.015  # wall seconds a token DELETE waits (protocol.health.TokenLosses)
    brain_factory: BrainFactory = default_manager_brain
    brain_thread: bool = True  # a long step in a thread, a short one inline (Stepper.in_thread)
    # Wall clock for pulses and failure detection (the only wall-time facts a manager uses;
    # DESIGN.md principle 5), injectable for tests.
    clock: Callable[[], float] = time.time
    drop: Callable[[Mail], bool] | None = None  # test hook: lose mail at the sender
    history: History = field(default_factory=lambda: History(None))
    team: TeamConfig | None = None
    task: GroupTask | None = None
    tracker: HealthTracker | None = None
    failover: Failover | None = None
    ever_failed: set[str] = field(default_factory=set)
    readmitted: set[str] = field(default_factory=set)
    roles: dict[str, str] = field(default_factory=dict)
    reported_rejects: dict[str, int] = field(default_factory=dict)
    reported_reasons: dict[str, dict[str, int]] = field(default_factory=dict)
    log: list[ReplicaEntry] = field(default_factory=list)
    progress: ReplicaProgress = field(default_factory=ReplicaProgress)
    acked: dict[str, list[np.ndarray]] = field(default_factory=dict)
    _named: str = ""  # the manager the handover named
    _team_toml: str = ""
    _handed: asyncio.Event = field(default_factory=asyncio.Event)
    _events_file: IO[str] | None = None
    _rt: Runtime | None = None
    _brain: Brain | None = None  # the manager brain (active) or its replica (standby)
    _replica_of: str = ""  # whose brain our replica copies
    _unapplied: int = 0  # entries of ``log`` held but not yet stepped through the replica
    _pacer: asyncio.Handle | None = None  # the next look at whether to step one
    _probe: CpuProbe = field(default_factory=CpuProbe)
    _stepper: Stepper | None = None
    _held: dict[str, list[str]] = field(default_factory=dict)
    _standbys: frozenset[str] = frozenset()  # standby_candidates(team), fixed with the team
    _gone_told: frozenset[str] = frozenset()  # the robots a ``gone`` event announced
    _replicating: asyncio.Lock = field(default_factory=asyncio.Lock)
    _losses: TokenLosses | None = None
    _catch_up: asyncio.Event = field(default_factory=asyncio.Event)
    _map_due: float = 0.0  # sim time of the next map snapshot
    _map_sent: tuple[int, int] = (-1, -1)  # (revision, term) of the last snapshot sent
    _map_seq: int = 0
    _map_final: bool = False
    _doubled_said: dict[str, float] = field(default_factory=dict)

    @property
    def active(self) -> bool:
        return self.failover is not None and self.failover.active

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.handover, self.on_handover, (Handover,))
        rt.serve_queries(rt.keys.status, self.on_status_query)
        rt.serve_queries(rt.keys.replica(rt.name), self.on_replicate)
        await self._handed.wait()
        assert self.team is not None and self.failover is not None
        actions = self.failover.handover(self._named)
        if self.active:
            rt.term = self.failover.term
            self.record(HealthEvent(rt.name, "manager", "handover", self.clock(), rt.sim_time))
        rt.on_doubled = self.on_doubled
        rt.subscribe(rt.keys.all_pulses, self.on_pulse, (Pulse,))
        rt.watch_liveliness(rt.keys.all_alive, self.on_token)
        rt.subscribe(rt.keys.all_reports, self.on_report, (Status,))
        rt.subscribe(rt.keys.events, self.on_event, (Event,))
        rt.subscribe(rt.keys.world_status, self.on_world_status, (WorldStatus,))
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._check_loop(rt))
                tg.create_task(self._replicator(rt))
                if self.task is not None:
                    brain: Brain = IdleBrain()
                    if self.active:
                        brain = self._brain = self.brain_factory(rt.name, self.team, self.task)
                    self._stepper = Stepper(
                        brain,
                        health=self._health_facts,
                        on_output=self._on_output,
                        before_publish=self._before_publish,
                        in_thread=self.brain_thread,
                        peers=self.team.early_peers_of(rt.name),
                        drop=self.drop,
                        term=rt.term,
                    )
                    tg.create_task(self._stepper.run(rt))
                self._apply(actions)
        finally:
            if self._pacer is not None:  # a stopped standby steps its replica no more
                self._pacer.cancel()
                self._pacer = None
            if self._events_file is not None:
                self._events_file.close()
            self.history.close()
            if self.events_path is not None and self.active:
                self.write_final(self.events_path.parent)

    async def _check_loop(self, rt: Runtime) -> None:
        assert self.tracker is not None and self.failover is not None
        last = self.clock()
        settle_at = last + self.settle_after
        majority_since: float | None = None  # since when we have heard most of the team
        while True:
            now = self.clock()
            lag = now - last - self.check_period
            if lag > self.pulse_period:
                # Our own loop was stalled: we did not listen, so nobody missed a pulse.
                log.warning("manager stalled for %.0f ms; not counted against pulses", lag * 1000)
                self.tracker.forgive(lag)
                if lag > self.miss_limit * self.pulse_period:
                    self.failover.deaf()
            last = now
            self._judge_deletes(now)
            bursts = self.tracker.bursts
            for ev in self.tracker.check(now, rt.sim_time):
                self.record(ev)
            if self.active:
                self._tell_gone(now, rt.sim_time)
            if self.tracker.bursts > bursts:
                log.warning("many pulses late at once: our own inbox is behind or our link "
                            "is down; %.1f s more before they count", self.tracker.burst_grace)
                self.failover.deaf()  # whatever we hold may have stopped growing
            fo = self.failover
            if not fo.settled and now >= settle_at:
                self._apply(fo.settle())
            # Back in the majority (a healed cut): the manager judged failed while we could
            # not hear it may be alive; its pulses come within the miss window, so it is
            # not acted on before.  (Its peers' pulses came back first in a chaos run, and
            # the standby took over from a live manager.)  Only robots heard now count:
            # cut off, a standby fails the first few robots to fall silent outright and
            # gives the rest a burst's grace; counting those, it took over from a live
            # manager inside its partition (chaos, seed 16).
            if fo.has_majority(self.tracker.hearing(now)):
                majority_since = now if majority_since is None else majority_since
            else:
                majority_since = None
            heard = (majority_since is not None
                     and now - majority_since > self.miss_limit * self.pulse_period)
            if not heard:
                pass
            elif fo.role is Role.STANDBY and fo.manager in self.tracker.gone(
                now, self.takeover_grace
            ):
                self._apply(fo.health(fo.manager, False))
            elif (
                fo.role in (Role.CANDIDATE, Role.FENCED)
                and fo.term >= 1
                and fo.manager in self.tracker.gone(now, self.takeover_grace)
                and now - self.tracker.last_pulse(fo.manager) > self.candidate_delay
            ):  # no standby took over (a newer epoch would have named another manager)
                self._apply(fo.health(fo.manager, False))
            await asyncio.sleep(self.check_period)

    def _tell_gone(self, now: float, sim_time: float) -> None:
        """Record a ``gone`` event for each robot that has just joined the set the brain is
        told is completely failed (:meth:`_health_facts`): a token lost, or a pulse-timeout
        held for ``hang_grace``.  ``complete_failure`` comes first (the runtime's verdict);
        ``gone`` says coordination will act on it at the manager's next release.  The
        scenario driver holds a breakpoint until it, so that a hung robot (SIGSTOP: its
        token outlives it by a session lease) is acted on at the same sim time however
        long the lease took in wall time.  A new manager announces what it finds gone."""
        assert self.tracker is not None
        gone = self.tracker.gone(now, self.hang_grace)
        for robot in sorted(gone - self._gone_told):
            cause = "pulse-timeout" if self.tracker.has_token(robot) else "liveliness"
            self.record(HealthEvent(robot, "gone", cause, now, sim_time))
        self._gone_told = gone

    def _health_facts(self) -> tuple[frozenset[str], frozenset[str]]:
        """Robots the runtime saw fail completely, and those re-admitted since (for the brain)."""
        if self.tracker is None:
            return frozenset(), frozenset()
        return self.tracker.gone(self.clock(), self.hang_grace), frozenset(self.readmitted)

    # --- failover ------------------------------------------------------------------------
    def _apply(self, actions: list[Action]) -> None:
        rt = self._rt
        assert rt is not None and self.failover is not None
        if actions:
            self._apply_actions(rt, actions)
        fo = self.failover
        rt.standbys = tuple(fo.appointed) if fo.active else ()

    def _apply_actions(self, rt: Runtime, actions: list[Action]) -> None:
        assert self.failover is not None
        for act in actions:
            if isinstance(act, TakeOver):
                self._take_over(rt, act)
            elif isinstance(act, StepDown):
                self._step_down(rt, act)
            elif isinstance(act, Appoint):
                log.info("%s appointed standby (epoch %d)", act.robot, self.failover.term)
                self.progress.appoint(act.robot)
                self.roles[act.robot] = "standby"
                self._catch_up.set()
            elif isinstance(act, Dismiss):
                log.warning("standby %s dismissed", act.robot)
                self.progress.dismiss(act.robot)
                if self.roles.get(act.robot) == "standby":
                    self.roles[act.robot] = "failed"

    def _take_over(self, rt: Runtime, act: TakeOver) -> None:
        assert self.tracker is not None
        last = self.tracker.last_pulse(act.failed)
        latency_ms = (self.clock() - last) * 1000 if last >= 0 else -1.0
        stepped, t0 = self._unapplied, time.perf_counter()
        self.apply_held()  # the replica's lag (see _pace), before it becomes the brain
        stepped_ms = (time.perf_counter() - t0) * 1000
        rt.term = act.term
        self.progress = ReplicaProgress()
        cause = "pulse-timeout" if self.tracker.has_token(act.failed) else "liveliness"
        self.roles[act.failed] = "failed"
        self.roles[rt.name] = "manager"
        entries = len(self.log)
        if not act.complete:
            # No log of the old manager (we were no standby): a fresh brain, devolving
            # again, which asks every worker for its whole map (failover docstring).
            self.log, self.acked, self._held = [], {}, {}
            self._replica_of = ""
            if self.team is not None and self.task is not None:
                self._brain = self.brain_factory(rt.name, self.team, self.task)
            log.warning("taking over without %s's log: asking every worker for its map",
                        act.failed)  # fmt: skip
        if self._brain is not None and hasattr(self._brain, "take_over"):
            self._brain.take_over(rt.name, resync=not act.complete,
                                  epoch_floor=act.term * EPOCHS_PER_TERM)
        if self._stepper is not None:
            self._stepper.term = act.term
            if self._brain is not None:
                self._stepper.brain = self._brain
        now = self.clock()
        self.record(HealthEvent(act.failed, "manager_failed", cause, now, rt.sim_time))
        detail = {"epoch": act.term, "from": act.failed, "entries": entries,
                  "complete": act.complete,
                  "since_last_pulse_ms": round(latency_ms, 1),
                  "replica_lag": stepped, "replica_lag_ms": round(stepped_ms, 1)}  # fmt: skip
        self.record(HealthEvent(rt.name, "takeover", f"epoch {act.term}", now, rt.sim_time),
                    json.dumps(detail, sort_keys=True))  # fmt: skip
        self.history.record("takeover", term=act.term, manager=rt.name, failed=act.failed)

    def _step_down(self, rt: Runtime, act: StepDown) -> None:
        old = rt.term or 0
        rt.term = None
        if self._stepper is not None:
            self._stepper.term = None
            self._stepper.brain = IdleBrain()
        self._brain = None
        log.warning("epoch %d (manager %s) is newer than ours (%d): stepping down",
                    act.term, act.manager, old)  # fmt: skip
        self.record(
            HealthEvent(rt.name, "step_down", f"epoch {act.term}", self.clock(), rt.sim_time),
            json.dumps({"epoch": old, "newer": act.term, "manager": act.manager}),
            force=True,
            term=old,
        )
        self.history.record("step_down", term=old, newer=act.term, manager=act.manager)

    async def _before_publish(self, inp: StepInput, out: StepOutput) -> bool:
        """Primary–backup: our standbys hold this release before anything goes out."""
        fo = self.failover
        if fo is None or fo.role is Role.FENCED:
            return False  # a stale manager answers with nothing (only its Done)
        if not fo.active:
            return True  # a standby's idle answer (its Done keeps the world's barrier)
        if not fo.settled:
            self._apply(fo.settle())  # the first release: appoint now, catch up below
        self.log.append(
            ReplicaEntry(
                index=len(self.log),
                term=fo.term,
                step=inp.step,
                now=inp.now,
                mails=inp.mails,
                failed=tuple(sorted(inp.failed)),
                readmitted=tuple(sorted(inp.readmitted)),
            )
        )
        await self._replicate()
        return fo.active

    async def _replicator(self, rt: Runtime) -> None:
        """Bring newly appointed standbys up to date between releases too."""
        while True:
            await self._catch_up.wait()
            self._catch_up.clear()
            if self.active:
                await self._replicate()

    async def _replicate(self) -> None:
        rt = self._rt
        fo = self.failover
        assert rt is not None and fo is not None
        async with self._replicating:
            for _ in range(64):  # standbys appointed while we replicate are caught up too
                behind = self.progress.behind(len(self.log))
                if not behind or not fo.active:
                    return
                for robot, upto in behind:
                    try:
                        await self._push(rt, fo, robot, upto)
                    except LocalProtocolError as exc:  # our fault, not the standby's
                        log.error("cannot replicate to %s: %s", robot, exc)
                        self._apply(fo.unresponsive(robot))

    async def _push(self, rt: Runtime, fo: Failover, robot: str, upto: int) -> None:
        first = upto <= 0
        upto = max(upto, 0)
        n = REPLICA_CHUNK
        while True:
            batch = tuple(self.log[upto : upto + n])
            msg = Replicate(
                sender=rt.name,
                term=fo.term,
                manager=rt.name,
                entries=batch,
                standbys=tuple(fo.appointed),
                log_length=len(self.log),
                team_toml=self._team_toml if first else "",
                task=self.task if first else None,
            )
            # Entries carry map patches: a catch-up of many must stay under the payload cap.
            if len(batch) <= 1 or _fits(msg, rt.config.team_id):  # one entry: as it is
                break
            n //= 2
        # The first push builds the replica (a new process imports the brain, parses the
        # team): give it longer than one release.
        within = self.replica_timeout * (5 if first else 1)
        replies = await rt.query(rt.keys.replica(robot), within, payload=msg)
        ack = next((r for r in replies if isinstance(r, ReplicaAck)), None)
        if ack is None:
            log.warning("standby %s did not hold entries %d+ in %.1f s", robot, upto,
                        within)  # fmt: skip
            self._apply(fo.unresponsive(robot))
        elif ack.refused:
            self._apply(fo.saw_term(ack.term, robot))
        elif ack.upto <= upto and batch:
            self._apply(fo.unresponsive(robot))  # it took nothing: do not loop on it
        else:
            self.progress.acked(robot, ack.upto)

    def on_replicate(self, key: str, payload: bytes) -> ReplicaAck:
        """We are asked to hold the manager's log (query on ``<me>/replica``)."""
        rt = self._rt
        assert rt is not None
        msg = rt.decode(key, payload)
        if not isinstance(msg, Replicate) or msg.manager != msg.sender:
            raise RemoteProtocolError("not a replicate from its manager", key=key, sender="?",
                                      code="wrong_kind")
        if self.team is None and msg.team_toml:
            first = select_manager(parse_team(msg.team_toml, source="replica"))
            named = msg.manager if msg.term == 1 else first
            self._adopt(msg.team_toml, msg.task, named, key, msg.sender)
        fo = self.failover
        if fo is None or self.team is None:
            return ReplicaAck(sender=rt.name, term=0, upto=0, refused=False)  # not ready yet
        if fo.term == 0:
            fo.handover(self._named)  # run() has not seen it yet: the same fact, first
        before = fo.role
        if not fo.replica_offered(msg.term, msg.manager, msg.standbys):
            return ReplicaAck(sender=rt.name, term=fo.term, upto=0, refused=True)
        if before is Role.ACTIVE:
            self._step_down(rt, StepDown(msg.term, msg.manager))
        if msg.team_toml or self._replica_of != msg.manager:
            self._reset_replica(msg)
        for entry in msg.entries:
            if entry.index == len(self.log):
                self.log.append(entry)
                self._unapplied += 1
        self._pace()
        fo.caught(len(self.log) >= msg.log_length)
        # Holding the entries is what the ack promises (primary-backup); stepping them
        # through the replica is a cache of that log, filled later (see _pace), so the
        # manager's release never waits for a second brain step.  Whoever reads the
        # replica applies what is held first.
        return ReplicaAck(sender=rt.name, term=msg.term, upto=len(self.log))

    def _pace(self) -> None:
        """Step the held entries when CPU is spare, and at once beyond REPLICA_LAG.

        The replica is read only at a takeover (and by a status query), which apply what
        is held first; stepping it as entries come took CPU from whoever shares it — the
        whole team when robots are tasks of one process (a twentieth of a Table 1 run),
        the other robots' processes on a busy machine.  So a standby steps its replica
        when neither its own process nor the machine is busy, one entry per turn of the
        event loop (its pulses and checks go on between them), and never holds more than
        REPLICA_LAG unstepped: a takeover steps at most that many (about 0.5 s of one
        core) before it acts.  What the replica holds after N entries is the same
        whenever they were stepped: stepping is deterministic in the entries."""
        if self._pacer is not None or not self._unapplied:
            return
        loop = asyncio.get_running_loop()
        if self._unapplied > REPLICA_LAG:
            self._pacer = loop.call_soon(self._pace_step, False)
        else:
            self._pacer = loop.call_later(REPLICA_PROBE_S, self._pace_step, False)

    def _pace_step(self, draining: bool) -> None:
        """One look (or, ``draining``, one more entry of a drain begun when CPU was spare)."""
        self._pacer = None
        if not self._unapplied:
            return
        if not draining and self._unapplied <= REPLICA_LAG:
            draining = self._probe.spare()
            if not draining:
                self._pace()
                return
        self._apply_next()
        if not self._unapplied:
            self._probe.reset()  # our own stepping is no sign of anyone else's work
            return
        self._pacer = asyncio.get_running_loop().call_soon(self._pace_step, draining)

    def _apply_next(self) -> None:
        """Step the replica through the oldest entry held but not yet applied."""
        entry = self.log[len(self.log) - self._unapplied]
        self._unapplied -= 1
        self._apply_entry(entry)

    def apply_held(self) -> None:
        """Step the replica through the entries held but not yet applied, in log order."""
        while self._unapplied:
            self._apply_next()

    async def _apply_held_yielding(self) -> None:
        """:meth:`apply_held`, letting the event loop run between entries (a standby's
        pulses and deadline checks must not stall behind it)."""
        while self._unapplied:
            self._apply_next()
            await asyncio.sleep(0)

    def _reset_replica(self, msg: Replicate) -> None:
        assert self.team is not None
        task = msg.task or self.task
        self.log = []
        self.acked = {}
        self._held = {}
        self._unapplied = 0
        self._replica_of = msg.manager
        self._brain = (
            self.brain_factory(msg.manager, self.team, task) if task is not None else None
        )
        log.info("holding a replica of %s (epoch %d)", msg.manager, msg.term)

    def _apply_entry(self, e: ReplicaEntry) -> None:
        if self._brain is None:
            return
        inp = StepInput(
            step=e.step,
            now=e.now,
            mails=e.mails,
            failed=frozenset(e.failed),
            readmitted=frozenset(e.readmitted),
        )
        out = self._brain.step(inp)
        self._bookkeep(inp, out)

    # --- outputs -------------------------------------------------------------------------
    def _on_output(self, inp: StepInput, out: StepOutput) -> None:
        if not self.active:
            return
        rt = self._rt
        assert rt is not None
        for rec in out.records:
            self.record(
                HealthEvent(rec.robot, rec.event, rec.cause, self.clock(), inp.now), rec.detail
            )
        if inp.now >= self._map_due:
            self._map_due = inp.now + MAP_PERIOD_S
            self.publish_map(inp.now)
        roles = self._bookkeep(inp, out)
        if roles is not None:
            self.record(
                HealthEvent(rt.name, "roles", "", self.clock(), inp.now),
                json.dumps({"roles": roles}, sort_keys=True),
            )

    def _bookkeep(self, inp: StepInput, out: StepOutput) -> dict[str, list[str]] | None:
        """What the shell keeps beside the brain (acknowledged cells, roles) — the same on
        the manager and on its replicas.  Returns the roles when they changed."""
        self._note_acks(inp, out)
        allocation = getattr(self._brain, "allocation", None)
        if allocation is None or self.team is None:
            return None
        managers = self._standbys | {self._named}
        held = {
            r.name: list(allocation.tasks_of(r.name))
            for r in self.team.robots
            if r.name not in managers
        }
        if held == self._held:
            return None
        self._held = held
        for robot, tasks in held.items():
            self.roles[robot] = "+".join(tasks) if tasks else "spare"
        return held

    def _note_acks(self, inp: StepInput, out: StepOutput) -> None:
        """Keep, per robot, every map cell the manager has acknowledged (for audits)."""
        patches = {
            (sender, body.seq): body.cells for sender, body in inp.mails if isinstance(body, Patch)
        }
        for to, body in out.mails:
            if isinstance(body, PatchAck) and (to, body.seq) in patches:
                cells = np.frombuffer(patches[(to, body.seq)], dtype="<i4")
                self.acked.setdefault(to, []).append(cells.astype(np.int32))

    def publish_map(self, now: float, *, final: bool = False) -> None:
        """Publish the global map (``manager/map``) if it changed since the last snapshot:
        for watchers and recordings only — no robot decides on it."""
        rt = self._rt
        brain_map = getattr(self._brain, "map", None)
        if rt is None or brain_map is None or not self.active or self.task is None:
            return
        term = rt.term or 0
        mark = (int(brain_map.revision), term)
        if mark == self._map_sent and not final:
            return
        if not rt.listened(rt.keys.map):
            return  # nobody watching: built once someone is (the mark stays unsent)
        self._map_sent = mark
        self._map_seq += 1
        rows, cols = brain_map.shape
        rt.publish(
            rt.keys.map,
            MapSnapshot(
                sender=rt.name, sim_time=now, term=term, seq=self._map_seq, rows=rows,
                cols=cols, resolution=self.task.cell_size,
                cells=encode_grid(brain_map.states()), bog=self.task.bog_bits, final=final,
            ),
        )  # fmt: skip

    def write_final(self, run_dir: Path) -> None:
        """The global map (OccupancyGrid states) and each robot's acknowledged cells, and
        ``final.json`` (the writer and its epoch) — unless a manager of a newer epoch wrote
        them already.  A manager hung until the run's end is resumed to be stopped
        (SIGCONT, SIGTERM) still believing itself active, since it never heard of the
        takeover; writing its stale map over its successor's would drop every cell
        acknowledged since (a file lock orders the two writers)."""
        brain_map = getattr(self._brain, "map", None)
        rt = self._rt
        if brain_map is None or rt is None:
            return
        ours = rt.term if rt.term is not None else 0
        with open(run_dir / ".final.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released as the file closes
            mark = run_dir / "final.json"
            try:
                wrote = json.loads(mark.read_text(encoding="utf-8"))
                newer = int(wrote["term"]) > ours
            except (OSError, ValueError, KeyError, TypeError):
                wrote, newer = {}, False
            if newer:
                log.warning("final map not written: %s wrote it in epoch %s (ours is %d)",
                            wrote.get("manager"), wrote["term"], ours)  # fmt: skip
                return
            self._write_final(run_dir, brain_map)
            mark.write_text(json.dumps({"manager": rt.name, "term": ours}) + "\n",
                            encoding="utf-8")  # fmt: skip

    def _write_final(self, run_dir: Path, brain_map: Any) -> None:
        np.save(run_dir / "global_map.npy", np.asarray(brain_map.states(), dtype=np.int8))
        (run_dir / "acked").mkdir(exist_ok=True)
        size = int(np.prod(brain_map.shape))
        for robot, chunks in self.acked.items():
            cells = (distinct_cells(np.concatenate(chunks), size)
                     .astype(np.int32) if chunks else np.zeros(0, np.int32))
            np.save(run_dir / "acked" / f"{robot}.npy", cells)

    # --- handlers ----------------------------------------------------------------------
    def _adopt(
        self, team_toml: str, task: GroupTask | None, named: str, key: str, sender: str
    ) -> None:
        """The group task and the team, from the base station's handover or — a standby
        that started after the handover was acknowledged — from the first replication."""
        rt = self._rt
        assert rt is not None
        try:
            self.team = parse_team(team_toml, source="handover")
        except TeamConfigError as exc:
            raise RemoteProtocolError(f"handover team invalid: {exc}", key=key,
                                      sender=sender, code="invalid") from None  # fmt: skip
        self.task = task
        self._named = named
        self._team_toml = team_toml
        self._standbys = frozenset(standby_candidates(self.team))
        others = tuple(r.name for r in self.team.robots if r.name != rt.name)
        self.tracker = HealthTracker(others, self.pulse_period, self.miss_limit)
        self._losses = TokenLosses(len(others), hold=self.delete_hold)
        self.failover = Failover(
            rt.name, standby_candidates(self.team), self.team.manager.standbys,
            team=tuple(r.name for r in self.team.robots),
        )
        for r in self.team.robots:
            self.roles[r.name] = "manager" if r.name == named else "worker"
        log.info("handover (from %s): %d robots, manager %s", sender, len(self.team.robots),
                 named)  # fmt: skip
        self._handed.set()

    def on_handover(self, key: str, message: Message) -> None:
        rt = self._rt
        if rt is None or not isinstance(message, Handover):
            return
        if self.team is None:
            self._adopt(message.team_toml, message.task, message.manager, key, "base")
        rt.publish(rt.keys.ack(rt.name), HandoverAck(sender=rt.name, seq=message.seq))

    def on_pulse(self, key: str, message: Message) -> None:
        if self.tracker is None or self._rt is None or not isinstance(message, Pulse):
            return
        if message.term is not None and self.failover is not None:
            self._apply(self.failover.saw_term(message.term, message.sender))
            self.failover.manager_pulse(message.term, message.sender, message.standbys)
        ev = self.tracker.on_pulse(message.sender, self.clock(), self._rt.sim_time)
        if ev is not None:
            self.record(ev)

    def on_doubled(self, robot: str) -> None:
        """Two live processes pulse as ``robot`` (see Runtime._fresh_pulse): its key is in
        use somewhere else.  Said once per ``DOUBLED_EVERY_S`` per robot."""
        rt = self._rt
        now = self.clock()
        if rt is None or now - self._doubled_said.get(robot, -math.inf) < DOUBLED_EVERY_S:
            return
        self._doubled_said[robot] = now
        self.record(
            HealthEvent(robot, "credentials_twice", "pulse", now, rt.sim_time),
            f"{robot}'s pulses come from two live processes ({rt.doubled[robot]} so far): "
            "its credentials are used from elsewhere",
        )

    def on_event(self, key: str, message: Message) -> None:
        """Another manager's events: a takeover with a newer epoch fences us."""
        rt = self._rt
        if rt is None or self.failover is None or not isinstance(message, Event):
            return
        if message.sender != rt.name and message.event == "takeover":
            self._apply(self.failover.saw_term(message.term, message.sender))

    def on_world_status(self, key: str, message: Message) -> None:
        """The world's sim time (a standby is rarely released: its events need the time),
        and the newest manager epoch it knows (a takeover we missed fences us)."""
        if self._rt is not None and isinstance(message, WorldStatus):
            self._rt.sim_time = max(self._rt.sim_time, message.sim_time)
            if message.term is not None and message.manager and self.failover is not None:
                self._apply(self.failover.saw_term(message.term, message.manager))
            if message.state == "finished" and not self._map_final:
                self._map_final = True  # once: a finished world repeats its status
                self.publish_map(message.sim_time, final=True)

    def on_token(self, key: str, present: bool) -> None:
        if self.tracker is None or self._rt is None:
            return
        robot = self._rt.keys.sender_of(key)
        if self._losses is not None and robot in self.tracker.robots:
            if not present:
                self._losses.lost(robot, self.clock())  # judged by _judge_deletes
                return
            self._losses.back(robot)
        ev = self.tracker.on_token(robot, present, self.clock(), self._rt.sim_time)
        if ev is not None:
            self.record(ev)

    def _judge_deletes(self, now: float) -> None:
        """Token DELETEs held ``delete_hold``: a few are robots gone; a burst is our link."""
        assert self.tracker is not None and self._rt is not None and self._losses is not None
        counted, burst = self._losses.due(now)
        if burst:
            log.warning("%d tokens vanished at once (%s): our own link to the router "
                        "dropped; pulses will judge them", len(burst),
                        ", ".join(burst))  # fmt: skip
        for robot, seen in counted:
            ev = self.tracker.on_token(robot, False, seen, self._rt.sim_time)
            if ev is not None:
                self.record(ev)

    def on_report(self, key: str, message: Message) -> None:
        if isinstance(message, Status):
            self.reported_rejects[message.sender] = message.rejected
            self.reported_reasons[message.sender] = dict(message.rejected_by)

    async def on_status_query(self, key: str, payload: bytes) -> HealthTable:
        rt = self._rt
        assert rt is not None
        await self._apply_held_yielding()  # a standby's roles come from its replica
        entries: list[HealthEntry] = []
        now = self.clock()
        figures = self._figures()
        if self.team is not None and self.tracker is not None:
            for robot in self.team.robots:
                if robot.name == rt.name:
                    health, age = "alive", 0.0
                else:
                    health = self.tracker.health(robot.name).value
                    last = self.tracker.last_pulse(robot.name)
                    age = now - last if last >= 0 else -1.0
                task, tes, otes, ts = figures.get(robot.name, ("", None, None, None))
                entries.append(
                    HealthEntry(
                        robot=robot.name,
                        tier=robot.tier,
                        health=health,  # type: ignore[arg-type]
                        role=self.roles.get(robot.name, ""),
                        last_pulse_age_s=round(age, 4),
                        rejected=rt.rejected_total
                        if robot.name == rt.name
                        else self.reported_rejects.get(robot.name, 0),
                        rejected_by=dict(rt.rejected_by)
                        if robot.name == rt.name
                        else self.reported_reasons.get(robot.name, {}),
                        task=task,
                        tes=tes,
                        otes=otes,
                        ts=ts,
                    )
                )
        fo = self.failover
        return HealthTable(
            sender=rt.name,
            sim_time=rt.sim_time,
            entries=tuple(entries),
            rejected=dict(rt.rejected),
            term=fo.term if fo is not None else 0,
            role=fo.role.value if fo is not None else "candidate",
            standbys=tuple(fo.appointed) if fo is not None and fo.active else (),
        )

    def _figures(self) -> dict[str, tuple[str, float | None, float | None, float | None]]:
        """Per robot, its first task and that pair's TES_tm, OTES_tm and TS (eq 11-12, 15)
        at the last assessment (None where not finite)."""
        assessments = getattr(self._brain, "assessments", None) if self.active else None
        if not assessments:
            return {}

        def fig(v: float) -> float | None:
            return round(float(v), 4) if np.isfinite(v) else None

        out: dict[str, tuple[str, float | None, float | None, float | None]] = {}
        for pair in assessments[-1].pairs():
            if pair.robot not in out:
                out[pair.robot] = (pair.task, fig(pair.tes_tm), fig(pair.otes_tm),
                                   fig(pair.task_score))  # fmt: skip
        return out

    # --- events --------------------------------------------------------------------------
    def record(
        self, ev: HealthEvent, detail: str = "", *, force: bool = False, term: int | None = None
    ) -> None:
        """Record an event (only the active manager does, but for its own step-down)."""
        rt = self._rt
        assert rt is not None
        fo = self.failover
        if fo is not None:
            if ev.event in ("alive", "recovered", "readmitted"):
                self._apply(fo.health(ev.robot, True))
            elif ev.event == "complete_failure" and (fo.active or ev.robot != fo.manager):
                # (the manager's own failure, as another grandmother sees it, is the check
                # loop's to judge, with takeover_grace and candidate_delay)
                self._apply(fo.health(ev.robot, False))
        if ev.event == "complete_failure":
            self.ever_failed.add(ev.robot)
            self.readmitted.discard(ev.robot)
        if ev.event == "readmitted":
            self.roles[ev.robot] = "spare"
            self.readmitted.add(ev.robot)
        if not (force or self.active):
            return
        level = (
            logging.WARNING
            if ev.event in ("complete_failure", "suspect", "manager_failed", "step_down",
                            "credentials_twice")
            else logging.INFO
        )
        log.log(level, "%s %s (%s) at sim %.2f s", ev.robot, ev.event, ev.cause, ev.sim_time)
        message = Event(
            sender=rt.name,
            event=ev.event,
            robot=ev.robot,
            cause=ev.cause,
            wall_time=ev.wall_time,
            sim_time=ev.sim_time,
            detail=detail[:4096],
            term=term if term is not None else (rt.term or 0),
        )
        if self.events_path is not None:
            if self._events_file is None:
                self.events_path.parent.mkdir(parents=True, exist_ok=True)
                self._events_file = self.events_path.open("a", encoding="utf-8")
            self._events_file.write(json.dumps(message.model_dump(exclude={"kind"})) + "\n")
            self._events_file.flush()
        rt.publish(rt.keys.events, message)

    @property
    def health(self) -> dict[str, Health]:
        return self.tracker.snapshot() if self.tracker is not None else {}
