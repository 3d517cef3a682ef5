"""The planner's brain (paper §5): hold the map of the area, cut it into local worlds,
assign them to explorers and guide each one there with two-tier A*.

Decisions:

* **Tiling** is fixed when the planner takes the task, from its explorers' capabilities
  (memory and laser range, :meth:`LocalWorlds.from_capabilities`; all explorer-capable
  workers of the team if it has no explorers yet), so local-world ids never change.
* **Open local worlds.**  A local world is open while its reachable unknown area (on the
  planner's merged map) exceeds :data:`MIN_UNEXPLORED_FRACTION` of it and no explorer has
  reported it done (an explorer says done when no unknown cell is reachable for its
  footprint, which the planner's cell-level test cannot see).  ``finished`` = none open.
* **Stalled** (the paper's other end of a run: explorers "become idle when no suitable
  unexplored areas remain", §6).  Open worlds remain, but each is held by an explorer
  that has not moved :data:`STALL_MOVE_M` (or not been heard from) for
  :data:`STALL_PERIODS` · T_m or is suitable for no idle explorer (each was told "none"),
  every other explorer is idle, and the planner's map has not grown for as long: nobody
  is exploring and nothing is left to give out.  Without TR
  feedback this is how a run with a failed explorer ends (it keeps its local world); with
  it the failure is detected and the world reallocated well within that time.
* **Who asks.**  The planner plans only for explorers it has heard from (a planner that
  takes over learns first which local worlds its explorers hold).  An explorer asks for
  work with ``ExplorerState(done=True)`` or ``ExplorerState(local_world=-1)``; it is
  answered at once (``AreaAssign``, −1 if nothing
  suitable is free).  Explorers told −1 are reconsidered every T_m and whenever the
  explorer set changes.
* **Explored under its feet.**  An explorer still on a local world that the merged map
  shows explored (other explorers saw the rest) after a whole T_m gets another one.
* **Bog** local worlds (more than :data:`BOG_FRACTION` bog) go to tracked explorers.  A
  wheeled explorer left with only bog worlds is told −1 and reported idle, so the manager
  can bring a tracked robot in (rule 5); after :data:`BOG_WAIT_PERIODS` · T_m it is sent
  into the bog after all.
* **Policies** (``GroupTask.policy``): ``"paper"`` — :func:`assign_local_worlds`
  (utility − cost, uf_j from TS (eq 6) with task-score feedback, ECT (eq 16) when local
  worlds run short); ``"frontier-nearest"`` — every idle explorer takes the open local
  world nearest to it, whether or not another explorer has it (no coordination);
  ``"frontier-coordinated"`` — Burgard et al. (2005): explorers in name order take the
  world maximising ``U − cost``, and every assigned target lowers the utility of the open
  worlds around it by ``P(d) = max(0, 1 − d / (1.5·side))``.
* **Routes** are two-tier A* paths on the planner's map, obstacles grown by the explorer's
  footprint, unknown cells free, to the world's cell nearest its centre that is not
  blocked; an empty route if none is found (the explorer then plans by itself).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agents.brains.achievement import PlannerTally
from agents.brains.common import (
    BoolArray,
    bog_mask,
    cell_of,
    clearance_cells,
    decode_areas,
    encode_areas,
    encode_cells,
    inflate,
    map_patch,
    next_boundary,
    route_points,
    thin,
    to_metres,
)
from agents.coordination.monitoring import exploration_rate
from agents.coordination.team import RobotConfig, TeamConfig
from agents.exploration import (
    NO_WORLD,
    AssignmentConfig,
    LocalWorlds,
    NoPath,
    OccupancyMap,
    TwoTierPlanner,
    WorkerCapabilities,
    assign_local_worlds,
)
from agents.exploration import ExplorerState as Candidate
from agents.exploration.grid import Cell
from agents.exploration.occupancy import GRID_FREE, GRID_OCCUPIED, GRID_UNKNOWN
from protocol.bodies import (
    AreaAssign,
    ExplorerState,
    GroupTask,
    Patch,
    Progress,
    TaskScores,
    TeamBody,
)
from protocol.brain import Record, StepInput, StepOutput
from protocol.messages import WorldTile

MIN_UNEXPLORED_FRACTION = 0.02
"""A local world with less reachable unknown area than this share of it counts as explored."""
SILENT_PERIODS = 2.0
"""T_m without an ExplorerState after which the planner stops planning for an explorer."""
BOG_WAIT_PERIODS = 2.0
"""T_m a wheeled explorer waits with only bog worlds left before it is sent into bog."""
BOG_FRACTION = 0.1
"""A local world needs a bog-rated (tracked) drive when more than this share of it is bog;
with less, wheeled explorers go round the bog."""
STALL_PERIODS = 3.0
"""T_m of no progress (see the module docstring) after which exploration has stalled."""
STALL_MOVE_M = 0.5
"""Metres an explorer must move (by its reported positions) to count as making progress."""
COST_WEIGHT = 1.0
"""m² of unexplored area one metre of travel is worth (utility − cost)."""


@dataclass(slots=True)
class _Explorer:
    cell: Cell
    world: int = -1  # assigned local world (−1: none)
    asking: bool = False  # wants a local world
    told_none: bool = False  # was answered −1 and waits
    bog_tried: bool = False  # the −1 came after its bog wait: not even a bog world was left
    answered: bool = True  # acknowledged the last AreaAssign
    heard: bool = False  # has reported to this planner (where it is, what it holds)
    idle_since: float = 0.0  # sim seconds: when it last lost (or never had) a local world
    assigned_at: float = 0.0  # sim seconds: when it got its current local world
    last_heard: float = 0.0  # sim seconds: its last ExplorerState
    anchor: tuple[float, float] | None = None  # where it was when it last moved STALL_MOVE_M
    moved_at: float = 0.0  # sim seconds: when it did
    # Local worlds this planner gave it: a "done" for any other names a world of another
    # planner's tiling (the one that gave it its current world), not one of ours.
    given: set[int] = field(default_factory=set)


@dataclass(slots=True)
class PlannerBrain:
    """The planner task of worker ``name``."""

    name: str
    team: TeamConfig
    task: GroupTask
    manager: str
    explorers: tuple[str, ...] = ()
    inherited: bytes = b""  # Assign.done_areas: areas earlier planners' explorers closed
    map: OccupancyMap = field(init=False)
    worlds: LocalWorlds = field(init=False)
    tally: PlannerTally = field(default_factory=PlannerTally)
    finished: bool = False
    stalled: bool = False
    _info: dict[str, _Explorer] = field(default_factory=dict)
    _early: dict[str, ExplorerState] = field(default_factory=dict)
    _closed: set[int] = field(default_factory=set)
    _inherited_mask: BoolArray | None = None  # the cells of ``inherited``
    _done_areas: tuple[int, bytes] = (-1, b"")  # (len(_closed), Progress.done_areas) cached
    _special: tuple[bool, ...] = ()
    _min_area: tuple[float, ...] = ()  # per local world, the m² below which it is done
    _bog: BoolArray = field(init=False)
    _scores: TaskScores | None = None
    _epoch: int = 0
    _next_report: float = -1.0
    _last_progress: Progress | None = None
    _unexplored: tuple[float, ...] = ()
    _stale: bool = True
    _progress_dirty: bool = False  # an explorer finished / the team or assignments changed
    _reconsider: bool = True
    _last: float | None = None
    _work_s: float = 0.0
    _awaiting: dict[str, float] = field(default_factory=dict)  # explorer → AreaAssign sent at
    _known_m2: float = 0.0  # the map's explored area at the last boundary
    _grew_at: float = 0.0  # sim seconds: the last boundary at which it had grown
    _plan: tuple[object, tuple[WorldTile, ...]] | None = None  # plan() for its inputs

    def __post_init__(self) -> None:
        shape = (self.task.rows, self.task.cols)
        self.map = OccupancyMap(shape, self.task.cell_size, source=self.name)
        caps = [self._robot(n) for n in self.explorers] or [
            r for r in self.team.workers if _can_explore(self.team, r)
        ] or list(self.team.workers)
        self.worlds = LocalWorlds.from_capabilities(
            shape, self.task.cell_size,
            [WorkerCapabilities(max(r.capabilities.proc.memory, 1.0),
                                max(r.laser_range, self.task.cell_size)) for r in caps],
        )
        self._bog = bog_mask(self.task)
        self._special = self.worlds.needs_special_drive(self._bog, min_fraction=BOG_FRACTION)
        # (once: open_worlds asks for every world's at each of the planner's steps)
        self._min_area = tuple(MIN_UNEXPLORED_FRACTION * w.area_m2(self.task.cell_size)
                               for w in self.worlds.worlds)  # fmt: skip
        blob, self.inherited = self.inherited, b""
        self.inherit(blob)
        self.set_explorers(self.explorers)

    # -- the public face --------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return (self.task.rows, self.task.cols)

    def _robot(self, name: str) -> RobotConfig:
        return self.team.robot(name)

    def inherit(self, blob: bytes) -> None:
        """Count the areas in ``blob`` (``Assign.done_areas``: what earlier planners'
        explorers closed) as explored; a planner that keeps its brain across a new Assign
        (it was hung while another held the task) adds them to its own."""
        held = set(decode_areas(self.inherited))
        areas = [a for a in decode_areas(blob) if a not in held]
        if not areas:
            return
        mask = (self._inherited_mask if self._inherited_mask is not None
                else np.zeros(self.shape, dtype=np.bool_))
        for r0, r1, c0, c1 in areas:
            mask[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
        self._inherited_mask = mask
        self.inherited += encode_areas(areas)
        self._done_areas = (-1, b"")
        self._stale = True
        self._progress_dirty = True

    def set_explorers(self, explorers: Sequence[str], now: float | None = None) -> None:
        """The manager changed the team this planner supervises (at sim time ``now``).

        A newcomer counts as heard from when it joined: it has had no chance to report, and
        an explorer that rejoined must not be judged silent by the report it sent long
        before, while it was not ours (chaos once declared a stall 0.5 s after the only
        explorer rejoined, by its report of 80 s before)."""
        self.explorers = tuple(sorted(explorers))
        start = cell_of(self.task.start_x, self.task.start_y, self.task.cell_size, self.shape)
        joined = now if now is not None else (self._last if self._last is not None else 0.0)
        for gone in sorted(set(self._info) - set(self.explorers)):
            del self._info[gone]
            # An assignment it had not answered is withdrawn with it, not lost: the manager
            # took the explorer away (it failed, or went to another planner).  Counted as
            # sent and unanswered, it made the planner's comm achievement 0 of 1 and the
            # planner was judged PF for its explorer's death — for good, by rule 2 (chaos
            # seed 32 run 5: both mothers so, and the team could not plan again).
            self._awaiting.pop(gone, None)
        for new in self.explorers:
            if new not in self._info:
                self._info[new] = _Explorer(cell=start, last_heard=joined)
                early = self._early.pop(new, None)
                if early is not None:
                    self._on_state(new, early)
        self._reconsider = True
        self._progress_dirty = True

    def close_interval(self) -> tuple[PlannerTally, float]:
        out, self.tally = self.tally, PlannerTally()
        out_work, self._work_s = self._work_s, 0.0
        return out, out_work

    def step(self, inp: StepInput) -> StepOutput:
        now = inp.now
        if self._last is not None:
            self._work_s += max(now - self._last, 0.0)
        self._last = now
        mails: list[tuple[str, TeamBody]] = []
        records: list[Record] = []
        for sender, body in inp.mails:
            if isinstance(body, Patch):
                try:
                    if self.map.merge(map_patch(sender, body, self.shape)):
                        self._stale = True
                except ValueError as exc:
                    records.append(Record("bad_patch", sender, cause="planner",
                                          detail=str(exc)))
            elif isinstance(body, ExplorerState):
                if sender in self._info:
                    self._on_state(sender, body)
                else:
                    self._early[sender] = body
            elif isinstance(body, TaskScores):
                self._scores = body
        for n in sorted(self._awaiting):  # unanswered for a whole T_m: counted as lost
            if n not in self._info or now - self._awaiting[n] >= self.task.period_s - 1e-9:
                del self._awaiting[n]
                self.tally.sent += 1
        boundary = now >= self._next_report - 1e-9
        if boundary:
            self._next_report = next_boundary(now, self.task.period_s)
            self._reconsider = True
        if boundary:
            self._retire_explored(now)
            known = self.map.explored_area_m2()
            if known > self._known_m2:
                self._known_m2, self._grew_at = known, now
        asking = [n for n, e in self._info.items() if e.asking]
        waiting = [n for n, e in self._info.items()
                   if e.world < 0 and not e.asking and e.heard]
        if asking or (self._reconsider and waiting):
            self._assign(now, mails, records)
        self._reconsider = False
        if boundary or (self._progress_dirty and self._last_progress is not None
                        and not self.finished):
            self._progress_dirty = False
            progress = self._progress(now)
            if boundary or progress != self._last_progress:
                mails.append((self.manager, progress))
                self._last_progress = progress
            if progress.finished and not self.finished:
                self.finished = True
                records.append(Record("planner_finished", self.name))
            elif progress.stalled and not self.stalled:
                self.stalled = True
                records.append(Record("planner_stalled", self.name, detail=", ".join(
                    f"{n} holds {e.world}" for n, e in sorted(self._info.items())
                    if e.world >= 0)))
        return StepOutput(mails=tuple(mails), wake_at=self._next_report if
                          self._next_report > now else None, records=tuple(records))

    # -- explorers' reports -----------------------------------------------------------------

    def _on_state(self, name: str, body: ExplorerState) -> None:
        e = self._info[name]
        e.heard = True
        heard = self._last if self._last is not None else 0.0
        e.last_heard = max(e.last_heard, heard if body.sent_at is None else body.sent_at)
        e.cell = cell_of(body.x, body.y, self.task.cell_size, self.shape)
        if e.anchor is None or math.dist(e.anchor, (body.x, body.y)) >= STALL_MOVE_M:
            e.anchor, e.moved_at = (body.x, body.y), e.last_heard
        if body.done:
            if e.world == body.local_world >= 0 and not e.answered:
                # "Done" with the world just given is an answer too (the explorer found
                # nothing left in it that it can reach).  Left waiting, it was counted as
                # unanswered after a whole T_m: the planner's comm achievement 0 of 1, a
                # PF of the planner, for good by rule 2 (chaos seed 32 run 5: m1, then
                # m2, each giving worlds to m2 that it reported done at once).
                self._answered(name, e)
            if body.local_world in e.given:
                # (chaos seed 30 runs 0 and 1: a planner back after a cut was sent "done"
                # for a world of its predecessor's finer tiling, past its own last one,
                # and crashed on it)
                self._closed.add(body.local_world)
                self._stale = True
                self._progress_dirty = True
            if e.world == body.local_world or e.world < 0:
                if e.world >= 0 or not e.asking:
                    e.idle_since = self._last if self._last is not None else 0.0
                e.world = -1
                if not e.asking:
                    self.tally.requested += 1
                e.asking = True
                e.told_none = False
            return
        if body.local_world < 0:
            if e.world < 0 and not e.asking and not e.told_none:
                self.tally.requested += 1
                e.asking = True
                e.idle_since = self._last if self._last is not None else 0.0
            elif e.world >= 0 and e.answered:
                # It lost its world (e.g. a restart): ask again.
                e.world = -1
                self.tally.requested += 1
                e.asking = True
            return
        if e.world == body.local_world:
            if not e.answered:
                self._answered(name, e)
        elif (e.world < 0 and not e.asking and body.side_cells == self.worlds.side_cells
              and body.local_world < len(self.worlds.worlds)
              and self._holder(body.local_world) is None):
            # Taken over from another planner with the same tiling: keep the world it is
            # exploring (with another tiling its number names another tile, or none: chaos
            # seed 30 run 0 adopted one past the last and both mothers crashed on it).
            e.world = body.local_world
            e.given.add(body.local_world)  # ours now: its "done" closes it (same tiling)
            e.answered = True

    def _answered(self, name: str, e: _Explorer) -> None:
        """The explorer answered the world it was given: counted sent and answered in the
        comm achievement (if it was still awaited, not already counted as lost)."""
        e.answered = True
        if self._awaiting.pop(name, None) is not None:
            self.tally.sent += 1
            self.tally.answered += 1

    def _silent(self, e: _Explorer, now: float) -> bool:
        """Not heard from for :data:`SILENT_PERIODS` · T_m (explorers report every T_m): not
        planned for (it may be dead; only the manager reallocates)."""
        return now - e.last_heard > SILENT_PERIODS * self.task.period_s

    def _retire_explored(self, now: float) -> None:
        """An explorer still on a local world the merged map shows explored (others saw the
        rest; its own map does not know) for a whole T_m is given another one."""
        opened = set(self.open_worlds())
        for n in sorted(self._info):
            e = self._info[n]
            if (e.world >= 0 and e.world not in opened and e.answered
                    and not self._silent(e, now)
                    and now - e.assigned_at >= self.task.period_s - 1e-9):
                self._closed.add(e.world)
                e.world = -1
                e.asking = True
                e.told_none = False
                e.idle_since = now
                self.tally.requested += 1
                self._progress_dirty = True

    def plan(self) -> tuple[WorldTile, ...]:
        """The local worlds as a watcher sees them: bounds, open or done, bog, who holds
        each.  Reads the unexplored areas as last computed (it never searches the map for a
        view), so a tile may read open for one step after it was explored."""
        un = self._unexplored if len(self._unexplored) == len(self.worlds) else ()
        holders = {e.world: n for n, e in sorted(self._info.items()) if e.world >= 0}
        key = (un, frozenset(self._closed), tuple(sorted(holders.items())))
        if self._plan is not None and self._plan[0] == key:
            return self._plan[1]  # unchanged: no tiles rebuilt (the shell asks every step)
        tiles = []
        for w in self.worlds.worlds:
            area = un[w.id] if un else 0.0
            done = w.id in self._closed or (bool(un) and area <= self._min_area[w.id])
            tiles.append(WorldTile(world=w.id, row0=w.row0, col0=w.col0, row1=w.row1,
                                   col1=w.col1, state="done" if done else "open",
                                   bog=self._special[w.id], explorer=holders.get(w.id),
                                   unexplored_m2=max(0.0, area)))
        self._plan = (key, tuple(tiles))
        return self._plan[1]

    def _holder(self, world: int) -> str | None:
        for n in sorted(self._info):
            if self._info[n].world == world:
                return n
        return None

    # -- local worlds -----------------------------------------------------------------------

    def unexplored(self) -> tuple[float, ...]:
        """Per local world, reachable unexplored m² (0 for worlds reported done)."""
        if self._stale or len(self._unexplored) != len(self.worlds):
            seeds = tuple(sorted({e.cell for e in self._info.values()}))
            start = cell_of(self.task.start_x, self.task.start_y, self.task.cell_size,
                            self.shape)
            raw = self.worlds.unexplored_area_m2(self.map.states(), (*seeds, start),
                                                 exclude=self._inherited_mask)
            self._unexplored = tuple(0.0 if w in self._closed else a
                                     for w, a in enumerate(raw))
            self._stale = False
        return self._unexplored

    def open_worlds(self) -> list[int]:
        un, least = self.unexplored(), self._min_area
        return [w for w in range(len(self.worlds)) if un[w] > least[w]]

    def _progress(self, now: float) -> Progress:
        opened = self.open_worlds()
        idle = tuple(n for n, e in sorted(self._info.items()) if e.world < 0)
        return Progress(
            unexplored_local_worlds=len(opened),
            bog_local_worlds=sum(1 for w in opened if self._special[w]),
            idle_explorers=idle,
            finished=not opened,
            stalled=bool(opened) and self._stalled(opened, now),
            done_areas=self._done_blob(),
        )

    def _done_blob(self) -> bytes:
        """:attr:`Progress.done_areas`: the worlds closed here, then those inherited (a
        world is closed for good, so the count of closed worlds says when to rebuild)."""
        if self._done_areas[0] != len(self._closed):
            own = [(t.row0, t.row1, t.col0, t.col1)
                   for t in (self.worlds.worlds[w] for w in sorted(self._closed))]
            self._done_areas = (len(self._closed),
                                encode_areas(own) + self.inherited)
        return self._done_areas[1]

    def _stalled(self, opened: Sequence[int], now: float) -> bool:
        """Nobody is exploring and nothing is left to give out (module docstring)."""
        window = STALL_PERIODS * self.task.period_s
        if now - self._grew_at < window - 1e-9:
            return False
        holders = {e.world: e for e in self._info.values() if e.world >= 0}
        for w in opened:
            e = holders.get(w)
            if e is None:
                # A free open world stops the stall only while some idle explorer may still
                # be given it: one not told "nothing suitable" (a world reserved by ECT for
                # a failed explorer is suitable for nobody), or, for a bog world, a wheeled
                # one told so before its bog wait was over (it is sent in after the wait:
                # chaos once declared a stall at 99.6 % with a wheeled explorer 0 s into it).
                if any(x.world < 0 and not self._silent(x, now)
                       and (not x.told_none or (self._special[w] and self._bog_pending(n, x)))
                       for n, x in self._info.items()):
                    return False
                continue
            if (not self._silent(e, now)
                    and e.last_heard - max(e.moved_at, e.assigned_at) < window - 1e-9):
                # Its holder is on the move, or was given the world within the window (it
                # reports its way there only every T_m: chaos once declared a stall 10 s
                # after sending the last explorer on a 28-waypoint route).  Only its reports
                # say it stood still, so they must span the window: chaos once declared a
                # stall on reports covering 20 s, as the holder moved on 1.5 m.
                return False
        # Everyone else idle: no explorer is between worlds or finishing an explored one
        # (one not heard from for a while is doing neither).
        return all(e.world < 0 or e.world in opened or self._silent(e, now)
                   for e in self._info.values())

    def _bog_waited(self, e: _Explorer, now: float) -> bool:
        """A wheeled explorer idle for :data:`BOG_WAIT_PERIODS` · T_m may take a bog world."""
        return now - e.idle_since >= BOG_WAIT_PERIODS * self.task.period_s

    def _bog_pending(self, name: str, e: _Explorer) -> bool:
        """``e`` was told −1 but will be offered bog worlds once its wait is over (the
        ``paper`` policy's fallback in :meth:`_choose`; tracked explorers never wait)."""
        return (self.task.policy == "paper" and not e.bog_tried
                and self._robot(name).drive != "tracked")

    def _candidates(self) -> list[Candidate]:
        out = []
        ts = self._scores.scores if (self._scores and self.task.task_score_feedback) else {}
        sc = self._scores
        for n in self.explorers:
            e = self._info[n]
            r = self._robot(n)
            rate = exploration_rate(r.laser_range, r.speed)
            out.append(Candidate(
                name=n,
                cell=e.cell,
                current_world=e.world if e.world >= 0 else NO_WORLD,
                task_score=max(float(ts.get(n, 1.0)), 1e-3),
                exploration_time_s=float(sc.active_time.get(n, 0.0)) if sc else 0.0,
                explored_area_m2=float(sc.explored.get(n, 0.0)) if sc else 0.0,
                predicted_rate_m2_per_s=max(rate, 1e-6),
                special_drive=r.drive == "tracked",
            ))
        return out

    def _choose(self, now: float) -> dict[str, int]:
        """Explorer → local world for the explorers without one (−1: nothing for it)."""
        un = self.unexplored()
        opened = set(self.open_worlds())
        area = [un[w] if w in opened else 0.0 for w in range(len(self.worlds))]
        cands = self._candidates()
        idle = [c for c in cands if c.current_world is NO_WORLD and self._info[c.name].heard
                and not self._silent(self._info[c.name], now)]
        policy = self.task.policy
        if policy == "frontier-nearest":
            return {c.name: self._nearest(c, opened) for c in idle}
        if policy == "frontier-coordinated":
            return self._coordinated(cands, area, self._special, now)
        cfg = AssignmentConfig(
            cost_weight_m2_per_m=COST_WEIGHT,
            task_score_feedback=self.task.task_score_feedback,
            relative_task_scores=self.task.task_scores == "relative",
            monitor_period_s=self.task.period_s,
            min_unexplored_m2=0.0,
        )
        result = assign_local_worlds(self.worlds, area, cands, cfg,
                                     needs_special_drive=self._special)
        out: dict[str, int] = {}
        for c in idle:
            w = result.world_of(c.name)
            out[c.name] = w if isinstance(w, int) else -1
        # Bog worlds nobody rated for bog took: wheeled explorers that have waited long
        # enough for the manager to bring a tracked one in (rule 5) may take them after all.
        late = [c for c in idle if out[c.name] < 0 and not c.special_drive
                and self._bog_waited(self._info[c.name], now)]
        taken = set(result.assigned_worlds()) | {w for w, _ in result.reserved}
        left = [a if (w not in taken and self._special[w]) else 0.0 for w, a in enumerate(area)]
        if late and any(left):
            fallback = assign_local_worlds(self.worlds, left, late, cfg)
            for c in late:
                w = fallback.world_of(c.name)
                out[c.name] = w if isinstance(w, int) else -1
        return out

    def _dist_m(self, cell: Cell, world: int) -> float:
        wr, wc = self.worlds.worlds[world].centre
        return math.hypot(wr - cell[0], wc - cell[1]) * self.task.cell_size

    def _nearest(self, c: Candidate, opened: set[int]) -> int:
        ok = [w for w in sorted(opened) if c.special_drive or not self._special[w]] or sorted(
            opened)
        if not ok:
            return -1
        return min(ok, key=lambda w: (self._dist_m(c.cell, w), w))

    def _coordinated(self, cands: list[Candidate], area: list[float],
                     special: tuple[bool, ...] | None, now: float) -> dict[str, int]:
        utility = list(area)
        reach = 1.5 * self.worlds.side_m

        def reduce_around(target: int) -> None:
            tr, tc = self.worlds.worlds[target].centre
            for w in range(len(utility)):
                wr, wc = self.worlds.worlds[w].centre
                d = math.hypot(tr - wr, tc - wc) * self.task.cell_size
                if w == target:
                    utility[w] = 0.0
                else:
                    utility[w] *= 1.0 - max(0.0, 1.0 - d / reach)  # Burgard's P(d)

        for c in cands:
            if isinstance(c.current_world, int):
                reduce_around(c.current_world)
        out: dict[str, int] = {}
        for c in sorted((c for c in cands if c.current_world is NO_WORLD
                         and self._info[c.name].heard
                         and not self._silent(self._info[c.name], now)),
                        key=lambda c: c.name):
            best: tuple[float, int] | None = None
            for w in range(len(utility)):
                if utility[w] <= 0 or (special is not None and special[w]
                                       and not c.special_drive):
                    continue
                score = utility[w] - COST_WEIGHT * self._dist_m(c.cell, w)
                if best is None or (-score, w) < (-best[0], best[1]):
                    best = (score, w)
            out[c.name] = -1 if best is None else best[1]
            if best is not None:
                reduce_around(best[1])
        return out

    def _assign(self, now: float, mails: list[tuple[str, TeamBody]],
                records: list[Record]) -> None:
        choice = self._choose(now)
        self._progress_dirty = True
        for name in sorted(choice):
            e = self._info[name]
            w = choice[name]
            was_asking = e.asking
            e.asking = False
            if w < 0:
                e.bog_tried = self._bog_waited(e, now)
                if e.told_none and not was_asking:
                    continue
                e.told_none = True
                body = AreaAssign(epoch=self._next_epoch(), local_world=-1,
                                  side_cells=self.worlds.side_cells)
            else:
                e.world = w
                e.given.add(w)
                e.assigned_at = now
                e.told_none = False
                e.answered = False
                body = self._area_assign(name, e.cell, w)
                self._awaiting[name] = now
                records.append(Record("area_assigned", name, cause=self.name,
                                      detail=f"local world {w} ({len(body.route)} waypoints)"))
            if was_asking:
                self.tally.made += 1
            mails.append((name, body))

    def _next_epoch(self) -> int:
        self._epoch += 1
        return self._epoch

    def _area_assign(self, name: str, start: Cell, world: int) -> AreaAssign:
        robot = self._robot(name)
        states = self.map.states()
        occupied = states == GRID_OCCUPIED
        offsets = clearance_cells(robot.capabilities.act.base_size or 0.2, self.task.cell_size)
        blocked = inflate(occupied, offsets)
        if robot.drive != "tracked" and not self._special[world]:
            blocked |= self._bog
        for dr, dc in offsets:  # the robot stands here
            r, c = start[0] + dr, start[1] + dc
            if 0 <= r < self.shape[0] and 0 <= c < self.shape[1] and not occupied[r, c]:
                blocked[r, c] = False
        tile = self.worlds.worlds[world]
        goal = _goal_cell(blocked, states, tile.bounds)
        route: list[tuple[float, float]] = []
        if goal is not None:
            res = TwoTierPlanner(blocked, self.worlds).plan(start, goal)
            if not isinstance(res, NoPath):
                route = to_metres(thin(res.path.cells), self.task.cell_size)
        m = self.worlds.side_cells // 2
        r0, c0 = max(tile.row0 - m, 0), max(tile.col0 - m, 0)
        r1, c1 = min(tile.row1 + m, self.shape[0]), min(tile.col1 + m, self.shape[1])
        window = np.zeros(self.shape, dtype=np.bool_)
        window[r0:r1, c0:c1] = True
        known = np.flatnonzero((window & (states != GRID_UNKNOWN)).reshape(-1))
        return AreaAssign(
            epoch=self._next_epoch(),
            local_world=world,
            route=route_points(route),
            side_cells=self.worlds.side_cells,
            cells=encode_cells(known),
            states=states.reshape(-1)[known].astype(np.int8).tobytes(),
        )


def _goal_cell(blocked: BoolArray, states: np.ndarray,
               bounds: tuple[int, int, int, int]) -> Cell | None:
    """The tile's unblocked cell nearest its centre, preferring known-free cells."""
    r0, c0, r1, c1 = bounds
    sub = ~blocked[r0:r1, c0:c1]
    if not sub.any():
        return None
    known_free = sub & (states[r0:r1, c0:c1] == GRID_FREE)
    pick = known_free if known_free.any() else sub
    rr, cc = np.nonzero(pick)
    cr, cc0 = (r1 - r0 - 1) / 2.0, (c1 - c0 - 1) / 2.0
    d = (rr - cr) ** 2 + (cc - cc0) ** 2
    k = int(np.lexsort((cc, rr, d))[0])
    return (int(rr[k]) + r0, int(cc[k]) + c0)


def _can_explore(team: TeamConfig, robot: RobotConfig) -> bool:
    try:
        req = team.task("explorer").requires
    except KeyError:
        return True
    return all(robot.capabilities.get(t, s) >= v for t, s, v in req.items())
