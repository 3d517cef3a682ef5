"""The explorer's brain (paper §5): reach the assigned local world by the planner's route,
cover it with frontier goals and A* on its own map, report map patches until they are
acknowledged, and tell its planner when the local world is done.

Modes (one transition table, :data:`_MOVES`)::

    idle   --AreaAssign(w)-->  route (route given) | cover
    route  --arrived / route ended-->  cover
    cover  --no reachable unknown cell-->  done  (ExplorerState(done=True))
    done   --AreaAssign(w)-->  route | cover
    any    --AreaAssign(-1)-->  idle
    route, cover --scans come back empty-->  blind  (dead sensor: hold position)

Decisions:

* **Planning.**  Goals come from :func:`~agents.exploration.next_goal` on the explorer's own
  map, optimistic through unknown cells.  Known obstacles are grown by the robot's
  footprint (:func:`~agents.brains.common.clearance_cells`) and the grid border is a wall,
  as in the world's disc clearance check.  The explorer replans when its goal cell has
  been seen or its path is blocked by what it has learnt.  It does not poll for either:
  with each path it hands the world a :class:`~protocol.messages.Watch` (the goal cell;
  every cell whose obstacle would block the rest of the path; on a route, its local
  world's box) and is released when a scan touches one.  Moves it cannot watch that way
  (escapes, probes) are re-checked every :data:`CHECK_PERIOD` s.  Wheeled explorers keep
  off bog outside a bog local world.
* **Stuck.**  A robot that re-tries and finds its map, pose and avoided spots unchanged
  since its last decision (a stalled drive) re-issues that decision and stops polling: it
  is woken again by mail, a body event or its next report boundary.
* **Blocked.**  When the world stops the robot (another robot or an obstacle it had not
  mapped), the spot ahead is avoided for :data:`AVOID_S` s and it replans after a short,
  name-dependent pause (so two robots facing each other do not retry in lock-step).
  Stopped again before moving at all, after its escapes, on a first step its footprint
  only cleared for itself, it keeps that step out of its plans from there (see
  ``_refused_step``: a robot wedged in a pocket as narrow as itself replanned it forever).
* **Dead sensor.**  A release whose scans returned no cell at all (a working line
  scanner always sees at least its own cell) means the laser is dead: the explorer halts
  and holds, still reporting; its achievement then falls to ≈ 0 (PF, eq 13).
* **Patches.**  Each release with news sends one :class:`~protocol.bodies.Patch` (own
  observations since the last one) to the manager and the planner; an unacknowledged patch
  is resent to both after :data:`RESEND_PERIODS` · T_m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from agents.brains.achievement import ExplorerTally
from agents.brains.common import (
    BoolArray,
    Inflater,
    bog_mask,
    cell_of,
    clearance_cells,
    decode_cells,
    encode_cells,
    follow,
    inflate,
    next_boundary,
    patch_body,
    seed_unknown,
    thin,
    to_metres,
)
from agents.brains.planner import MIN_UNEXPLORED_FRACTION
from agents.coordination.team import RobotConfig
from agents.exploration import (
    CellState,
    CoverageDone,
    CoverageStep,
    GridPath,
    GridPlanner,
    LocalWorlds,
    NoPath,
    OccupancyMap,
    first_blocked_step,
    next_goal,
)
from agents.exploration.grid import Cell
from agents.exploration.occupancy import (
    GRID_OCCUPIED,
    GRID_UNKNOWN,
    connected_to,
    reaches_more_than,
)
from protocol.bodies import AreaAssign, ExplorerState, GroupTask, Patch, PatchAck, TeamBody
from protocol.brain import Record, StepInput, StepOutput
from protocol.messages import Halt, RobotObs, Watch, WorldCommand

Mode = Literal["idle", "route", "cover", "done", "blind"]

CHECK_PERIOD = 2.0
"""Sim seconds between the explorer's re-checks while it moves without a watch."""
AVOID_S = 60.0
"""Sim seconds a spot where the robot was stopped stays out of its plans."""
OTHER_RADIUS_M = 0.3
"""Radius assumed for whatever stopped the robot (metres)."""
ESCAPE_M = 0.12
"""Metres an explorer backs off from obstacles its footprint is too close to."""
MAX_ESCAPES = 2
"""Escape moves in a row before it plans from where it stands regardless."""
STUCK_M = 0.02
"""A stop after less than this many metres counts as no progress."""
STUCK_AFTER = 2
"""Stops without progress in a row before the explorer probes around (see _probe)."""
PROBE_M = 0.15
"""Length of a probing move, metres."""
PROBE_PAUSE_S = 0.5
"""Sim seconds between probing moves (and after any stop that was not on a planned path)."""
HEMMED_GIVE_UP_S = 2 * AVOID_S
"""Sim seconds an explorer goes on forgetting the spots it avoids to reach what is left of
its local world, mapping nothing, before it takes that rest as out of reach (see
_hemmed_in)."""
_FAN = tuple(math.radians(d) for d in (0, 45, -45, 90, -90, 135, -135, 22.5, -22.5, 67.5,
                                       -67.5, 112.5, -112.5, 157.5, -157.5, 180))
"""Escape moves in a row before it plans from where it stands regardless."""
RESEND_PERIODS = 2.0
"""An unacknowledged patch is resent after this many T_m."""

_MOVES: dict[Mode, frozenset[Mode]] = {
    "idle": frozenset({"idle", "route", "cover"}),
    "route": frozenset({"idle", "route", "cover", "blind"}),
    "cover": frozenset({"idle", "route", "cover", "done", "blind"}),
    "done": frozenset({"idle", "route", "cover", "done"}),
    "blind": frozenset({"idle", "blind"}),
}


class IllegalTransition(RuntimeError):
    """The explorer was asked to move between modes its table does not allow."""


@dataclass(slots=True)
class _Avoid:
    cells: BoolArray
    until: float


@dataclass(slots=True)
class _Sent:
    body: Patch
    at: float


@dataclass(slots=True)
class ExplorerBrain:
    """The explorer task of worker ``name`` (a sub-brain driven by :class:`WorkerBrain`,
    or on its own through :meth:`step`)."""

    name: str
    robot: RobotConfig
    task: GroupTask
    manager: str
    planner: str
    pause_s: float = 1.0  # pause after being stopped (plus a name-dependent share)
    # Patch numbering continues a dropped predecessor's (see WorkerBrain): the manager and
    # planners merge a (robot, seq) only once, so a restarted count would see new cells
    # acknowledged as duplicates and dropped.  ``carried``: its unacknowledged patches.
    first_patch_seq: int = 0
    carried: dict[int, Patch] = field(default_factory=dict)
    mode: Mode = "idle"
    local_world: int = -1
    map: OccupancyMap = field(init=False)
    tally: ExplorerTally = field(default_factory=ExplorerTally)
    _worlds: LocalWorlds | None = None
    _epoch: int = -1
    _route: tuple[tuple[float, float], ...] = ()
    _start_route: bool = False
    _path: GridPath | None = None
    _goal: Cell | None = None
    _moving: bool = False
    _last: float | None = None
    _pose: tuple[float, float] = (0.0, 0.0)
    _bog: BoolArray = field(init=False)
    _offsets: tuple[Cell, ...] = field(init=False)
    _avoid: list[_Avoid] = field(default_factory=list)
    # First steps the world refused (a stop before any progress) through cells the robot's
    # own footprint had cleared from its plans (see _refused_step): cell → until (sim s).
    _refused: dict[Cell, float] = field(default_factory=dict)
    _resume_at: float = -1.0
    _hemmed: tuple[float, int] | None = None  # (since, fewest unknown cells): _hemmed_in
    _blind_scans: int = 0
    _escapes: int = 0
    _stuck: int = 0
    _dt: float = 0.0
    _bogged: bool = False
    _heading: float = 0.0  # radians (atan2(d_row, d_col)) it was heading when stopped
    _unacked: dict[int, _Sent] = field(default_factory=dict)
    _last_patch_seq: int = 0
    _next_report: float = -1.0
    _state_dirty: bool = True
    _seeds: int = 0
    _states_at: tuple[int, np.ndarray] | None = None  # (map revision, its states)
    _inflater: Inflater = field(init=False)  # the whole map's grown obstacles, kept current
    _decided: tuple[object, CoverageStep | GridPath | NoPath] | None = None  # see _cover
    _unchanged: bool = False  # the last _cover found nothing changed since its decision

    def _states(self) -> np.ndarray:
        """The map's cell states (cached per map revision; read-only by convention)."""
        rev = self.map.revision
        if self._states_at is None or self._states_at[0] != rev:
            self._states_at = (rev, self.map.states())
        return self._states_at[1]

    def __post_init__(self) -> None:
        shape = (self.task.rows, self.task.cols)
        self.map = OccupancyMap(shape, self.task.cell_size, source=self.name)
        self._bog = bog_mask(self.task)
        self._offsets = clearance_cells(self.robot.capabilities.act.base_size or 0.2,
                                        self.task.cell_size)
        self._inflater = Inflater(self._offsets)
        self._pose = (self.task.start_x, self.task.start_y)
        self._last_patch_seq = self.first_patch_seq
        for seq, body in self.carried.items():  # re-sent at the first step
            self._unacked[seq] = _Sent(body, -math.inf)
        self.carried = {}

    # -- the public face --------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return (self.task.rows, self.task.cols)

    @property
    def has_work(self) -> bool:
        return self.mode in ("route", "cover", "blind")

    def set_manager(self, manager: str) -> None:
        """Another manager took over: resend every patch not yet acknowledged, now (the
        old manager may have died holding them unacknowledged)."""
        if manager != self.manager:
            self.manager = manager
            for sent in self._unacked.values():
                sent.at = -math.inf

    def set_planner(self, planner: str) -> None:
        """A new supervising planner: tell it where we are at the next release."""
        if planner != self.planner:
            self.planner = planner
            self._epoch = -1  # area-assignment epochs count per planner
            self._state_dirty = True

    def stop(self) -> tuple[WorldCommand, ...]:
        """The task is taken away: halt the body."""
        self._moving = False
        return (Halt(),)

    def close_interval(self) -> ExplorerTally:
        """The counters of the interval just ended (and start a new one)."""
        out, self.tally = self.tally, ExplorerTally()
        return out

    def available_m2(self) -> float:
        """Unknown area (m²) of the current local world the explorer could still drive to
        and see: unknown cells outside its grown obstacles, connected to where it stands
        (the cells its coverage can target; slits its footprint never enters drop out)."""
        window = self._available_window()
        if window is None:
            return 0.0
        passable, seed, target = window
        return float(np.count_nonzero(connected_to(passable, seed) & target)) \
            * self.task.cell_size**2

    def _available_over(self, limit_m2: float) -> bool:
        """``available_m2() > limit_m2``, with a fill that stops once it has found enough
        (the explorer asks only this, at each coverage decision; the whole fill was a fiftieth
        of a Table 1 run)."""
        window = self._available_window()
        if window is None:
            return 0.0 > limit_m2
        # The most cells whose area is still <= limit_m2, in the float product
        # available_m2 forms (monotone in the count).
        a = self.task.cell_size**2
        most = max(int(limit_m2 / a), -1) if limit_m2 >= 0 else -1
        while float(most + 1) * a <= limit_m2:
            most += 1
        while most >= 0 and float(most) * a > limit_m2:
            most -= 1
        return reaches_more_than(*window, most)

    def _available_window(self) -> tuple[BoolArray, BoolArray, BoolArray] | None:
        """``(passable, seed, target)`` of :meth:`available_m2` on the local world and a
        margin around it: cells outside grown obstacles, the robot's spot, the world's
        unknown cells."""
        if self._worlds is None or self.local_world < 0:
            return None
        tile = self._worlds.worlds[self.local_world]
        m = self._worlds.side_cells
        r0, c0 = max(tile.row0 - m, 0), max(tile.col0 - m, 0)
        r1, c1 = min(tile.row1 + m, self.shape[0]), min(tile.col1 + m, self.shape[1])
        states = self._states()[r0:r1, c0:c1]
        passable = ~inflate(states == GRID_OCCUPIED, self._offsets)
        here = cell_of(*self._pose, self.task.cell_size, self.shape)
        seed = np.zeros(states.shape, dtype=np.bool_)
        hr, hc = min(max(here[0] - r0, 0), r1 - r0 - 1), min(max(here[1] - c0, 0), c1 - c0 - 1)
        seed[max(hr - 3, 0):hr + 4, max(hc - 3, 0):hc + 4] = True
        passable |= seed
        target = np.zeros(states.shape, dtype=np.bool_)
        inside = (slice(tile.row0 - r0, tile.row1 - r0), slice(tile.col0 - c0, tile.col1 - c0))
        target[inside] = states[inside] == GRID_UNKNOWN
        return passable, seed, target

    def step(self, inp: StepInput) -> StepOutput:
        now = inp.now
        self._unchanged = False  # set by this step's _cover, read by its _wake
        self._account(now, inp.obs)
        mails: list[tuple[str, TeamBody]] = []
        commands: list[WorldCommand] = []
        records: list[Record] = []
        if inp.obs is not None:
            self._observe(inp.obs, commands, records)
        for sender, body in inp.mails:
            if isinstance(body, PatchAck):
                if self._unacked.pop(body.seq, None) is not None:
                    self.tally.acked += 1
            elif isinstance(body, AreaAssign) and sender == self.planner:
                self._on_area(body)
        self._act(now, inp.obs, commands)
        self._patches(now, mails)
        due = now >= self._next_report - 1e-9
        if due:
            self._next_report = next_boundary(now, self.task.period_s)
        if (due or self._state_dirty) and self.planner:
            x, y = self._pose
            mails.append((self.planner, ExplorerState(
                local_world=self.local_world, done=self.mode == "done", x=x, y=y,
                periodic=not self._state_dirty, sent_at=now,
                side_cells=self._worlds.side_cells if self._worlds is not None else 0)))
            self._state_dirty = False
        watch = self._watch()
        return StepOutput(mails=tuple(mails), commands=tuple(commands),
                          wake_at=self._wake(now, watch is not None), records=tuple(records),
                          watch=watch)

    # -- time and sensing -------------------------------------------------------------------

    def _set_mode(self, mode: Mode) -> None:
        if mode not in _MOVES[self.mode]:
            raise IllegalTransition(f"{self.name}: explorer cannot go from {self.mode} to {mode}")
        if mode != self.mode:
            self._state_dirty = True
        self.mode = mode

    def _account(self, now: float, obs: RobotObs | None) -> None:
        """Time since the last release, by what the explorer was doing (set then).  A
        wheeled explorer's time on bog is not judged (terrain it is not rated for is rule
        5's business, not a fault of the robot), except for a dead laser."""
        self._bogged = obs is not None and self._wheeled_on_bog(obs)
        if self._last is not None:
            dt = max(now - self._last, 0.0)
            self._dt = dt
            if self.mode == "blind":
                self.tally.t_blind += dt
            if not self._bogged:
                if self.has_work:
                    self.tally.t_work += dt
                if self._moving:
                    self.tally.t_cmd += dt
        self._last = now

    def _wheeled_on_bog(self, obs: RobotObs) -> bool:
        if self.robot.drive == "tracked" or not self._bog.any():
            return False
        cs = self.task.cell_size
        (x0, y0), (x1, y1) = self._pose, (obs.x, obs.y)
        return any(bool(self._bog[cell_of(x, y, cs, self.shape)])
                   for x, y in ((x0, y0), ((x0 + x1) / 2, (y0 + y1) / 2), (x1, y1)))

    def _observe(self, obs: RobotObs, commands: list[WorldCommand],
                 records: list[Record]) -> None:
        self._pose = (obs.x, obs.y)
        self._moving = obs.moving
        if not self._bogged:
            self.tally.distance_m += obs.distance
        free = decode_cells(obs.free_cells)
        hit = decode_cells(obs.hit_cells)
        if free.size or hit.size:
            self._blind_scans = 0
            unknown = self.map.unknown_mask().reshape(-1)  # free, hit: disjoint (RobotObs)
            before = int(np.count_nonzero(unknown[free])) + int(np.count_nonzero(unknown[hit]))
            cols = self.task.cols
            self.map.update_scan(free // cols, free % cols, hit // cols, hit % cols)
            if not self._bogged:
                self.tally.area_m2 += before * self.task.cell_size**2
        elif obs.scans:
            self._blind_scans += obs.scans
            if self.mode in ("route", "cover"):
                self.tally.t_blind += self._dt
        if obs.blocked and self.mode in ("route", "cover"):
            self._stuck = self._stuck + 1 if obs.distance < STUCK_M else 1
            pause = PROBE_PAUSE_S
            if self._path is not None:
                if self._stuck >= STUCK_AFTER and self._escapes >= MAX_ESCAPES:
                    self._refused_step()  # stopped again where escapes did not help
                self._avoid_ahead()
                pause = self.pause_s + self._stagger()
            self._resume_at = self._last_or(0.0) + pause
            self._path = None
        elif obs.distance >= STUCK_M:
            self._stuck = 0
            self._refused.clear()  # refused from where it stood: it stands elsewhere now
        if self._blind_scans >= 2 and self.mode in ("route", "cover"):
            self._set_mode("blind")
            commands.append(Halt())
            self._moving = False
            self._path = None
            records.append(Record("sensor_silent", self.name, cause="no scan returns",
                                  detail=f"local world {self.local_world}"))

    def _last_or(self, default: float) -> float:
        return self._last if self._last is not None else default

    def _stagger(self) -> float:
        return (sum(map(ord, self.name)) % 7) * 0.25

    def _refused_step(self) -> None:
        """The world stopped the robot before it moved at all, on a path whose first step
        goes through a cell its footprint is too close to an obstacle for (in its plans
        only because the robot's own footprint is never blocked; see
        _blocked_for_planning): keep that cell out of its plans from here for
        :data:`AVOID_S` s.  Without this, a robot wedged in a pocket as narrow as itself
        (every cell around it grown, probes impossible) planned the same refused first step
        again each time its avoided spot was forgotten, for good (chaos, seed 16: the only
        tracked explorer, judged partially failed, and the run stalled)."""
        path = self._path
        if path is None:
            return
        here = cell_of(*self._pose, self.task.cell_size, self.shape)
        first = next((c for c in path.cells if c != here), None)
        if first is None:
            return
        grown = self._inflater(self._states() == GRID_OCCUPIED)
        if grown[first]:
            self._refused[first] = self._last_or(0.0) + AVOID_S

    def _avoid_ahead(self) -> None:
        """Keep out of the spot just ahead of where the robot was stopped, for a while: what
        stopped it (another robot, or an obstacle it has not mapped) is taken to be a body
        of radius :data:`OTHER_RADIUS_M` touching it in the direction it was heading."""
        path = self._path
        if path is None:
            return
        cs = self.task.cell_size
        here = cell_of(*self._pose, cs, self.shape)
        ahead = path.cells[-1]
        for c in path.cells:
            if c != here and math.hypot(c[0] - here[0], c[1] - here[1]) * cs >= 0.15:
                ahead = c
                break
        dr, dc = ahead[0] - here[0], ahead[1] - here[1]
        norm = math.hypot(dr, dc)
        if norm == 0:
            return
        self._heading = math.atan2(dr, dc)
        mine = self.robot.capabilities.act.base_size or 0.2
        reach = (mine + OTHER_RADIUS_M) / cs
        centre = (here[0] + dr / norm * reach, here[1] + dc / norm * reach)
        rr, cc = np.ogrid[: self.shape[0], : self.shape[1]]
        mask = (rr - centre[0]) ** 2 + (cc - centre[1]) ** 2 <= reach**2
        self._avoid.append(_Avoid(np.asarray(mask, dtype=np.bool_),
                                  self._last_or(0.0) + AVOID_S))

    # -- assignments and motion -------------------------------------------------------------

    def _on_area(self, body: AreaAssign) -> None:
        if body.epoch < self._epoch:
            return
        self._epoch = body.epoch
        if body.side_cells and (self._worlds is None
                                or self._worlds.side_cells != body.side_cells):
            self._worlds = LocalWorlds.with_side(self.shape, self.task.cell_size,
                                                 body.side_cells)
        if body.cells:
            self._seeds += 1
            seed_unknown(self.map, decode_cells(body.cells),
                         np.frombuffer(body.states, dtype=np.int8), "planner", self._seeds)
        if body.local_world < 0 or self._worlds is None:
            if self.mode != "blind":
                self._set_mode("idle")
            self.local_world = -1
            self._state_dirty = True
            return
        if self.mode == "blind":
            self.local_world = body.local_world
            self._state_dirty = True
            return
        self.local_world = body.local_world
        self._hemmed = None
        self._route = tuple((p.x, p.y) for p in body.route)
        self._path = None
        self._goal = None
        self._start_route = bool(self._route)
        self._set_mode("route" if self._route else "cover")
        self._state_dirty = True

    def _in_world(self) -> bool:
        if self._worlds is None or self.local_world < 0:
            return False
        here = cell_of(*self._pose, self.task.cell_size, self.shape)
        return self._worlds.worlds[self.local_world].contains(here)

    def _act(self, now: float, obs: RobotObs | None, commands: list[WorldCommand]) -> None:
        if self.mode in ("idle", "done"):
            if self._moving:
                commands.append(Halt())
                self._moving = False
            return
        if self.mode == "route":
            if self._start_route:
                self._start_route = False
                commands.append(follow(self._route))
                self._moving = True
                return
            ended = obs is not None and (obs.path_done or obs.blocked or not obs.moving)
            if ended or self._in_world():
                self._set_mode("cover")
            else:
                return
        if self.mode != "cover":
            return
        if now < self._resume_at - 1e-6:
            return
        self._cover(now, commands)

    def _blocked_for_planning(self, states: np.ndarray) -> BoolArray:
        occupied = states == GRID_OCCUPIED
        extra: BoolArray = self._inflater(occupied) & ~occupied
        for a in self._avoid:  # the expired ones were dropped by _cover
            extra |= a.cells
        if self.robot.drive != "tracked" and self._worlds is not None:
            tile = self._worlds.worlds[self.local_world]
            if not self._bog[tile.row0:tile.row1, tile.col0:tile.col1].any():
                extra |= self._bog
        # The robot stands here: never block its own footprint (but the first steps the
        # world refused from here, see _refused_step).
        rows, cols = self.shape
        here = cell_of(*self._pose, self.task.cell_size, (rows, cols))
        for dr, dc in self._offsets:
            r, c = here[0] + dr, here[1] + dc
            if 0 <= r < rows and 0 <= c < cols:
                extra[r, c] = False
        for cell in self._refused:
            extra[cell] = True
        return extra

    def _escape(self, states: np.ndarray) -> tuple[float, float] | None:
        """A point :data:`ESCAPE_M` away from the known obstacles (and the grid border) that
        the robot's footprint is too close to, or None if it is clear of all of them."""
        cs = self.task.cell_size
        x, y = self._pose
        mine = (self.robot.capabilities.act.base_size or 0.2) + 0.05
        here = cell_of(x, y, cs, self.shape)
        k = math.ceil(mine / cs) + 1
        r0, r1 = max(here[0] - k, 0), min(here[0] + k + 1, self.shape[0])
        c0, c1 = max(here[1] - k, 0), min(here[1] + k + 1, self.shape[1])
        rr, cc = np.nonzero(states[r0:r1, c0:c1] == GRID_OCCUPIED)
        px = np.clip(x, (cc + c0) * cs, (cc + c0 + 1) * cs)
        py = np.clip(y, (rr + r0) * cs, (rr + r0 + 1) * cs)
        w, h = self.shape[1] * cs, self.shape[0] * cs
        px = np.concatenate([px, [0.0, w, x, x]])
        py = np.concatenate([py, [y, y, 0.0, h]])
        dx, dy = x - px, y - py
        d = np.hypot(dx, dy)
        near = (d < mine) & (d > 1e-9)
        if not near.any():
            return None
        vx = float(np.sum(dx[near] / d[near] ** 2))
        vy = float(np.sum(dy[near] / d[near] ** 2))
        n = math.hypot(vx, vy)
        if n < 1e-9:
            return None
        tx = min(max(x + vx / n * ESCAPE_M, 0.5 * cs), w - 0.5 * cs)
        ty = min(max(y + vy / n * ESCAPE_M, 0.5 * cs), h - 0.5 * cs)
        return (tx, ty)

    def _probe(self, states: np.ndarray) -> tuple[float, float] | None:
        """After repeated stops without progress (wedged between other robots, which it
        cannot see), a short move in the next direction of a fan that starts opposite to
        where it was heading: one of them leads away from everything touching it."""
        cs = self.task.cell_size
        x, y = self._pose
        occupied = inflate(states == GRID_OCCUPIED, self._offsets)
        here = cell_of(x, y, cs, self.shape)
        n = len(_FAN)
        for k in range(n):
            turn = _FAN[(self._stuck - STUCK_AFTER + k) % n]
            a = self._heading + math.pi + turn
            tx, ty = x + math.cos(a) * PROBE_M, y + math.sin(a) * PROBE_M
            cell = cell_of(tx, ty, cs, self.shape)
            inside = cs / 2 <= tx <= self.shape[1] * cs - cs / 2 and (
                cs / 2 <= ty <= self.shape[0] * cs - cs / 2)
            if inside and cell != here and not occupied[cell]:
                return (tx, ty)
        return None

    def _cover(self, now: float, commands: list[WorldCommand]) -> None:
        assert self._worlds is not None
        states = self._states()
        if self._stuck >= STUCK_AFTER and not self._moving:
            target = self._probe(states)
            if target is not None:
                self._path = None
                self._goal = None
                commands.append(follow([target]))
                self._moving = True
                return
        if self._escapes < MAX_ESCAPES and not self._moving:
            target = self._escape(states)
            if target is not None:
                self._escapes += 1
                self._path = None
                self._goal = None
                commands.append(follow([target]))
                self._moving = True
                return
        here = cell_of(*self._pose, self.task.cell_size, self.shape)
        self._avoid = [a for a in self._avoid if a.until > now]
        self._refused = {c: t for c, t in self._refused.items() if t > now}
        extra_at: list[BoolArray] = []

        def extra() -> BoolArray:
            if not extra_at:
                extra_at.append(self._blocked_for_planning(states))
            return extra_at[0]

        if self._path is not None and self._moving:
            still_wanted = self._goal is None or states[self._goal] == CellState.UNKNOWN
            blocked = (states == GRID_OCCUPIED) | extra()
            rest = _remaining(self._path, here)
            if still_wanted and first_blocked_step(blocked, self._path, rest) < 0:
                return  # keep going
        # The decision below is a function of the map, the pose, the local world (and its
        # tiling) and the spots avoided: when none changed (a stalled drive re-trying, say),
        # it is the same, so it is reused rather than recomputed, and the explorer stops
        # polling until something happens (see _wake).
        near = self._near_world(here)
        key = (self.map.revision, here, self.local_world, self._worlds.side_cells,
               tuple(a.until for a in self._avoid), tuple(sorted(self._refused)), near)
        self._unchanged = self._decided is not None and self._decided[0] == key
        if not near:
            travel: GridPath | NoPath | None
            if self._unchanged and self._decided is not None:
                decided = self._decided[1]
                assert isinstance(decided, GridPath | NoPath)
                travel = decided
            else:
                travel = self._travel_plan(states, extra(), here)
                if travel is None:
                    return
                self._decided = (key, travel)
            self._travel(travel, commands)
            return
        step: CoverageStep
        if self._unchanged and self._decided is not None:
            got = self._decided[1]
            assert not isinstance(got, GridPath | NoPath)
            step = got
        else:
            tile_m2 = self._worlds.worlds[self.local_world].area_m2(self.task.cell_size)
            if not self._available_over(MIN_UNEXPLORED_FRACTION * tile_m2):
                step = CoverageDone(world=self.local_world, unreachable=0)
            else:
                step = next_goal(states, self._worlds, self.local_world, here,
                                 extra_blocked=extra())
                if isinstance(step, CoverageDone) and self._avoid:
                    unknown = int(np.count_nonzero(states == CellState.UNKNOWN))
                    if not self._hemmed_in(now, unknown):
                        return  # (else it gave up: the CoverageDone stands)
            self._decided = (key, step)
        if isinstance(step, CoverageDone):
            self._finish(commands)
            return
        self._escapes = 0
        self._path = step.path
        self._goal = step.cell
        pts = thin(step.path.cells)
        if not pts:
            return
        commands.append(follow(to_metres(pts, self.task.cell_size)))
        self._moving = True

    def _hemmed_in(self, now: float, unknown: int | None = None) -> bool:
        """No way on but through spots it avoids: the robots there may move, so forget the
        oldest spot and try again shortly (nothing is declared done while spots remain).

        A robot that never moves (one the manager left without a task, parked where it
        stood) makes that a loop: d6 drove 0.15 m into such a robot and back every 2.5 s
        for 240 sim s, the only explorer left, for the same goal cell, until its planner
        declared a stall (chaos seed 38 run 1).  So, given ``unknown`` (the unknown cells
        of its map now), once it has gone round so for :data:`HEMMED_GIVE_UP_S` with no
        fewer unknown cells than ever before in the spell (its scans may turn a cell or two
        back and forth as it sways), it gives up: True, the rest of the local world is out
        of its reach, and it reports the world done."""
        if unknown is not None:
            if self._hemmed is None or unknown < self._hemmed[1]:
                self._hemmed = (now, unknown)  # (a first spell, or it mapped something)
            elif now - self._hemmed[0] >= HEMMED_GIVE_UP_S - 1e-9:
                self._hemmed = None
                return True
        self._avoid.pop(0)
        self._resume_at = now + PROBE_PAUSE_S
        return False

    def _near_world(self, cell: Cell) -> bool:
        """Within half a local-world side of its local world (where coverage plans)."""
        assert self._worlds is not None
        t = self._worlds.worlds[self.local_world]
        m = self._worlds.side_cells // 2
        return t.row0 - m <= cell[0] < t.row1 + m and t.col0 - m <= cell[1] < t.col1 + m

    def _travel_plan(self, states: np.ndarray, extra: BoolArray,
                     here: Cell) -> GridPath | NoPath | None:
        """Far from its local world (the route ended short): A* on its own map into it
        (``None``: hemmed in by avoided spots, try again shortly)."""
        assert self._worlds is not None
        tile = self._worlds.worlds[self.local_world]
        blocked = (states == GRID_OCCUPIED) | extra
        blocked[here] = False
        centre = (int(tile.centre[0]), int(tile.centre[1]))
        res = GridPlanner(blocked).plan_to_region(here, tile.bounds, centre)
        if isinstance(res, NoPath) and self._avoid:
            self._hemmed_in(self._last_or(0.0))
            return None
        return res

    def _travel(self, res: GridPath | NoPath, commands: list[WorldCommand]) -> None:
        if isinstance(res, NoPath):
            self._finish(commands)  # its local world cannot be reached
            return
        self._path = res
        self._goal = None
        pts = thin(res.cells)
        if pts:
            commands.append(follow(to_metres(pts, self.task.cell_size)))
            self._moving = True

    def _finish(self, commands: list[WorldCommand]) -> None:
        self._path = None
        self._goal = None
        if self._moving:
            commands.append(Halt())
            self._moving = False
        self._set_mode("done")

    # -- patches ----------------------------------------------------------------------------

    def _patches(self, now: float, mails: list[tuple[str, TeamBody]]) -> None:
        resend_after = RESEND_PERIODS * self.task.period_s
        for seq in sorted(self._unacked):
            sent = self._unacked[seq]
            if now - sent.at >= resend_after - 1e-9:
                sent.at = now
                self._send(sent.body, mails)
        patch = self.map.take_patch()
        self._last_patch_seq = self.first_patch_seq + patch.seq
        if patch.is_empty:
            return
        body = patch_body(patch, self._states()).model_copy(
            update={"seq": self._last_patch_seq})
        self._unacked[body.seq] = _Sent(body, now)
        self._send(body, mails)

    @property
    def last_patch_seq(self) -> int:
        """The seq of this explorer's last patch (a successor numbers after it)."""
        return self._last_patch_seq

    def claim_patch_seq(self) -> int:
        """A seq for a patch someone else sends for this robot (a resync): numbering goes
        on after it, so the robot's seqs stay unique."""
        self.first_patch_seq += 1
        self._last_patch_seq += 1
        return self._last_patch_seq

    def unacked_patches(self) -> dict[int, Patch]:
        """Patches sent and not yet acknowledged by the manager, by seq."""
        return {seq: sent.body for seq, sent in self._unacked.items()}

    def _send(self, body: Patch, mails: list[tuple[str, TeamBody]]) -> None:
        self.tally.sent += 1
        mails.append((self.manager, body))
        if self.planner and self.planner != self.manager:
            mails.append((self.planner, body))

    def _wake(self, now: float, watched: bool) -> float | None:
        wake = self._next_report
        if self.mode in ("route", "cover"):
            if now < self._resume_at - 1e-6:
                wake = min(wake, self._resume_at)
            elif watched:
                pass  # the world releases us when it matters
            elif self._unchanged and not self._moving:
                pass  # re-tried, nothing changed (a stalled drive): wait for news or the report
            elif self.mode == "cover" or self._moving:  # re-check; still: try again soon
                wake = min(wake, now + CHECK_PERIOD)
        return wake if wake > now + 1e-6 else None

    def _watch(self) -> Watch | None:
        """What would make the explorer change its mind while it moves (see the module
        docstring): the world wakes it when a scan touches any of it."""
        if not self._moving or self.mode not in ("route", "cover"):
            return None
        cs = self.task.cell_size
        if self.mode == "route":
            if self._worlds is None or self.local_world < 0:
                return None
            t = self._worlds.worlds[self.local_world]
            return Watch(box=(t.col0 * cs, t.row0 * cs, t.col1 * cs, t.row1 * cs))
        if self._path is None:
            return None  # an escape or a probe: polled
        rows, cols = self.shape
        here = cell_of(*self._pose, cs, self.shape)
        rest = np.asarray(self._path.cells[_remaining(self._path, here):], dtype=np.int64)
        off = np.asarray(self._offsets, dtype=np.int64).reshape(-1, 2)
        if rest.size == 0:
            return None
        # A path cell p is blocked once a cell p + o (o a footprint offset, as in
        # inflate()) is occupied: those cells, for every cell of the rest of the path, are
        # what to watch for hits.
        rr = (rest[:, None, 0] + off[None, :, 0]).reshape(-1)
        cc = (rest[:, None, 1] + off[None, :, 1]).reshape(-1)
        ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        hit = encode_cells(np.unique(rr[ok] * cols + cc[ok]))
        goal = self._goal
        seen = b"" if goal is None else encode_cells([goal[0] * cols + goal[1]])
        return Watch(seen=seen, hit=hit)


def _remaining(path: GridPath, here: Cell) -> int:
    """Index of the path cell nearest to the robot (where the rest of the path starts)."""
    best, k = math.inf, 0
    for i, c in enumerate(path.cells):
        d = (c[0] - here[0]) ** 2 + (c[1] - here[1]) ** 2
        if d < best:
            best, k = d, i
    return k
