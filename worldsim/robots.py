"""Values for robots in the world: specs, poses, commands, events and scan results.

Units: metres, sim seconds, radians; headings as in :mod:`worldsim.world` (from ``+x`` toward
``+y``, the y-down frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

import numpy as np
import numpy.typing as npt

from worldsim.kernels import release_cells

Drive = Literal["wheeled", "tracked"]
DRIVES: tuple[Drive, ...] = ("wheeled", "tracked")

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """A robot body and its line scanner.

    ``speed_mps``: nominal (top) speed in m/s (a team file's ``act.base_performance``).
    ``sensor_range_m``: scanner max range in metres (a team file's ``sense.laser``).
    ``fov_rad``: scanner field of view, centred on the heading (2π = all round).
    ``angular_step_rad``: angle between adjacent rays.
    ``drive``: ``"tracked"`` drives are rated for bog (no slow-down); ``"wheeled"`` are not.
    ``radius_m``: the body is a disc of this radius.
    """

    name: str
    speed_mps: float = 0.5
    sensor_range_m: float = 4.0
    fov_rad: float = math.pi
    angular_step_rad: float = math.radians(2.0)
    drive: Drive = "wheeled"
    radius_m: float = 0.2

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        _positive("speed_mps", self.speed_mps)
        _positive("sensor_range_m", self.sensor_range_m)
        _positive("angular_step_rad", self.angular_step_rad)
        _positive("radius_m", self.radius_m)
        if not (math.isfinite(self.fov_rad) and 0 <= self.fov_rad <= 2 * math.pi):
            raise ValueError(f"fov_rad must be in [0, 2π], got {self.fov_rad!r}")
        if self.drive not in DRIVES:
            raise ValueError(f"drive must be one of {DRIVES}, got {self.drive!r}")

    def ray_offsets(self) -> FloatArray:
        """Ray angles relative to the heading, radians, left to right, symmetric about 0.

        A full circle (``fov_rad`` ≈ 2π) has ``round(2π / step)`` rays with no duplicate at ±π;
        otherwise ``floor(fov / step) + 1`` rays span the field of view.
        """
        full = abs(self.fov_rad - 2 * math.pi) < 1e-9
        if full:
            n = max(1, round(2 * math.pi / self.angular_step_rad))
            return np.arange(n, dtype=np.float64) * (2 * math.pi / n) - math.pi
        n = math.floor(self.fov_rad / self.angular_step_rad + 1e-9) + 1
        return (np.arange(n, dtype=np.float64) - (n - 1) / 2.0) * self.angular_step_rad


@dataclass(frozen=True, slots=True)
class Pose:
    """A body pose: ``(x, y)`` metres and heading ``theta`` radians."""

    x: float
    y: float
    theta: float = 0.0


# ---- commands ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FollowPath:
    """Drive through ``waypoints`` ((x, y) metres) in order, from the current position.

    ``speed_mps`` caps the speed below the robot's top speed (``None``: top speed).
    """

    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float | None = None

    @staticmethod
    def of(points: Sequence[Sequence[float]], speed_mps: float | None = None) -> FollowPath:
        """Build from any sequence of (x, y) pairs."""
        return FollowPath(tuple((float(p[0]), float(p[1])) for p in points), speed_mps)


@dataclass(frozen=True, slots=True)
class SetVelocity:
    """Drive straight with velocity ``(vx, vy)`` m/s (speed capped at the top speed) until
    stopped or blocked."""

    vx: float
    vy: float


@dataclass(frozen=True, slots=True)
class Stop:
    """Stop now (no event)."""


@dataclass(frozen=True, slots=True)
class Scan:
    """Take one line scan."""


Command = FollowPath | SetVelocity | Stop | Scan


class CommandError(ValueError):
    """A command the world refuses (unknown or dead robot, malformed values)."""

    def __init__(self, robot: str, reason: str) -> None:
        super().__init__(f"robot {robot!r}: {reason}")
        self.robot = robot
        self.reason = reason


# ---- events ------------------------------------------------------------------------------


class EventKind(StrEnum):
    """What happened to a robot's motion."""

    PATH_DONE = "path_done"  # reached the last waypoint (or the velocity run ended cleanly)
    PATH_BLOCKED = "path_blocked"  # stopped short: see Event.reason


@dataclass(frozen=True, slots=True)
class Event:
    """A motion event at sim ``time`` seconds; ``reason`` for blocked: obstacle, robot, edge."""

    time: float
    robot: str
    kind: EventKind
    reason: str = ""
    pose: Pose | None = None


# ---- observations ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class ScanResult:
    """One line scan taken at sim ``time`` seconds from ``pose``.

    ``angles``: absolute ray headings (radians); ``ranges``: metres to the first obstacle, the
    grid edge or ``max_range_m``; ``hit``: the ray stopped on an obstacle.  ``cells_seen`` is a
    pair ``(rows, cols)`` of every cell a ray saw (free cells and hit cells; a cell seen by
    several rays appears several times); ``cells_hit`` the obstacle cells hit.  A robot whose
    sensor has failed gets a result with empty arrays (``empty`` is True).
    """

    robot: str
    time: float
    pose: Pose
    max_range_m: float
    angles: FloatArray
    ranges: FloatArray
    hit: BoolArray
    cells_seen: tuple[IntArray, IntArray]
    cells_hit: tuple[IntArray, IntArray]

    @property
    def empty(self) -> bool:
        """True when the scan returned nothing (a failed sensor)."""
        return self.ranges.size == 0

    @property
    def n_rays(self) -> int:
        """Number of rays returned."""
        return int(self.ranges.size)


def empty_scan(robot: str, time: float, pose: Pose, max_range_m: float) -> ScanResult:
    """The result of a scan by a robot whose sensor has failed."""
    f = np.zeros(0, dtype=np.float64)
    i = np.zeros(0, dtype=np.intp)
    return ScanResult(robot, time, pose, max_range_m, f, f, np.zeros(0, np.bool_), (i, i), (i, i))


CellLists = tuple[IntArray, IntArray, IntArray, IntArray, IntArray]
"""``(hit_rows, hit_cols, seen_start, seen_rows, seen_cols)`` of a :class:`ScanBatch`."""

Collected = tuple[IntArray, IntArray, IntArray, IntArray]
"""``(seen_cells, seen_start, hit_cells, hit_start)``: see :meth:`ScanBatch.collect`."""

#: What :meth:`ScanBatch.collect` calls: ``(owner, seen, hits)`` to :data:`Collected`.
Collector = Callable[[IntArray, BoolArray, BoolArray], Collected]


def hand_out(
    seen: BoolArray, hits: BoolArray, seen_cells: IntArray, hit_cells: IntArray
) -> tuple[IntArray, IntArray]:
    """A body's cells since its last release, from what :meth:`ScanBatch.collect` filed
    under it (``seen``, ``hits``: its rows of the masks; ``seen_cells``, ``hit_cells``: the
    cells set there, each once): ``(free, hit)``, sorted, hit cells not among the free
    ones; its rows are cleared for the next release."""
    free = np.sort(release_cells(seen, hits, seen_cells, hit_cells))
    return free, np.sort(hit_cells)


@dataclass(frozen=True, slots=True, eq=False)
class ScanBatch:
    """Many scans held as flat arrays; :class:`ScanResult` objects are built on demand.

    Scan ``k`` was taken by ``robots[k]`` at ``times[k]`` from pose ``(x[k], y[k], theta[k])``;
    its rays are ``ray_start[k]:ray_start[k+1]`` of ``angles``/``ranges``/``hit`` and its seen
    cells ``seen_start[k]:seen_start[k+1]`` of ``seen_rows``/``seen_cols``.  ``failed[k]`` marks
    a failed sensor (no rays).

    The cell lists (hit cells, seen cells) come from ``cell_lists``, called at most once and
    only when one of them is read: listing every seen cell costs more than the ranges, and
    many consumers (a benchmark, a robot that only needs ranges) never read them.
    ``collector`` files the same cells under owners as distinct cells (:meth:`collect`)
    without listing them.
    """

    robots: tuple[str, ...]
    times: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    max_range_m: FloatArray
    failed: BoolArray
    ray_start: IntArray
    angles: FloatArray
    ranges: FloatArray
    hit: BoolArray
    cell_lists: Callable[[], CellLists]
    collector: Collector
    _memo: list[CellLists] = field(default_factory=list, repr=False)

    def _cells(self) -> CellLists:
        if not self._memo:
            self._memo.append(self.cell_lists())
        return self._memo[0]

    @property
    def hit_rows(self) -> IntArray:
        """Per ray, the row of the obstacle cell hit (−1 where no hit)."""
        return self._cells()[0]

    @property
    def hit_cols(self) -> IntArray:
        """Per ray, the column of the obstacle cell hit (−1 where no hit)."""
        return self._cells()[1]

    @property
    def seen_start(self) -> IntArray:
        """Scan ``k``'s seen cells are ``seen_start[k]:seen_start[k+1]``."""
        return self._cells()[2]

    @property
    def seen_rows(self) -> IntArray:
        return self._cells()[3]

    @property
    def seen_cols(self) -> IntArray:
        return self._cells()[4]

    def collect(self, owner: IntArray, seen: BoolArray, hits: BoolArray) -> Collected:
        """File the cells the scans saw and hit under their owners, distinct: scan ``k``
        belongs to row ``owner[k]`` of the ``owners x cells`` masks ``seen`` and ``hits``
        (``-1``: to nobody).  A seen cell (flat, ``row * cols + col``; hit cells are seen
        too) not yet set in its owner's row of ``seen`` is set there, a hit cell likewise in
        ``hits``; returns ``(seen_cells, seen_start, hit_cells, hit_start)``, the cells
        newly set grouped by owner: owner ``o``'s are
        ``seen_cells[seen_start[o]:seen_start[o + 1]]`` (``owners + 1`` starts; a slice
        each, no mask to build per owner), and likewise the hit cells.  Records coverage as
        reading the cell lists does; the lists stay readable after."""
        return self.collector(owner, seen, hits)

    def __len__(self) -> int:
        return len(self.robots)

    def __getitem__(self, k: int) -> ScanResult:
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        k %= len(self)
        pose = Pose(float(self.x[k]), float(self.y[k]), float(self.theta[k]))
        name, t, mr = self.robots[k], float(self.times[k]), float(self.max_range_m[k])
        if self.failed[k]:
            return empty_scan(name, t, pose, mr)
        a, b = int(self.ray_start[k]), int(self.ray_start[k + 1])
        hit_rows, hit_cols, seen_start, seen_rows, seen_cols = self._cells()
        s, e = int(seen_start[k]), int(seen_start[k + 1])
        hit = self.hit[a:b]
        return ScanResult(
            robot=name,
            time=t,
            pose=pose,
            max_range_m=mr,
            angles=self.angles[a:b],
            ranges=self.ranges[a:b],
            hit=hit,
            cells_seen=(seen_rows[s:e], seen_cols[s:e]),
            cells_hit=(hit_rows[a:b][hit], hit_cols[a:b][hit]),
        )

    def __iter__(self) -> Iterator[ScanResult]:
        for k in range(len(self)):
            yield self[k]

    def for_robot(self, name: str) -> list[ScanResult]:
        """This robot's scans in time order."""
        return [self[k] for k, r in enumerate(self.robots) if r == name]

    @property
    def n_rays(self) -> int:
        """Total rays in the batch."""
        return int(self.ranges.size)


def empty_batch() -> ScanBatch:
    """A batch holding no scans."""
    f = np.zeros(0, dtype=np.float64)
    i = np.zeros(0, dtype=np.intp)
    z = np.zeros(1, dtype=np.intp)
    b = np.zeros(0, dtype=np.bool_)

    def nothing(owner: IntArray, seen: BoolArray, hits: BoolArray) -> Collected:
        start = np.zeros(seen.shape[0] + 1, dtype=np.intp)
        return i, start, i, start

    return ScanBatch((), f, f, f, f, f, b, z, f, f, b, lambda: (i, i, z, i, i), nothing)


@dataclass(frozen=True, slots=True)
class RobotState:
    """A robot's state (ground truth; for experiments and the server, not for agents)."""

    spec: RobotSpec
    pose: Pose
    moving: bool
    alive: bool
    sensor_ok: bool
    drive_ok: bool
    degrade: float


@dataclass(frozen=True, slots=True)
class Coverage:
    """Explorable area seen by any robot's scans: ``seen_m2`` of ``explorable_m2`` m²."""

    seen_m2: float
    explorable_m2: float

    @property
    def fraction(self) -> float:
        """Seen over explorable (0..1)."""
        return self.seen_m2 / self.explorable_m2 if self.explorable_m2 > 0 else 0.0
