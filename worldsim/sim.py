"""The world simulator's pure core: bodies, motion, line scans, faults and the sim clock.

No I/O, no wall clock: the caller supplies time steps and a seed, the :class:`Sim` owns
``now`` (sim seconds).  The API is shaped like a PettingZoo ``ParallelEnv``: ``reset(seed)``,
``step(commands_by_robot, dt)`` returning per-robot results, plus what the superstep model
needs — :meth:`Sim.advance_until` runs physics (and periodic scans) up to a wake time or the
first event with no round trip.

This module holds the bodies, the stepping and body-body checks, commands and faults; a
body's timed plan and the path helpers are in :mod:`worldsim.motion`, the two scan models
(one :class:`~worldsim.scanning.Scanner` each, chosen by ``SimConfig.scan_model``) and the
coverage they record in :mod:`worldsim.scanning`.

Motion model
------------
* A command becomes a *plan*: a polyline sampled every ``path_sample_m`` (default half a cell)
  starting at the body's position.  Each sample segment is checked once, exactly, against the
  static obstacles for the body's disc (:mod:`worldsim.geometry`); the plan is cut before the
  first segment that is not clear (the robot will stop there with ``path_blocked``/obstacle,
  or ``edge`` at the grid border).
* Speed on a segment = ``min(command speed, top speed) × degrade × terrain``, terrain =
  ``bog_factor`` (default 0.3) on bog cells for wheeled drives, 1 for tracked ones.  Time along
  the plan is exact for that piecewise-constant speed; positions at any time come from linear
  interpolation in time, so they do not depend on how the caller slices time.
* Bodies are checked against each other on an absolute time grid (multiples of
  ``physics_dt``, plus the times the caller asks for and scan times): a moving body that would
  come closer to another than the sum of radii (with a margin for the motion within one grid
  step) stops at its previous grid position with ``path_blocked``/robot.
* Faults: ``degrade(f)`` scales speed (0 < f ≤ 1); ``drive_fault`` stalls motion (the plan
  is kept and resumes when the fault clears; no event: the robot just stops making progress);
  ``sensor_fault`` makes scans return nothing; ``kill`` stops the body for good — it stays in
  the world as an obstacle, refuses commands and never moves again.

Scans
-----
Rays at ``heading + spec.ray_offsets()`` on the static grid (robots are not seen), in one of
two models (``SimConfig.scan_model``):

* ``"grid"`` (default): rays start at the centre of the robot's cell and their headings are
  rounded to one of ``scan_bins`` directions (180: the default scanner's 2° step); each scan
  is a table look-up, exactly what the exact caster gives from that start and heading
  (:mod:`worldsim.scantable`).  About 20× the exact model's speed, which is what lets 4
  robots scan at 10 Hz thousands of times faster than real time.
* ``"exact"``: rays from the body's true centre and heading, cast one by one
  (:mod:`worldsim.raycast`).

Optional Gaussian range noise (``range_noise_std_m``) from the sim's seeded generator,
clipped to ``[0, max range]``; the cells seen are those of the true rays.  Scans report the
body's true pose.  Every scan counts for ground-truth coverage (the grid model records its
rays and marks them, deduplicated, when coverage is read).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from worldsim.geometry import Clearance, effective_radius
from worldsim.kernels import may_meet, plan_segments, time_grid
from worldsim.motion import Plan, check_speed, check_waypoints, densify, distance_to_edge
from worldsim.robots import (
    BoolArray,
    Command,
    CommandError,
    Coverage,
    Event,
    EventKind,
    FloatArray,
    FollowPath,
    IntArray,
    Pose,
    RobotSpec,
    RobotState,
    Scan,
    ScanBatch,
    ScanResult,
    SetVelocity,
    Stop,
    empty_batch,
)
from worldsim.scanning import ExactScanner, GridScanner, Scanner, ShotPart, Shots
from worldsim.world import World

_EPS_T = 1e-12


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Simulator parameters.

    ``bog_factor``: speed multiplier on bog for drives not rated for it.
    ``physics_dt``: sim seconds between body-body checks and trail samples.
    ``path_sample_m``: spacing of plan samples in metres (``None``: half a cell).
    ``range_noise_std_m``: standard deviation of Gaussian range noise (0: none).
    ``max_chunk``: time-grid points processed per vectorised chunk.
    ``scan_model``: ``"grid"`` (rays from the cell centre at headings rounded to one of
    ``scan_bins`` directions, answered from per-world tables, :mod:`worldsim.scantable`) or
    ``"exact"`` (rays from the true pose, cast one by one, :mod:`worldsim.raycast`).
    ``scan_bins``: directions of the grid model (180: 2°, the default scanner's step).
    """

    bog_factor: float = 0.3
    physics_dt: float = 0.05
    path_sample_m: float | None = None
    range_noise_std_m: float = 0.0
    max_chunk: int = 512
    scan_model: Literal["grid", "exact"] = "grid"
    scan_bins: int = 180

    def __post_init__(self) -> None:
        if not (0 < self.bog_factor <= 1):
            raise ValueError(f"bog_factor must be in (0, 1], got {self.bog_factor}")
        if not (self.physics_dt > 0 and math.isfinite(self.physics_dt)):
            raise ValueError(f"physics_dt must be positive sim seconds, got {self.physics_dt}")
        if self.path_sample_m is not None and not self.path_sample_m > 0:
            raise ValueError(f"path_sample_m must be positive metres, got {self.path_sample_m}")
        if not self.range_noise_std_m >= 0:
            raise ValueError(f"range_noise_std_m must be >= 0, got {self.range_noise_std_m}")
        if self.max_chunk < 2:
            raise ValueError(f"max_chunk must be >= 2, got {self.max_chunk}")
        if self.scan_model not in ("grid", "exact"):
            raise ValueError(f"scan_model must be 'grid' or 'exact', got {self.scan_model!r}")
        if self.scan_bins < 4:
            raise ValueError(f"scan_bins must be >= 4, got {self.scan_bins}")


@dataclass(frozen=True, slots=True)
class StepResult:
    """What :meth:`Sim.step` returns: the new ``now``, events, and scans by robot."""

    now: float
    events: tuple[Event, ...]
    scans: dict[str, ScanResult]


@dataclass(frozen=True, slots=True)
class AdvanceResult:
    """What :meth:`Sim.advance_until` returns: the new ``now``, events and periodic scans."""

    now: float
    events: tuple[Event, ...]
    scans: ScanBatch


@dataclass(slots=True)
class _Body:
    spec: RobotSpec
    radius: float  # effective collision radius, metres
    x: float
    y: float
    theta: float
    plan: Plan | None = None
    alive: bool = True
    sensor_ok: bool = True
    drive_ok: bool = True
    degrade: float = 1.0
    trail: list[FloatArray] = field(default_factory=list)

    @property
    def factor(self) -> float:
        return self.degrade if (self.drive_ok and self.alive) else 0.0

    def pose(self) -> Pose:
        return Pose(self.x, self.y, self.theta)

    @property
    def moving(self) -> bool:
        """Following a timed plan."""
        return self.plan is not None and self.plan.t is not None


class Sim:
    """The simulated world with robots in it (see module docstring)."""

    def __init__(self, world: World, config: SimConfig | None = None, *, seed: int = 0) -> None:
        self.world = world
        self.config = config or SimConfig()
        self._scanner: Scanner
        if self.config.scan_model == "grid":
            self._scanner = GridScanner(world, self.config.range_noise_std_m, self.config.scan_bins)
        else:
            self._scanner = ExactScanner(world, self.config.range_noise_std_m)
        self._clear = Clearance(world.occupied, world.cell_size)
        self._ds = self.config.path_sample_m or world.cell_size / 2.0
        self.reset(seed)

    # ---- lifecycle --------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Time 0, no robots, nothing seen; the noise generator reseeded with ``seed``."""
        self.now = 0.0
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._bodies: dict[str, _Body] = {}
        self._pending: list[Event] = []
        self._scanner.reset()

    @property
    def robots(self) -> tuple[str, ...]:
        """Names of all bodies in the world (killed ones included), in the order added."""
        return tuple(self._bodies)

    @property
    def agents(self) -> tuple[str, ...]:
        """Names of live robots (PettingZoo's ``agents``)."""
        return tuple(n for n, b in self._bodies.items() if b.alive)

    def _body(self, name: str) -> _Body:
        b = self._bodies.get(name)
        if b is None:
            raise CommandError(name, "unknown robot")
        return b

    def _live(self, name: str) -> _Body:
        b = self._body(name)
        if not b.alive:
            raise CommandError(name, "robot is dead (killed)")
        return b

    def add_robot(self, spec: RobotSpec, pose: Pose | None = None) -> Pose:
        """Put a robot in the world at ``pose`` (default: the first clear spot in a spiral
        around the start area's centre).  Raises ``ValueError`` if the name is taken or the
        pose is not clear of obstacles, the grid edge and other robots."""
        if spec.name in self._bodies:
            raise ValueError(f"robot {spec.name!r} is already in the world")
        r = effective_radius(spec.radius_m, self.world.cell_size)
        if pose is None:
            pose = self._free_spot(r)
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
            raise ValueError(f"pose must be finite, got {pose}")
        if not self._clear.point_clear(pose.x, pose.y, r):
            raise ValueError(f"pose {pose} for {spec.name!r} is not clear of obstacles/edge")
        if not self._clear_of_robots(pose.x, pose.y, r):
            raise ValueError(f"pose {pose} for {spec.name!r} overlaps another robot")
        body = _Body(spec, r, float(pose.x), float(pose.y), float(pose.theta))
        body.trail.append(np.array([[self.now, body.x, body.y, body.theta]]))
        self._bodies[spec.name] = body
        return body.pose()

    def remove_robot(self, name: str) -> None:
        """Take a robot (live or dead) out of the world; what it saw stays seen."""
        self._body(name)
        del self._bodies[name]
        self._pending = [e for e in self._pending if e.robot != name]

    def _clear_of_robots(self, x: float, y: float, r: float, skip: str | None = None) -> bool:
        for n, b in self._bodies.items():
            if n != skip and math.hypot(b.x - x, b.y - y) < r + b.radius:
                return False
        return True

    def _free_spot(self, r: float) -> Pose:
        sx, sy = self.world.start
        step = 2 * r + 0.1
        ring = 0
        limit = max(self.world.width_m, self.world.height_m) / step + 2
        while ring <= limit:
            for i in range(-ring, ring + 1):
                for j in range(-ring, ring + 1):
                    if max(abs(i), abs(j)) != ring:
                        continue
                    x, y = sx + j * step, sy + i * step
                    if self._clear.point_clear(x, y, r) and self._clear_of_robots(x, y, r):
                        return Pose(x, y, 0.0)
            ring += 1
        raise ValueError("no free spot for a robot anywhere in the world")

    # ---- queries ----------------------------------------------------------------------
    def pose(self, name: str) -> Pose:
        """The robot's current pose (ground truth)."""
        return self._body(name).pose()

    def moving(self, name: str) -> bool:
        """Whether the robot is alive and following a timed plan (``state(name).moving`` of
        a live robot, without building its state: the world server asks this of every
        watched or scanning body in every physics chunk)."""
        b = self._bodies.get(name)
        return b is not None and b.alive and b.moving

    def state(self, name: str) -> RobotState:
        """The robot's current state (ground truth)."""
        b = self._body(name)
        return RobotState(
            spec=b.spec,
            pose=b.pose(),
            moving=b.moving,
            alive=b.alive,
            sensor_ok=b.sensor_ok,
            drive_ok=b.drive_ok,
            degrade=b.degrade,
        )

    def trail_array(self, name: str) -> FloatArray:
        """The robot's trail: rows ``(t, x, y, theta)`` in time order (ground truth)."""
        return np.concatenate(self._body(name).trail, axis=0)

    def trail_length(self, name: str) -> int:
        """How many trail pieces the robot has so far (a cursor for :meth:`trail_since`)."""
        return len(self._body(name).trail)

    def trail_since(self, name: str, cursor: int) -> FloatArray:
        """Trail rows ``(t, x, y, theta)`` from piece ``cursor`` on, with the last row before
        it prepended (so consecutive windows join up); for odometry between releases."""
        chunks = self._body(name).trail
        new = chunks[cursor:]
        if not new:
            return np.zeros((0, 4))
        if cursor > 0:
            new = [chunks[cursor - 1][-1:], *new]
        return np.concatenate(new, axis=0)

    def trail(self, name: str) -> list[Pose]:
        """The robot's trail as poses (ground truth)."""
        return [Pose(float(x), float(y), float(th)) for _, x, y, th in self.trail_array(name)]

    def seen_mask(self) -> BoolArray:
        """Cells seen by any scan so far (a copy; ground truth)."""
        return self._scanner.seen().copy()

    def coverage(self) -> Coverage:
        """Explorable area seen by any robot's scans (ground truth, m²)."""
        a = self.world.cell_area_m2
        seen = float(np.count_nonzero(self._scanner.seen() & self.world.explorable)) * a
        return Coverage(seen_m2=seen, explorable_m2=self.world.explorable_area_m2)

    # ---- faults -----------------------------------------------------------------------
    def degrade(self, name: str, factor: float) -> None:
        """Poor performance: scale the robot's speed by ``factor`` (0 < factor ≤ 1; 1 heals)."""
        if not (math.isfinite(factor) and 0 < factor <= 1):
            raise ValueError(f"degrade factor must be in (0, 1], got {factor}")
        b = self._live(name)
        self._replan(b, lambda: setattr(b, "degrade", float(factor)))

    def drive_fault(self, name: str, failed: bool = True) -> None:
        """Partial failure: the drive stalls (``failed``) or works again."""
        b = self._live(name)
        self._replan(b, lambda: setattr(b, "drive_ok", not failed))

    def sensor_fault(self, name: str, failed: bool = True) -> None:
        """Partial failure: scans return nothing (``failed``) or work again."""
        self._live(name).sensor_ok = not failed

    def apply_fault(self, name: str, fault: str, factor: float = 1.0) -> None:
        """One of the fault models by name: ``degrade`` (by ``factor``), ``sensor``,
        ``drive``, ``kill``, or ``clear`` (heal degrade, sensor and drive).  The one
        dispatcher the world server and test harnesses share; ``ValueError`` otherwise."""
        if fault == "degrade":
            self.degrade(name, factor)
        elif fault == "sensor":
            self.sensor_fault(name)
        elif fault == "drive":
            self.drive_fault(name)
        elif fault == "kill":
            self.kill(name)
        elif fault == "clear":
            self.degrade(name, 1.0)
            self.sensor_fault(name, False)
            self.drive_fault(name, False)
        else:
            raise ValueError(f"unknown fault {fault!r} (degrade, sensor, drive, kill, clear)")

    def kill(self, name: str) -> None:
        """Complete failure: the robot stops for good and stays as an obstacle."""
        b = self._live(name)
        self._replan(b, lambda: setattr(b, "alive", False))
        b.plan = None

    def revive(self, name: str) -> None:
        """A robot taken for dead is back (its link healed, its process resumed): it senses
        and moves again from where it stands, with no plan."""
        b = self._body(name)
        b.alive = True
        b.plan = None

    def _replan(self, b: _Body, change: Callable[[], None]) -> None:
        """Apply a change to the body's factors at ``now``, re-timing its plan from here."""
        if b.plan is not None:
            self._sync(b)
            b.plan = b.plan.remainder(self.now)
        change()
        if b.plan is not None:
            b.plan.retime(self.now, b.factor)

    def _sync(self, b: _Body) -> None:
        """Set the body's pose fields from its plan at ``now``."""
        if b.plan is not None and b.plan.t is not None:
            x, y, th = b.plan.at(np.array([self.now]))
            b.x, b.y, b.theta = float(x[0]), float(y[0]), float(th[0])

    # ---- commands ---------------------------------------------------------------------
    def command(self, name: str, cmd: Command) -> ScanResult | None:
        """Apply one command now.  ``Scan`` returns its result; others return ``None``.

        Raises :class:`CommandError` (a ``ValueError``) for an unknown or dead robot or a
        malformed command; the world is unchanged then.
        """
        b = self._live(name)
        if isinstance(cmd, Scan):
            return self.scan(name)
        if isinstance(cmd, Stop):
            self._sync(b)
            b.plan = None
            return None
        if isinstance(cmd, FollowPath):
            pts = check_waypoints(name, cmd, self.world.width_m, self.world.height_m)
            speed = check_speed(name, b.spec.speed_mps, cmd.speed_mps)
            self._start_plan(b, pts, speed)
            return None
        if isinstance(cmd, SetVelocity):
            if not (math.isfinite(cmd.vx) and math.isfinite(cmd.vy)):
                raise CommandError(name, f"velocity must be finite, got ({cmd.vx}, {cmd.vy})")
            v = math.hypot(cmd.vx, cmd.vy)
            self._sync(b)
            if v == 0:
                b.plan = None
                return None
            speed = min(v, b.spec.speed_mps)
            ux, uy = cmd.vx / v, cmd.vy / v
            far = distance_to_edge(b.x, b.y, ux, uy, self.world.width_m, self.world.height_m)
            pts = np.array([[b.x + ux * far, b.y + uy * far]])
            self._start_plan(b, pts, speed)
            return None
        raise CommandError(name, f"unknown command {cmd!r}")

    def _start_plan(self, b: _Body, waypoints: FloatArray, speed: float) -> None:
        self._sync(b)
        corners = np.concatenate([np.array([[b.x, b.y]]), waypoints], axis=0)
        xy = densify(corners, self._ds)
        a, c = xy[:-1], xy[1:]
        ok = self._clear.segments_clear(a, c, b.radius)
        end_kind, reason = EventKind.PATH_DONE, ""
        if not ok.all():
            j = int(np.argmin(ok))
            xy = xy[: j + 1]
            end_kind = EventKind.PATH_BLOCKED
            reason = "obstacle" if self._hits_obstacle(xy[-1], b) else "edge"
        # Without zero-length steps; per segment its length, direction and terrain factor.
        xy, seg_len, dx, dy, terrain = plan_segments(
            xy, self.world.bog, self.world.cell_size, self.config.bog_factor,
            b.spec.drive != "tracked",
        )  # fmt: skip
        theta = np.arctan2(dy, dx) if seg_len.size else np.array([b.theta])
        plan = Plan(xy, seg_len, terrain, theta, speed, end_kind, reason)
        plan.retime(self.now, b.factor)
        if seg_len.size == 0:
            # Nothing to drive: report at once (on the next advance, at this time).
            b.plan = None
            self._pending.append(Event(self.now, b.spec.name, end_kind, reason, b.pose()))
            return
        b.plan = plan

    def _hits_obstacle(self, p: FloatArray, b: _Body) -> bool:
        """Is the blocking thing near ``p`` a real obstacle (vs only the grid edge)?"""
        r = b.radius + self._ds
        x, y = float(p[0]), float(p[1])
        cs = self.world.cell_size
        r0, r1 = max(0, math.floor((y - r) / cs)), min(self.world.rows, math.ceil((y + r) / cs))
        c0, c1 = max(0, math.floor((x - r) / cs)), min(self.world.cols, math.ceil((x + r) / cs))
        return bool(self.world.occupied[r0:r1, c0:c1].any())

    # ---- scanning ---------------------------------------------------------------------
    def scan(self, name: str) -> ScanResult:
        """One line scan by a live robot from its current pose (empty if its sensor failed)."""
        b = self._live(name)
        self._sync(b)
        shots = Shots.one(self.now, b, b.x, b.y, b.theta)
        batch = self._scanner.scan(shots, self.rng, self._reach())
        return batch[0]

    def prepare(
        self, *, scans: bool = True, cache: Path | None = None, whole_table: bool = False
    ) -> None:
        """Per-world set-up now rather than during the first commands and scans: each
        body's clearance mask for path samples and (``scans``) the grid scan table
        (:meth:`prepare_scans`, with its ``cache`` and ``whole_table``)."""
        if scans:
            self.prepare_scans(cache, whole=whole_table)
        for b in self._bodies.values():
            self._clear.warm(b.radius, self._ds)

    def prepare_scans(self, cache: Path | None = None, *, whole: bool = False) -> float:
        """Make the grid model's table for the bodies' sensor ranges now (its entries are
        computed on their first look-up, see :mod:`worldsim.scantable`); returns the
        table's range in metres (0 with the exact model, which needs no table).  With
        ``cache`` (a directory), a whole table built before for the same world and range is
        loaded from there, or the whole table is built now and stored there; ``whole``
        builds the whole table now without a cache."""
        return self._scanner.prepare(self._reach(), cache, whole=whole)

    def _reach(self) -> float:
        """The longest sensor range of any body (0 with none): what scans must reach."""
        return max([0.0, *(b.spec.sensor_range_m for b in self._bodies.values())])

    # ---- time -------------------------------------------------------------------------
    def step(self, commands: Mapping[str, Command | Iterable[Command]], dt: float) -> StepResult:
        """PettingZoo-style step: apply motion commands now, advance ``dt`` sim seconds, then
        take the requested scans at the new time.  Commands are applied in robot-name order;
        a refused command raises :class:`CommandError` before anything changes."""
        plan: list[tuple[str, Command]] = []
        for name in sorted(commands):
            value = commands[name]
            cmds = [value] if isinstance(value, FollowPath | SetVelocity | Stop | Scan) else value
            self._live(name)
            plan.extend((name, c) for c in cmds)
        for name, c in plan:  # validate all first: all or nothing
            if isinstance(c, FollowPath):
                check_waypoints(name, c, self.world.width_m, self.world.height_m)
                check_speed(name, self._bodies[name].spec.speed_mps, c.speed_mps)
            elif isinstance(c, SetVelocity) and not (math.isfinite(c.vx) and math.isfinite(c.vy)):
                raise CommandError(name, "velocity must be finite")
            elif not isinstance(c, FollowPath | SetVelocity | Stop | Scan):
                raise CommandError(name, f"unknown command {c!r}")
        scanners: list[str] = []
        for name, c in plan:
            if isinstance(c, Scan):
                scanners.append(name)
            else:
                self.command(name, c)
        res = self.advance_until(self.now + dt)
        taking = [self._bodies[n] for n in scanners if n in self._bodies]
        taking = [b for b in taking if b.alive]
        k = len(taking)
        batch = self._scanner.scan(
            Shots(
                taking,
                np.full(k, self.now),
                np.arange(k, dtype=np.intp),
                np.array([b.x for b in taking], dtype=np.float64),
                np.array([b.y for b in taking], dtype=np.float64),
                np.array([b.theta for b in taking], dtype=np.float64),
            ),
            self.rng,
            self._reach(),
        )
        return StepResult(self.now, res.events, {s.robot: s for s in batch})

    def advance(self, dt: float) -> tuple[Event, ...]:
        """Run physics for ``dt`` sim seconds; return the events, in time order."""
        return self.advance_until(self.now + dt).events

    def advance_until(
        self,
        t: float,
        *,
        until_event: bool = False,
        scan_period: float | None = None,
        scanners: Sequence[str] | None = None,
    ) -> AdvanceResult:
        """Run physics up to sim time ``t`` with no outside round trip.

        ``until_event``: stop early at the first event (its time becomes ``now``).
        ``scan_period``: live robots (or only ``scanners``) scan at every multiple of the
        period in ``(now, t]`` (on the absolute sim clock); the scans come back as one
        :class:`ScanBatch`, in time then robot order.
        """
        if not math.isfinite(t):
            raise ValueError(f"t must be finite sim seconds, got {t}")
        if t < self.now - _EPS_T:
            raise ValueError(f"cannot go back in time: now={self.now}, t={t}")
        if scan_period is not None and not (scan_period > 0 and math.isfinite(scan_period)):
            raise ValueError(f"scan_period must be positive sim seconds, got {scan_period}")
        scan_names = tuple(self._bodies) if scanners is None else tuple(scanners)
        for n in scan_names:
            self._body(n)
        events: list[Event] = []
        shots: list[ShotPart] = []
        bodies = list(self._bodies.values())
        if self._pending:
            events.extend(self._pending)
            self._pending = []
            if until_event:
                return AdvanceResult(self.now, tuple(events), empty_batch())
        scan_times = np.zeros(0)
        if scan_period is not None:
            k0 = math.floor(self.now / scan_period + 1e-9) + 1
            k1 = math.floor(t / scan_period + 1e-9)
            scan_times = np.arange(k0, k1 + 1, dtype=np.float64) * scan_period
        while True:
            stop_at = t
            if until_event:
                ends = [b.plan.end_time for b in self._bodies.values() if b.plan is not None]
                if ends:
                    stop_at = min(stop_at, max(self.now, min(ends)))
            reached, evs = self._run(stop_at, scan_times, scan_names, shots)
            events.extend(evs)
            if reached >= t or (until_event and evs):
                break
        events.sort(key=lambda e: e.time)
        batch = self._scanner.scan(Shots.join(bodies, shots), self.rng, self._reach())
        return AdvanceResult(self.now, tuple(events), batch)

    def _grid(self, t_end: float, scan_times: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The next chunk's time grid after ``now``: physics ticks (multiples of
        ``physics_dt``), scan times and the chunk's end (``t_end`` unless the chunk is full);
        equal times collapse to one grid point, a scan point if any of its copies is a scan
        time (:func:`worldsim.kernels.time_grid`)."""
        dt = self.config.physics_dt
        k0 = math.floor(self.now / dt + 1e-9) + 1
        k1 = min(k0 + self.config.max_chunk - 1, math.ceil(t_end / dt))
        times = np.ascontiguousarray(scan_times, dtype=np.float64)
        grid, is_scan = time_grid(self.now, t_end, dt, k0, k1, self.config.max_chunk, _EPS_T,
                                  times)  # fmt: skip
        return grid, is_scan

    def _may_meet(self, bodies: list[_Body], px: FloatArray, py: FloatArray) -> bool:
        """Can any two bodies come within contact during this chunk?  A cheap bound before
        the exact pairwise check: the distance between the boxes around two bodies'
        positions is a lower bound on their distance, and contact needs less than the sum
        of radii plus half of both bodies' largest step (the check's motion margin; a step
        spans at most ``physics_dt``, the time grid's spacing)."""
        half_dt = self.config.physics_dt / 2.0
        reach = np.array([b.radius + b.spec.speed_mps * half_dt + 1e-9 for b in bodies])
        return bool(may_meet(px, py, reach))

    def _run(
        self,
        t_end: float,
        scan_times: FloatArray,
        scan_names: tuple[str, ...],
        shots: list[ShotPart],
    ) -> tuple[float, list[Event]]:
        """Advance towards ``t_end`` by one chunk; return the time reached and events."""
        bodies = list(self._bodies.values())
        names = list(self._bodies)
        events: list[Event] = []
        if t_end <= self.now + _EPS_T:
            self.now = max(self.now, t_end)
            return self.now, events
        grid, is_scan = self._grid(t_end, scan_times)
        n, kk = len(bodies), grid.size
        px = np.empty((kk + 1, n))
        py = np.empty((kk + 1, n))
        pth = np.empty((kk + 1, n))
        moving = np.zeros(n, dtype=np.bool_)
        # Every body where it is, in every row (three fills, not three per body); then the
        # moving ones' columns from their plans.
        here = np.array([(b.x, b.y, b.theta) for b in bodies], dtype=np.float64).reshape(n, 3)
        px[:], py[:], pth[:] = here[:, 0], here[:, 1], here[:, 2]
        for i, b in enumerate(bodies):
            if b.plan is not None and b.plan.t is not None:
                moving[i] = True
                px[1:, i], py[1:, i], pth[1:, i] = b.plan.at(grid)
        k_stop = kk  # commit up to grid index k_stop - 1 (i.e. rows 1..k_stop)
        blocked: list[int] = []
        if n >= 2 and moving.any() and self._may_meet(bodies, px, py):
            dx = np.diff(px, axis=0)
            dy = np.diff(py, axis=0)
            rx = px[1:, :, None] - px[1:, None, :]
            ry = py[1:, :, None] - py[1:, None, :]
            d2 = rx * rx + ry * ry
            ddx = dx[:, :, None] - dx[:, None, :]
            ddy = dy[:, :, None] - dy[:, None, :]
            rel2 = ddx * ddx + ddy * ddy
            radii = np.array([b.radius for b in bodies])
            rsum = radii[:, None] + radii[None, :]
            conflict = (d2 < rsum * rsum + rel2 / 4.0) & (rel2 > 0)
            conflict &= ~np.eye(n, dtype=np.bool_)[None, :, :]
            any_k = conflict.any(axis=(1, 2))
            if any_k.any():
                k = int(np.argmax(any_k))  # grid index of the first conflict
                k_stop = k  # commit rows 1..k (grid indices < k)
                moved = (dx[k] != 0) | (dy[k] != 0)
                pair = conflict[k]
                involved = pair.any(axis=1) | pair.any(axis=0)
                blocked = [int(i) for i in np.flatnonzero(involved & moved)]
        t_reached = float(grid[k_stop - 1]) if k_stop > 0 else self.now
        # Commit poses and trails up to t_reached.
        if k_stop > 0 and moving.any():
            # One (k, 4, n) block for every body; each moving body keeps a (k, 4) view of it.
            block = np.empty((k_stop, 4, n))
            block[:, 0, :] = grid[:k_stop, None]
            block[:, 1, :] = px[1 : k_stop + 1]
            block[:, 2, :] = py[1 : k_stop + 1]
            block[:, 3, :] = pth[1 : k_stop + 1]
            for i in np.flatnonzero(moving).tolist():
                bodies[i].trail.append(block[:, :, i])
        last_x, last_y, last_th = px[k_stop].tolist(), py[k_stop].tolist(), pth[k_stop].tolist()
        for i, b in enumerate(bodies):
            b.x, b.y, b.theta = last_x[i], last_y[i], last_th[i]
        # Scans at scan times inside the committed part (time-major, then body order).
        if is_scan[:k_stop].any():
            ib = np.array(
                [i for i, nm in enumerate(names) if nm in scan_names and bodies[i].alive],
                dtype=np.intp,
            )
            if ib.size:
                kq = np.flatnonzero(is_scan[:k_stop])
                rows = kq + 1
                if ib.size == n:  # every body scans (the usual case): no column gather
                    sx, sy, sth = px[rows].ravel(), py[rows].ravel(), pth[rows].ravel()
                else:  # one gather of rows × scanning columns (not rows, then columns)
                    at = (rows[:, None], ib)
                    sx, sy, sth = px[at].ravel(), py[at].ravel(), pth[at].ravel()
                body = np.empty((kq.size, ib.size), np.intp)  # np.tile(ib, kq.size), as
                body[:] = ib  # one copy without its Python wrapper's cost
                shots.append((np.repeat(grid[kq], ib.size), body.reshape(-1), sx, sy, sth))
        self.now = t_reached
        for i in blocked:
            b = bodies[i]
            b.plan = None
            events.append(Event(self.now, names[i], EventKind.PATH_BLOCKED, "robot", b.pose()))
        for i, b in enumerate(bodies):
            if b.plan is not None and b.plan.end_time <= self.now + _EPS_T:
                end = b.plan
                b.plan = None
                b.x, b.y = float(end.xy[-1, 0]), float(end.xy[-1, 1])
                ev = Event(end.end_time, names[i], end.end_kind, end.end_reason, b.pose())
                events.append(ev)
        return self.now, events


def as_int_cells(rows: IntArray, cols: IntArray) -> npt.NDArray[np.intp]:
    """Stack ``(rows, cols)`` into an (n, 2) array (a small convenience for callers)."""
    return np.stack([rows, cols], axis=1)
