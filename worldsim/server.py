"""The world-sim process: owns the simulated clock, the bodies and the sensing.

Two worlds live here:

* :class:`ClockWorld` — the runtime foundation's trivial world: sim time runs at ``speed`` ×
  wall time and is published on ``world/clock``.
* :class:`SteppedWorld` — the real one: bulk-synchronous supersteps over the live agents
  (DESIGN.md principle 4).  Each superstep it releases the agents that are due with a
  :class:`~protocol.messages.Tick` (their body's observation attached and the count of
  mails each must wait for), waits for every released agent that is still live to answer
  ``Done`` (its body commands, the mails it sent, its next wake time), and then runs the
  physics up to the next moment anything is due with no round trip.  An agent whose
  liveliness token goes is never waited for again (its body stays as an obstacle), so a
  killed robot stalls the world for at most the detection time.

Breakpoints let a driver act at an exact sim time: the world pauses there, says so on
``world/status``, and goes on only when told ``resume`` (with faults to apply) — scheduled
failures therefore happen at the same sim time in every run.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from protocol.errors import RemoteProtocolError
from protocol.health import TokenLosses
from protocol.messages import (
    NO_PLANNER,
    Clock,
    Done,
    Event,
    Fault,
    FollowPath,
    Handover,
    Message,
    Rejected,
    RobotObs,
    Tick,
    WorldControl,
    WorldStatus,
)
from protocol.runtime import trace
from protocol.runtime.session import Runtime
from worldsim.pacing import Pacer, Speed
from worldsim.placement import park
from worldsim.robots import FollowPath as SimFollow
from worldsim.robots import RobotSpec, ScanBatch, Stop, hand_out
from worldsim.schedule import Scheduler, WatchMasks
from worldsim.sim import Sim
from worldsim.world import World

log = logging.getLogger("fcoord.world")


@dataclass(slots=True)
class ClockWorld:
    speed: float = 1.0  # sim seconds per wall second
    publish_period: float = 0.1  # wall seconds
    live: set[str] = field(default_factory=set)
    _rt: Runtime | None = None

    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        if self.speed <= 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        rt.watch_liveliness(rt.keys.all_alive, self.on_token)
        start = time.monotonic()
        while True:
            rt.sim_time = (time.monotonic() - start) * self.speed
            rt.publish(rt.keys.clock, Clock(sender="world", sim_time=rt.sim_time, speed=self.speed))
            await asyncio.sleep(self.publish_period)

    def on_token(self, key: str, present: bool) -> None:
        if self._rt is None:
            return
        robot = self._rt.keys.sender_of(key)
        if present and robot not in self.live:
            self.live.add(robot)
            log.info("agent %s appeared (%d live)", robot, len(self.live))
        elif not present and robot in self.live:
            self.live.discard(robot)
            log.info("agent %s vanished (%d live)", robot, len(self.live))


# --- the stepped world ----------------------------------------------------------------------
@dataclass(slots=True)
class _ObsBuffer:
    """What a body sensed since its agent's last release."""

    # Flat cells seen (hit cells included) and hit, each listed once: the cells newly set in
    # the body's row of SteppedWorld._seen / _hits, one array per batch.
    free: list[npt.NDArray[np.intp]] = field(default_factory=list)
    hit: list[npt.NDArray[np.intp]] = field(default_factory=list)
    scans: int = 0
    trail_from: int = 0  # index into the body's trail chunks at the last release
    path_done: bool = False
    blocked: bool = False


@dataclass(slots=True)
class SteppedWorld:
    """Superstep world over ``participants`` (every stepped agent), bodies for ``bodies``."""

    world: World
    bodies: Sequence[RobotSpec]
    participants: Sequence[str]
    speed: Speed = "max"
    timeout_s: float = 15_000.0
    breakpoints: Sequence[float] = ()
    scan_period: float = 0.5  # sim seconds between line scans of a moving body
    quantum: float = 0.5  # sim seconds a mail takes
    align: float = 0.5  # body events wake their agents on this grid of sim time
    watch_align: float = 1.0  # a fired watch wakes its agent on this grid of sim time
    seed: int = 0
    out_dir: Path | None = None
    # The robots that may manage (the first, then its standbys): while the team has no
    # live manager the world holds sim time — a takeover costs wall time, not sim time —
    # and it ends the run (``no_manager``) once none of them is left or none took over
    # within ``headless_timeout`` wall seconds.
    managers: Sequence[str] = ()
    headless_timeout: float = 10.0
    capable_grace: float = 3.0  # wall seconds with no manager-capable robot before the end
    ready_timeout: float = 60.0  # wall seconds to wait for every participant's first Done
    done_timeout: float = 30.0  # wall seconds to wait for one release's Done
    resend_period: float = 1.0  # wall seconds between repeats of an unanswered release
    first_resend: float = 0.2  # ... the first repeat (then doubling up to resend_period)
    status_period: float = 0.5  # wall seconds between progress reports
    scan_cache: Path | None = None  # where built scan tables are kept (see Sim.prepare)
    sim: Sim = field(init=False)
    sched: Scheduler = field(init=False)
    step: int = 0
    finished: Literal["", "complete", "stalled", "timeout", "no_manager"] = ""
    ended_because: str = ""  # why a run ended early, in words (no_manager)
    manager: str = ""  # the active manager as far as the world knows (handover, takeovers)
    term: int = 0  # its epoch: events of older epochs are ignored (fencing)
    takeovers: list[dict[str, object]] = field(default_factory=list)
    _headless_since: float | None = None
    _last_status: float = 0.0  # wall (monotonic) time of the last running status
    _tokens: set[str] = field(default_factory=set)  # agents whose liveliness token is up
    _killed: set[str] = field(default_factory=set)  # dead for good: a fault, a SIGKILL at a bp
    dropped: dict[str, float] = field(default_factory=dict)  # sim time each first left the barrier
    _capable_seen: float = 0.0  # wall time a manager-capable robot was last seen alive
    delete_hold: float = 0.015  # wall seconds a token DELETE waits (see on_token)
    _losses: TokenLosses = field(init=False)
    _obs: dict[str, _ObsBuffer] = field(default_factory=dict)
    _watch: dict[str, WatchMasks] = field(default_factory=dict)
    # Per body (row ``_row[name]``), the cells in its _ObsBuffer: seen (hit ones included),
    # hit.  Set as scans are filed, cleared as the buffer is sent.
    _row: dict[str, int] = field(default_factory=dict)
    _seen: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0), np.bool_))
    _hits: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0), np.bool_))
    _dones: dict[str, Done] = field(default_factory=dict)
    _changed: asyncio.Event = field(default_factory=asyncio.Event)
    _controls: list[WorldControl] = field(default_factory=list)
    _rt: Runtime | None = None
    _bp: list[float] = field(default_factory=list)
    rejected_commands: int = 0
    _complete: Literal["", "complete", "stalled"] = ""  # how the manager said exploration ended
    releases: int = 0
    watch_wakes: int = 0
    resent: int = 0
    wall: dict[str, float] = field(default_factory=lambda: {"release": 0.0, "physics": 0.0})

    def __post_init__(self) -> None:
        self.sim = Sim(self.world, seed=self.seed)
        park(self.sim, self.bodies)
        self.sim.prepare(cache=self.scan_cache)  # before the first release, not in it
        for spec in self.bodies:
            self._obs[spec.name] = _ObsBuffer()
        self._row = {name: i for i, name in enumerate(self._obs)}
        shape = (len(self._row), self.world.rows * self.world.cols)
        self._seen = np.zeros(shape, np.bool_)
        self._hits = np.zeros(shape, np.bool_)
        self.sched = Scheduler(tuple(sorted(self.participants)), quantum=self.quantum)
        self._losses = TokenLosses(len(self.sched.slots), hold=self.delete_hold)
        self._bp = sorted(b for b in self.breakpoints if b >= 0)
        if self.managers:  # the first is the one the base station names (the same rule)
            self.manager, self.term = self.managers[0], 1
        if not (self.timeout_s > 0 and math.isfinite(self.timeout_s)):
            raise ValueError(f"timeout_s must be positive sim seconds, got {self.timeout_s}")

    # --- handlers --------------------------------------------------------------------------
    def on_done(self, key: str, message: Message) -> None:
        if not isinstance(message, Done):
            return
        name = message.sender
        if name not in self.sched.slots:
            self._refuse(name, "done", "not a participant of this world")
            raise RemoteProtocolError("not a participant of this world", key=key, sender=name,
                                      code="not_participant")
        if message.step == -1:
            self.sched.ready(name)
        elif message.step == self.step and name in self.sched.waiting:
            trace.point("w_done", self.step, name)
            self._dones[name] = message
            self.sched.done(name, message.sent, message.wake_at, message.lazy, message.upto)
        self._changed.set()

    def on_token(self, key: str, present: bool) -> None:
        """A participant's token went: drop it from the barrier — once the loss has been
        held ``delete_hold`` and was no burst of our own link dropping
        (:class:`protocol.health.TokenLosses`; without it, an overloaded machine made the
        world drop the whole team and end runs with ``no_manager``)."""
        if self._rt is None:
            return
        name = self._rt.keys.sender_of(key)
        if present:
            self._losses.back(name)
            self._tokens.add(name)
            slot = self.sched.slots.get(name)
            if slot is not None and not slot.live:
                self._rejoin(name)
            return
        self._tokens.discard(name)
        slot = self.sched.slots.get(name)
        if slot is None or not slot.live or self.finished:
            return  # (after the run the team is being stopped: its tokens go, all at once)
        self._losses.lost(name, time.monotonic())
        asyncio.get_running_loop().call_later(self.delete_hold, self._judge_losses)

    def _judge_losses(self) -> None:
        now = time.monotonic()
        counted, burst = self._losses.due(now)
        later = self._losses.next_due()
        if later is not None:  # the timer fired before a loss ripened: judge it then
            asyncio.get_running_loop().call_later(max(later - now, 0.0) + 0.001,
                                                  self._judge_losses)  # fmt: skip
        if burst:
            log.warning("%d tokens vanished at once (%s): our own link dropped; keeping them",
                        len(burst), ", ".join(burst))  # fmt: skip
        for name, _ in counted:
            slot = self.sched.slots.get(name)
            if slot is not None and slot.live:
                self._vanish(name)

    def _rejoin(self, name: str) -> None:
        """A participant dropped from the barrier is back (its token again: a healed link,
        a resumed process): released and waited for again, its body revived where it
        stands.  Without this a robot cut off once was never stepped again, and a team that
        later gave it a task (a planner, in chaos) waited for it until the timeout."""
        log.info("%s is back at sim %.2f s: in the barrier again", name, self.sim.now)
        self.sched.readmit(name)
        self.sched.body_event(name)
        if name in self._obs and name in self.sim.robots and name not in self._killed:
            self.sim.revive(name)  # (a body the world's own fault killed stays dead)
        if name == self.manager and self._headless_since is not None:
            self._headless_since = None
        self._changed.set()

    def _vanish(self, name: str) -> None:
        log.info("%s vanished at sim %.2f s: out of the barrier, body stays", name, self.sim.now)
        self.dropped.setdefault(name, self.sim.now)
        self.sched.vanish(name)
        if name in self._obs and name in self.sim.agents:
            self.sim.kill(name)
        if name == self.manager and not self.finished:
            log.warning("the manager %s is gone at sim %.2f s: holding sim time", name,
                        self.sim.now)  # fmt: skip
            self._headless_since = time.monotonic()
        self._changed.set()

    def on_handover(self, key: str, message: Message) -> None:
        if isinstance(message, Handover) and self.term <= 1:
            self.manager, self.term = message.manager, 1

    def on_event(self, key: str, message: Message) -> None:
        """The manager's events: its ``exploration_complete`` (or ``exploration_stalled``:
        nobody is exploring and nothing is left to give out) ends the run (it is published
        before that release's ``Done``, so the world stops at the same superstep every
        run); a ``takeover`` of a newer epoch names the manager from then on.  Events of an
        epoch older than the newest seen are a stale manager's: ignored."""
        if not isinstance(message, Event) or message.term < self.term:
            return
        if message.event == "takeover" and message.term > self.term:
            old, self.manager, self.term = self.manager, message.robot, message.term
            self.takeovers.append({"epoch": message.term, "manager": message.robot,
                                   "from": old, "sim_time_s": self.sim.now})  # fmt: skip
            if old and old != message.robot and old in self.sched.slots:
                self.sched.vanish(old)  # fenced: never released or waited for again
            self.sched.readmit(message.robot)  # (dropped if it was not ready at the start)
            self.sched.body_event(message.robot)  # release the new manager at once
            self._headless_since = None
            log.info("%s took over (epoch %d) at sim %.2f s", message.robot, message.term,
                     self.sim.now)  # fmt: skip
            self._changed.set()
        elif message.event in ("exploration_complete", "exploration_stalled"):
            self._complete = "complete" if message.event == "exploration_complete" else "stalled"
            if message.cause == NO_PLANNER:  # (a planner's own stall names the planner)
                self.ended_because = f"{NO_PLANNER}: {message.detail}"

    def on_control(self, key: str, message: Message) -> None:
        if isinstance(message, WorldControl):
            self._controls.append(message)
            self._changed.set()

    # --- the loop ----------------------------------------------------------------------------
    async def run(self, rt: Runtime) -> None:
        self._rt = rt
        rt.subscribe(rt.keys.all_acts, self.on_done, (Done,))
        rt.subscribe(rt.keys.world_control, self.on_control, (WorldControl,))
        rt.subscribe(rt.keys.events, self.on_event, (Event,))
        rt.subscribe(rt.keys.handover, self.on_handover, (Handover,))
        rt.watch_liveliness(rt.keys.all_alive, self.on_token)
        for name in self.sched.slots:
            rt.declare(rt.keys.obs(name))  # see Runtime.declare
        await self._wait_ready()
        pacer = Pacer(self.speed, time.monotonic)
        while not self.finished:
            now = self.sim.now
            self._apply_controls(resume_only=False)
            if self.finished:
                break
            if self._bp and self._bp[0] <= now + 1e-9:
                await self._pause(self._bp.pop(0))
                continue
            if self._headless_since is not None:
                self._running_status(rt)  # (a stale manager learns the epoch from it)
                await self._wait_takeover()
                continue
            due = self.sched.due(now)
            if due:
                t0 = time.perf_counter()
                await self._release(rt, due)
                self.wall["release"] += time.perf_counter() - t0
                self.releases += len(due)
            if self._complete:
                self.finished = self._complete
                break
            if self._headless_since is not None:
                continue  # the manager died in that release: hold sim time here
            self._running_status(rt)
            t_next = min(self.sched.next_time(now), self.timeout_s)
            if self._bp:
                t_next = min(t_next, self._bp[0])
            if not self.sched.live():
                t_next = self.timeout_s if not self._bp else min(self._bp[0], self.timeout_s)
            if now >= self.timeout_s - 1e-9:
                self.finished = "timeout"
                break
            t0 = time.perf_counter()
            self._advance(max(t_next, now))
            self.wall["physics"] += time.perf_counter() - t0
            # Paced: wait for the sim time physics reached, not the one it aimed at.  An
            # event stops it early, often seconds before the next scheduled time; sleeping
            # for that one first released the event late, and every lag over the pacer's
            # limit was given up for good (the demo ran 13 % slower than its pace).
            delay = pacer.delay(self.sim.now)
            if delay > 0:
                await asyncio.sleep(delay)
        self.write_truth()
        while True:  # stay up (and keep answering status) until the driver stops us
            self._status(rt, "finished")
            await asyncio.sleep(0.5)

    async def _wait_takeover(self) -> None:
        """No live manager: hold sim time until one takes over, or end the run."""
        assert self._headless_since is not None
        live = [m for m in self.managers
                if ((s := self.sched.slots.get(m)) and s.live) or m in self._tokens]
        now = time.monotonic()
        if live or self._capable_seen < self._headless_since:
            self._capable_seen = now  # (also: the start of this headless spell)
        if self.managers and not live and now - self._capable_seen > self.capable_grace:
            # None for a while: a robot stopped (SIGSTOP) and resumed comes back with its
            # token within about a second, and may then take over as a candidate.
            self.finished = "no_manager"
            self.ended_because = "no manager-capable robot alive"
        elif time.monotonic() - self._headless_since > self.headless_timeout:
            self.finished = "no_manager"
            self.ended_because = (
                f"no manager took over within {self.headless_timeout:g} s "
                f"(alive but not standing by: {', '.join(live)})"
            )
        if self.finished:
            log.error("run ends at sim %.2f s: %s", self.sim.now, self.ended_because)
            return
        self._changed.clear()
        try:
            async with asyncio.timeout(0.1):
                await self._changed.wait()
        except TimeoutError:
            pass

    async def _wait_ready(self) -> None:
        deadline = time.monotonic() + self.ready_timeout
        while True:
            missing = [n for n, s in self.sched.slots.items() if s.live and not s.ready]
            if not missing:
                return
            if time.monotonic() > deadline:
                log.warning(
                    "starting without %s (not ready in %.0f s)", missing, self.ready_timeout
                )
                for n in missing:
                    self.sched.vanish(n)
                return
            self._changed.clear()
            try:
                async with asyncio.timeout(0.5):
                    await self._changed.wait()
            except TimeoutError:
                pass

    async def _release(self, rt: Runtime, due: list[str]) -> None:
        self.step += 1
        trace.point("w_release", self.step)
        self._dones.clear()
        rt.sim_time = self.sim.now
        ticks: dict[str, Tick] = {}
        for name in due:
            expect = self.sched.release(name)
            w = self._watch.get(name)
            if w is not None:
                w.clear()
            ticks[name] = Tick(
                sender="world",
                step=self.step,
                sim_time=self.sim.now,
                expect=expect,
                obs=self._observe(name),
                term=self.term,
            )
            rt.publish(rt.keys.obs(name), ticks[name])
            trace.point("w_tick", self.step, name)
        deadline = time.monotonic() + self.done_timeout
        # Repeats back off: a release lost at start-up (a put Zenoh dropped before it had
        # matched the subscriber; 3 runs in 40 lost one) costs 0.2 s, not a whole period,
        # while a robot that is merely slow to answer is not flooded.
        gap = min(self.first_resend, self.resend_period)
        resend_at = time.monotonic() + gap
        while self.sched.waiting:
            self._changed.clear()
            if time.monotonic() > resend_at:
                # Zenoh drops under congestion (and across a reconnect): release again
                # whoever has not answered; an agent that did answers with its Done again.
                for name in sorted(self.sched.waiting):
                    rt.publish(rt.keys.obs(name), ticks[name])
                self.resent += len(self.sched.waiting)
                gap = min(2 * gap, self.resend_period)
                resend_at = time.monotonic() + gap
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                late = sorted(self.sched.waiting)
                log.warning(
                    "step %d: no Done from %s in %.0f s: dropping them",
                    self.step,
                    late,
                    self.done_timeout,
                )
                for n in late:
                    self.sched.vanish(n)
                break
            try:
                wait = min(remaining, max(resend_at - time.monotonic(), 0.005))
                async with asyncio.timeout(wait):
                    await self._changed.wait()
            except TimeoutError:
                pass
        trace.point("w_dones", self.step)
        for name in sorted(self._dones):
            self._command(name, self._dones[name])
        trace.point("w_cmds", self.step)

    def _command(self, name: str, done: Done) -> None:
        if name not in self._obs:
            return  # a brain without a body (the manager)
        watch = done.watch
        if watch is not None and not watch.empty:
            w = self._watch.get(name)
            if w is None:
                w = self._watch[name] = WatchMasks(self.world.rows * self.world.cols)
            w.set(watch.seen, watch.hit, watch.box)
        for cmd in done.commands:
            try:
                if isinstance(cmd, FollowPath):
                    pts = tuple((w.x, w.y) for w in cmd.waypoints)
                    if pts:
                        self.sim.command(name, SimFollow(pts))
                    else:
                        self.sim.command(name, Stop())
                else:
                    self.sim.command(name, Stop())
                self._obs[name].path_done = False
                self._obs[name].blocked = False
            except ValueError as exc:  # CommandError is a ValueError
                self._refuse(name, cmd.op, str(exc))

    def _advance(self, t: float) -> None:
        """Physics up to ``t``, stopping early for a body event — then on to the next
        multiple of ``align`` so that agents woken by events in the same window share one
        superstep (fewer round trips; a body waits at most ``align`` for its agent).

        While a moving body has a watch, physics runs in windows that end on the
        ``watch_align`` grid and the watches are checked after each: a watch that fires is
        an event for its body.  That grid is coarser than ``align``: an explorer whose goal
        was seen is still driving somewhere useful, and with 1 s (against 0.5) the wakes of
        several explorers share supersteps more often (c. 20 % fewer supersteps measured);
        before watches, explorers polled every 2 s."""
        while True:
            end = t
            if self.watch_align > 0 and self._watching():
                w = self.watch_align
                end = min(t, (math.floor(self.sim.now / w + 1e-9) + 1) * w)
            res = self._advance_to(end, until_event=True)
            if res and self.sim.now < t - 1e-9 and self.align > 0:
                grid = math.ceil(self.sim.now / self.align - 1e-9) * self.align
                if grid > self.sim.now + 1e-9:
                    self._advance_to(min(grid, t), until_event=False)
            if res or self.sim.now >= t - 1e-9:
                return

    def _watching(self) -> bool:
        return any(w.on and self.sim.moving(n) for n, w in self._watch.items())

    def _advance_to(self, t: float, *, until_event: bool) -> int:
        scanners = [n for n in self._obs if self.sim.moving(n)]
        res = self.sim.advance_until(
            t, until_event=until_event, scan_period=self.scan_period, scanners=scanners
        )
        fired = self._take_scans(res.scans)
        for name in sorted(fired):
            self.watch_wakes += 1
            self.sched.body_event(name)
        for ev in res.events:
            buf = self._obs.get(ev.robot)
            if buf is None:
                continue
            if ev.kind == "path_done":
                buf.path_done = True
            else:
                buf.blocked = True
            self.sched.body_event(ev.robot)
        return len(res.events) + len(fired)

    def _take_scans(self, batch: ScanBatch) -> set[str]:
        """File a batch's seen and hit cells under each scanning body (flat cells new to its
        buffer, one array per body and batch, not per scan) and check the bodies' watches;
        the bodies whose watch fired (each watch is cleared when it fires).

        A watch is checked against the cells new to the buffer only: it is set at a release
        (after the buffer was sent and emptied) and cleared when it fires or at the next
        release, so every cell already in the buffer was checked against it, in the batch
        that first saw it, and did not fire it."""
        fired: set[str] = set()
        n = len(batch)
        if n == 0:
            return fired
        row = self._row
        owner = np.array([row.get(r, -1) for r in batch.robots], dtype=np.intp)
        seen_cells, seen_start, hit_cells, hit_start = batch.collect(
            owner, self._seen, self._hits
        )
        robots = np.array(batch.robots)
        for name in dict.fromkeys(batch.robots):  # first-seen order
            buf = self._obs.get(name)
            if buf is None:
                continue
            o = row[name]
            mine = robots == name
            buf.scans += int(np.count_nonzero(mine))
            seen = seen_cells[seen_start[o] : seen_start[o + 1]]
            hit = hit_cells[hit_start[o] : hit_start[o + 1]]
            if seen.size:
                buf.free.append(seen)
            if hit.size:
                buf.hit.append(hit)
            w = self._watch.get(name)
            if w is not None and w.on and self._fires(w, batch, mine, seen, hit):
                w.clear()
                fired.add(name)
        return fired

    @staticmethod
    def _fires(
        w: WatchMasks,
        batch: ScanBatch,
        mine: npt.NDArray[np.bool_],
        seen: npt.NDArray[np.intp],
        hit: npt.NDArray[np.intp],
    ) -> bool:
        """Would any of this body's scans of ``batch`` fire ``w``: its cells (all the
        scans' at once) or one of its poses (the watch's box)."""
        none = np.zeros(0, np.intp)
        xs, ys = batch.x[mine].tolist(), batch.y[mine].tolist()
        for k, (x, y) in enumerate(zip(xs, ys, strict=True)):
            if w.fires(x, y, seen if k == 0 else none, hit if k == 0 else none):
                return True
        return False

    def _refuse(self, robot: str, what: str, reason: str) -> None:
        """Count a refused command and tell its sender why."""
        self.rejected_commands += 1
        log.warning("refused %s from %s: %s", what, robot, reason)
        rt = self._rt
        if rt is not None:
            try:
                rt.publish(
                    rt.keys.obs(robot),
                    Rejected(sender="world", to=robot, what=what[:64], reason=reason[:1024]),
                )
            except ValueError:
                pass  # a name we cannot even address

    def _observe(self, name: str) -> RobotObs | None:
        buf = self._obs.get(name)
        if buf is None:
            return None
        st = self.sim.state(name)
        # The buffer lists each cell once (see _take_scans).
        o = self._row[name]
        free, hit = hand_out(
            self._seen[o],
            self._hits[o],
            np.concatenate(buf.free) if buf.free else np.zeros(0, np.intp),
            np.concatenate(buf.hit) if buf.hit else np.zeros(0, np.intp),
        )
        pts = self.sim.trail_since(name, buf.trail_from)[:, 1:3]
        dist = float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0
        obs = RobotObs(
            x=st.pose.x,
            y=st.pose.y,
            heading=st.pose.theta,
            moving=st.moving,
            path_done=buf.path_done,
            blocked=buf.blocked,
            distance=dist,
            free_cells=free.astype("<i4").tobytes(),
            hit_cells=hit.astype("<i4").tobytes(),
            scans=buf.scans,
        )
        self._obs[name] = _ObsBuffer(trail_from=self.sim.trail_length(name))
        return obs

    # --- control -----------------------------------------------------------------------------
    def _apply_controls(self, resume_only: bool, breakpoint: float | None = None) -> bool:
        resumed = False
        keep: list[WorldControl] = []
        for c in self._controls:
            if c.action == "finish":
                self.finished = "complete"
            elif c.action == "faults":
                self.apply_faults(c.faults)
            elif c.action == "resume":
                if breakpoint is not None and abs(c.breakpoint - breakpoint) < 1e-6:
                    self.apply_faults(c.faults)
                    for name in c.killed:
                        self.process_killed(name)
                    resumed = True
                elif breakpoint is None:
                    continue  # a stale resume
                else:
                    keep.append(c)
        self._controls = keep
        return resumed

    def apply_faults(self, faults: Sequence[Fault]) -> None:
        for f in faults:
            if f.robot not in self._obs or f.robot not in self.sim.robots:
                self.rejected_commands += 1
                log.warning("fault for unknown robot %s refused", f.robot)
                continue
            try:
                self.sim.apply_fault(f.robot, f.fault, f.factor)
                if f.fault == "kill":
                    self._killed.add(f.robot)
            except ValueError as exc:
                self.rejected_commands += 1
                log.warning("fault %s on %s refused: %s", f.fault, f.robot, exc)
                continue
            log.info(
                "fault %s (factor %.2f) on %s at sim %.2f s",
                f.fault,
                f.factor,
                f.robot,
                self.sim.now,
            )

    def process_killed(self, name: str) -> None:
        """The driver SIGKILLed ``name``'s process at this breakpoint: drop it now, at the
        breakpoint's sim time, as its token's loss would.  Its token may still be held
        here — the driver resumes once the *manager* has seen the loss, and this world's
        own judgement can come a superstep or more later — so waiting for it let the dead
        body drive and scan on for a wall-dependent stretch of sim time (found in Table 1:
        one run in 200 saw 27 cells more).  Its token's loss, when it comes, finds it gone."""
        slot = self.sched.slots.get(name)
        if slot is None:
            self.rejected_commands += 1
            log.warning("killed %s refused: not a participant of this world", name)
            return
        if name in self.sim.robots:
            self._killed.add(name)  # a dead process never drives its body again
        if slot.live:
            self._vanish(name)

    async def _pause(self, bp: float) -> None:
        rt = self._rt
        assert rt is not None
        while not self.finished:
            self._status(rt, "paused", breakpoint=bp)
            if self._apply_controls(resume_only=True, breakpoint=bp):
                return
            self._changed.clear()
            try:
                async with asyncio.timeout(0.2):
                    await self._changed.wait()
            except TimeoutError:
                pass

    def _running_status(self, rt: Runtime) -> None:
        """A ``running`` status, at most once per ``status_period`` wall seconds."""
        if time.monotonic() - self._last_status > self.status_period:
            self._last_status = time.monotonic()
            self._status(rt, "running")

    def _status(
        self,
        rt: Runtime,
        state: Literal["running", "paused", "finished"],
        breakpoint: float | None = None,
    ) -> None:
        progress: dict[str, Any] = {}
        if state != "finished":  # paused too: a breakpoint's progress line shows the area
            cov = self.sim.coverage()
            progress = {"coverage": round(cov.fraction, 5), "live": len(self.sched.live())}
        rt.publish(
            rt.keys.world_status,
            WorldStatus(
                sender="world",
                state=state,
                step=self.step,
                sim_time=self.sim.now,
                breakpoint=breakpoint,
                outcome=self.finished if state == "finished" else "",
                term=self.term or None,
                manager=self.manager or None,
                **progress,
            ),
        )

    # --- ground truth --------------------------------------------------------------------------
    def truth(self) -> dict[str, object]:
        cov = self.sim.coverage()
        return {
            "sim_time_s": self.sim.now,
            "steps": self.step,
            "finished": self.finished,
            "ended_because": self.ended_because,
            "takeovers": self.takeovers,
            "seen_m2": cov.seen_m2,
            "explorable_m2": cov.explorable_m2,
            "coverage": cov.fraction,
            "rejected_commands": self.rejected_commands,
            "releases": self.releases,
            "resent_releases": self.resent,
            "watch_wakes": self.watch_wakes,
            "dropped": self.dropped,
            "wall_release_s": round(self.wall["release"], 3),
            "wall_physics_s": round(self.wall["physics"], 3),
        }

    def write_truth(self) -> None:
        """Ground truth for experiments (never served to agents): coverage and trails."""
        if self.out_dir is None:
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        trails = {n: self.sim.trail_array(n) for n in self.sim.robots}
        arrays: dict[str, Any] = {"seen": self.sim.seen_mask()}
        for n, a in trails.items():
            arrays[f"trail_{n}"] = a[:: max(1, len(a) // 5000)]
        np.savez_compressed(self.out_dir / "truth.npz", **arrays)
        (self.out_dir / "truth.json").write_text(json.dumps(self.truth(), indent=2) + "\n")


def body_spec(name: str, speed: float, laser: float, drive: str, base_size: float) -> RobotSpec:
    """A robot body from its capabilities: top speed ``act.base_performance`` (m/s), scanner
    range ``sense.laser`` (m; a robot without a laser gets a token 0.5 m), a full-circle
    scanner with 2° between rays, and a disc of radius ``min(act.base_size, 0.25)`` m (the
    cap keeps large mothers able to pass the gaps of a 10 % world)."""
    return RobotSpec(
        name=name,
        speed_mps=max(speed, 0.01),
        sensor_range_m=max(laser, 0.5),
        fov_rad=2 * math.pi,
        angular_step_rad=math.radians(2.0),
        drive="tracked" if drive == "tracked" else "wheeled",
        radius_m=min(max(base_size, 0.1), 0.25),
    )
