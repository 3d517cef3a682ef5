"""A tiny in-process stand-in for the world server and the runtime: plays the world with
:class:`worldsim.sim.Sim` and runs brains in lock-step supersteps, as the real runtime does.

Rules it follows (those of :mod:`protocol.runtime.stepping` and the world scheduler):

* A superstep releases every agent that is due — its ``wake_at`` has come, a body event
  happened (path finished / blocked) or mail is waiting — in name order.  Mail sent in a
  superstep is delivered at the recipient's next release, in (sender, seq) order; only
  mail that wakes (:func:`protocol.bodies.wakes`) makes its recipient due.
* Between supersteps the world runs physics up to the next wake time, fault or body event;
  bodies with an unfinished path scan every ``scan_period`` sim seconds (full circle, the
  robot's laser range).  A brain's :class:`~protocol.messages.Watch` is checked after each
  scan (physics then runs in ``watch_align`` windows) and, when it fires, releases the
  brain at the end of that window, as the world server does.
* Faults are scheduled by sim time: ``degrade`` (factor), ``sensor``, ``drive``, ``kill``.
  A killed robot is never released again, its mail is dropped, and it is in every later
  release's ``failed`` set.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from agents.brains.common import pack_bog
from agents.brains.manager import ManagerBrain
from agents.brains.worker import WorkerBrain
from agents.coordination.team import TeamConfig
from protocol.bodies import GroupTask, TeamBody, wakes
from protocol.brain import Brain, Record, StepInput, StepOutput
from protocol.messages import FollowPath as WireFollow
from protocol.messages import Halt, RobotObs
from worldsim.generate import generate_world
from worldsim.placement import park
from worldsim.robots import EventKind, FollowPath, RobotSpec, Stop
from worldsim.schedule import WatchMasks
from worldsim.sim import Sim
from worldsim.world import World


@dataclass(frozen=True, slots=True)
class Fault:
    time: float
    robot: str
    kind: str  # "degrade" | "sensor" | "drive" | "kill" | "hang" | "resume"
    factor: float = 1.0


@dataclass(slots=True)
class _Body:
    free: list[np.ndarray] = field(default_factory=list)
    hit: list[np.ndarray] = field(default_factory=list)
    scans: int = 0
    done: bool = False
    blocked: bool = False
    has_path: bool = False
    trail_rows: int = 0
    watch: WatchMasks | None = None  # set with the world's size
    woken: bool = False


@dataclass(frozen=True, slots=True)
class Logged:
    step: int
    now: float
    record: Record


@dataclass(slots=True)
class Harness:
    world: World
    brains: dict[str, Brain]
    specs: dict[str, RobotSpec]
    faults: list[Fault] = field(default_factory=list)
    scan_period: float = 0.5
    watch_align: float = 1.0  # as the world server's: a fired watch wakes on this grid
    spacing_m: float = 1.2  # bodies start on a grid of this pitch around the start
    sim: Sim = field(init=False)
    step_no: int = 0
    records: list[Logged] = field(default_factory=list)
    mail_log: list[tuple[float, str, str, TeamBody]] = field(default_factory=list)
    dead: set[str] = field(default_factory=set)
    readmitted: set[str] = field(default_factory=set)
    _wake: dict[str, float | None] = field(default_factory=dict)
    _inbox: dict[str, list[tuple[str, int, TeamBody]]] = field(
        default_factory=lambda: defaultdict(list))
    _seq: dict[tuple[str, str], int] = field(default_factory=lambda: defaultdict(int))
    _bodies: dict[str, _Body] = field(default_factory=dict)
    _started: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.sim = Sim(self.world, seed=0)
        park(self.sim, list(self.specs.values()), self.spacing_m)
        for name in sorted(self.specs):
            self._bodies[name] = _Body(trail_rows=len(self.sim.trail_array(name)),
                                       watch=WatchMasks(self.world.rows * self.world.cols))
        self.faults = sorted(self.faults, key=lambda f: (f.time, f.robot))

    @property
    def now(self) -> float:
        return self.sim.now

    # -- the loop ---------------------------------------------------------------------------

    def run(self, until: float, stop: Callable[[Harness], bool] | None = None) -> None:
        while self.now < until - 1e-9:
            self._apply_faults()
            due = self._due()
            if due:
                self._superstep(due)
                if stop is not None and stop(self):
                    return
                continue
            self._advance(until)

    def _due(self) -> list[str]:
        out = []
        for name in sorted(self.brains):
            if name in self.dead:
                continue
            b = self._bodies.get(name)
            w = self._wake.get(name)
            if (name not in self._started or any(wakes(m[2]) for m in self._inbox[name])
                    or (b is not None and (b.done or b.blocked or b.woken))
                    or (w is not None and w <= self.now + 1e-9)):
                out.append(name)
        return out

    def _superstep(self, due: list[str]) -> None:
        outputs: dict[str, StepOutput] = {}
        failed = frozenset(self.dead)
        for name in due:
            self._started.add(name)
            box = sorted(self._inbox.pop(name, []), key=lambda m: (m[0], m[1]))
            inp = StepInput(step=self.step_no, now=self.now,
                            mails=tuple((s, b) for s, _, b in box),
                            obs=self._obs(name), failed=failed,
                            readmitted=frozenset(self.readmitted))
            outputs[name] = self.brains[name].step(inp)
        for name in due:
            out = outputs[name]
            self._wake[name] = out.wake_at
            for rec in out.records:
                self.records.append(Logged(self.step_no, self.now, rec))
            for cmd in out.commands:
                self._command(name, cmd)
            b = self._bodies.get(name)
            if b is not None:
                if b.watch is not None and out.watch is not None:
                    b.watch.set(out.watch.seen, out.watch.hit, out.watch.box)
            for to, body in out.mails:
                self.mail_log.append((self.now, name, to, body))
                if to in self.dead or to not in self.brains:
                    continue
                seq = self._seq[(name, to)]
                self._seq[(name, to)] = seq + 1
                self._inbox[to].append((name, seq, body))
        self.step_no += 1

    def _obs(self, name: str) -> RobotObs | None:
        b = self._bodies.get(name)
        if b is None:
            return None
        pose = self.sim.pose(name)
        trail = self.sim.trail_array(name)
        seg = trail[max(b.trail_rows - 1, 0):, 1:3]
        dist = float(np.hypot(*np.diff(seg, axis=0).T).sum()) if len(seg) > 1 else 0.0
        b.trail_rows = len(trail)
        free = np.unique(np.concatenate(b.free)) if b.free else np.zeros(0, np.int64)
        hit = np.unique(np.concatenate(b.hit)) if b.hit else np.zeros(0, np.int64)
        obs = RobotObs(x=pose.x, y=pose.y, heading=pose.theta, moving=b.has_path,
                       path_done=b.done, blocked=b.blocked, distance=dist,
                       free_cells=np.setdiff1d(free, hit).astype("<i4").tobytes(),
                       hit_cells=hit.astype("<i4").tobytes(), scans=b.scans)
        b.free, b.hit, b.scans, b.done, b.blocked = [], [], 0, False, False
        b.woken = False
        if b.watch is not None:
            b.watch.clear()
        return obs

    def _command(self, name: str, cmd: object) -> None:
        b = self._bodies.get(name)
        if b is None or name in self.dead:
            return
        if isinstance(cmd, WireFollow):
            pts = tuple((w.x, w.y) for w in cmd.waypoints)
            if not pts:
                return
            self.sim.command(name, FollowPath(pts))
            b.has_path = True
        elif isinstance(cmd, Halt):
            self.sim.command(name, Stop())
            b.has_path = False

    def _next_time(self, until: float) -> float:
        t = until
        for name, w in self._wake.items():
            if name not in self.dead and w is not None and w > self.now + 1e-9:
                t = min(t, w)
        for f in self.faults:
            if f.time > self.now + 1e-9:
                t = min(t, f.time)
                break
        return t

    def _advance(self, until: float) -> None:
        t = self._next_time(until)
        scanners = [n for n, b in sorted(self._bodies.items())
                    if b.has_path and n not in self.dead]
        if any((w := self._bodies[n].watch) is not None and w.on for n in scanners):
            w = self.watch_align
            t = min(t, (math.floor(self.now / w + 1e-9) + 1) * w)
        res = self.sim.advance_until(t, until_event=True, scan_period=self.scan_period,
                                     scanners=scanners)
        cols = self.world.cols
        for scan in res.scans:
            b = self._bodies[scan.robot]
            b.scans += 1
            rows, cs = scan.cells_seen
            if rows.size:
                b.free.append(rows.astype(np.int64) * cols + cs)
            hr, hc = scan.cells_hit
            if hr.size:
                b.hit.append(hr.astype(np.int64) * cols + hc)
            if b.watch is not None and b.watch.fires(scan.pose.x, scan.pose.y,
                                                     rows.astype(np.int64) * cols + cs,
                                                     hr.astype(np.int64) * cols + hc):
                b.woken = True
        for ev in res.events:
            b = self._bodies[ev.robot]
            b.has_path = False
            if ev.kind is EventKind.PATH_DONE:
                b.done = True
            else:
                b.blocked = True

    def _apply_faults(self) -> None:
        while self.faults and self.faults[0].time <= self.now + 1e-9:
            f = self.faults.pop(0)
            if f.kind == "hang":  # SIGSTOP: hears nothing, does nothing; its body coasts
                self.dead.add(f.robot)
                self._inbox.pop(f.robot, None)
                continue
            if f.kind == "resume":  # SIGCONT: back, and the manager is told (readmitted)
                self.dead.discard(f.robot)
                self.readmitted.add(f.robot)
                continue
            self.sim.apply_fault(f.robot, f.kind, f.factor)
            if f.kind == "kill":
                self.dead.add(f.robot)
                self._inbox.pop(f.robot, None)

    # -- reading ----------------------------------------------------------------------------

    def events(self, event: str) -> list[Logged]:
        return [r for r in self.records if r.record.event == event]

    def coverage(self, brain_map: np.ndarray) -> float:
        """Share of the explorable area that ``brain_map`` (cell states) has observed."""
        known = brain_map != -1
        ex = self.world.explorable
        return float(np.count_nonzero(known & ex)) / max(int(np.count_nonzero(ex)), 1)


def group_task(world: World, **switches: object) -> GroupTask:
    sx, sy = world.start
    return GroupTask(rows=world.rows, cols=world.cols, cell_size=world.cell_size,
                     start_x=sx, start_y=sy, bog_bits=pack_bog(world.bog),
                     **switches)  # type: ignore[arg-type]


def specs_for(team: TeamConfig, names: Iterable[str]) -> dict[str, RobotSpec]:
    out = {}
    for n in names:
        r = team.robot(n)
        out[n] = RobotSpec(n, speed_mps=r.speed, sensor_range_m=r.laser_range,
                           fov_rad=2 * math.pi, drive=r.drive,
                           radius_m=r.capabilities.act.base_size or 0.2)
    return out


def team_harness(
    team: TeamConfig,
    *,
    size_m: float = 8.0,
    obstacles: float = 0.05,
    bog: float = 0.0,
    seed: int = 1,
    faults: Iterable[Fault] = (),
    manager: str = "gm",
    **switches: object,
) -> tuple[Harness, ManagerBrain]:
    """A manager plus one :class:`WorkerBrain` per worker of ``team`` on a generated world."""
    world = generate_world(size_m=size_m, obstacle_density=obstacles, bog_fraction=bog,
                           seed=seed)
    task = group_task(world, **switches)
    mgr = ManagerBrain(manager, team, task)
    workers = [r.name for r in team.workers if r.name != manager]
    brains: dict[str, Brain] = {manager: mgr}
    for n in workers:
        brains[n] = WorkerBrain(n, team)
    h = Harness(world, brains, specs_for(team, workers), faults=list(faults))
    return h, mgr


def finished(h: Harness) -> bool:
    return bool(h.events("exploration_complete"))
