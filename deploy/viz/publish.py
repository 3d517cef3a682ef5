"""What a run looks like on Foxglove channels: one :class:`Publisher` feeding any number of
sinks (an MCAP recording, a live WebSocket server), each a :class:`TeamChannels` bound to a
``foxglove.Context`` of its own.

The publisher is an :class:`deploy.observe.Observer` listener: for each observation, map,
event, health table or world status it builds the messages once (:mod:`deploy.viz.scene`)
and logs them on every sink with the sim time as log time.  Channels (topic → schema):

=============================  ==========================  ==================================
``/map``                        ``foxglove.Grid``           the manager's global map, each
                                                            snapshot (every 5 sim s if changed)
``/tf``                         ``foxglove.FrameTransforms``  ``map`` → ``robot/<name>``
``/robots/<name>/pose``         ``foxglove.PoseInFrame``     each observation of the robot
``/robots/<name>/hits``         ``foxglove.PointCloud``      the cells its line scans hit
``/robots``                     ``foxglove.SceneUpdate``     per robot a marker (each pose) and
                                                            its trail (every ``trail_period_s``)
``/local_worlds``               ``foxglove.SceneUpdate``     per planner its local worlds: each
                                                            tile's outline, number, explorer
                                                            (each plan: on change, every 5 s)
``/events``                     ``foxglove.Log``             the manager's events
``/health``                     ``foxglove.Log``             changes of health, role or task
``/world``                      ``foxglove.Log``             the world's running/paused/finished
``/team``                       JSON (schema ``fcoord.Team``)  sim time, coverage, explored m²,
                                                            per robot health, task, TES, OTES, TS
=============================  ==========================  ==================================

Log levels: a failure detected or a manager lost is ``error``, a reallocation, takeover or
step-down ``warning``, the rest ``info``.  An event's Log has ``name`` = the robot and
``message`` = ``"<event> <cause>"`` plus ``": <detail>"`` when it has one (replays parse it).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from foxglove import Channel, Context
from foxglove.channels import (
    FrameTransformsChannel,
    GridChannel,
    LogChannel,
    PointCloudChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import FrameTransforms, Grid, SceneEntity, SceneUpdate

from deploy.observe import RobotView, TeamView
from deploy.viz import scene
from protocol.messages import (
    Event,
    HealthTable,
    MapSnapshot,
    RobotObs,
    Tick,
    WorldPlan,
    WorldStatus,
)

TOPIC_MAP = "/map"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/robots"
TOPIC_WORLDS = "/local_worlds"
TOPIC_EVENTS = "/events"
TOPIC_HEALTH = "/health"
TOPIC_WORLD = "/world"
TOPIC_TEAM = "/team"


def pose_topic(robot: str) -> str:
    return f"/robots/{robot}/pose"


def hits_topic(robot: str) -> str:
    return f"/robots/{robot}/hits"


TEAM_SCHEMA: dict[str, Any] = {
    "title": "fcoord.Team",
    "type": "object",
    "properties": {
        "sim_time": {"type": "number", "description": "sim seconds"},
        "coverage": {"type": ["number", "null"], "description": "ground truth seen, 0..1"},
        "explored_m2": {"type": ["number", "null"], "description": "known in the team's map"},
        "manager": {"type": "string"},
        "term": {"type": "integer"},
        "robots": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "properties": {
                    "tier": {"type": "string"}, "role": {"type": "string"},
                    "health": {"type": "string"}, "task": {"type": "string"},
                    "tes": {"type": ["number", "null"]}, "otes": {"type": ["number", "null"]},
                    "ts": {"type": ["number", "null"]},
                },
            },
        },
    },
}

FAILURE_EVENTS = frozenset({"failure_detected", "complete_failure", "manager_failed"})
WARNING_EVENTS = frozenset({"reallocation", "takeover", "step_down", "exploration_stalled"})


def event_level(event: str) -> str:
    if event in FAILURE_EVENTS:
        return "error"
    return "warning" if event in WARNING_EVENTS else "info"


def event_text(e: Event) -> str:
    text = f"{e.event} {e.cause}".strip()
    return f"{text}: {e.detail}" if e.detail else text


@dataclass(frozen=True, slots=True)
class Geometry:
    """The world's grid: ``rows × cols`` cells of ``resolution`` metres (for the frame)."""

    rows: int
    cols: int
    resolution: float

    @property
    def height_m(self) -> float:
        return self.rows * self.resolution


class TeamChannels:
    """The run's channels in one ``Context`` (one sink: a recording or a live server).
    Per-robot channels are made when the robot first shows up."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self.map = GridChannel(TOPIC_MAP, context=context)
        self.tf = FrameTransformsChannel(TOPIC_TF, context=context)
        self.scene = SceneUpdateChannel(TOPIC_SCENE, context=context)
        self.worlds = SceneUpdateChannel(TOPIC_WORLDS, context=context)
        self.events = LogChannel(TOPIC_EVENTS, context=context)
        self.health = LogChannel(TOPIC_HEALTH, context=context)
        self.world = LogChannel(TOPIC_WORLD, context=context)
        self.team = Channel(TOPIC_TEAM, schema=TEAM_SCHEMA, context=context)
        self.poses: dict[str, PoseInFrameChannel] = {}
        self.hits: dict[str, PointCloudChannel] = {}

    def pose(self, robot: str) -> PoseInFrameChannel:
        ch = self.poses.get(robot)
        if ch is None:
            ch = self.poses[robot] = PoseInFrameChannel(pose_topic(robot), context=self.context)
        return ch

    def hit(self, robot: str) -> PointCloudChannel:
        ch = self.hits.get(robot)
        if ch is None:
            ch = self.hits[robot] = PointCloudChannel(hits_topic(robot), context=self.context)
        return ch

    def close(self) -> None:
        self.team.close()
        for ch in (self.map, self.tf, self.scene, self.worlds, self.events, self.health,
                   self.world):
            ch.close()
        for pose in self.poses.values():
            pose.close()
        for hit in self.hits.values():
            hit.close()


@dataclass(slots=True)
class _Seen:
    """What the publisher last said per robot (to log health changes only)."""

    health: dict[str, tuple[str, str, str]] = field(default_factory=dict)
    failed: set[str] = field(default_factory=set)
    trail_at: float = -1e18
    world_state: str = ""
    order: dict[str, int] = field(default_factory=dict)  # robot → colour index
    planners: set[str] = field(default_factory=set)  # whose local worlds are drawn


class Publisher:
    """An Observer listener that logs the team on every sink (see the module docstring).

    ``geometry`` places poses in the ``map`` frame; without it (a team whose world is not
    known here), the first map gives it and poses before it are skipped.  ``trail_period_s``:
    sim seconds between two trail updates (each carries the whole, thinned trail:
    ``trail_points`` points per robot at most)."""

    def __init__(
        self,
        geometry: Geometry | None = None,
        sinks: Iterable[TeamChannels] = (),
        *,
        bog: npt.NDArray[np.bool_] | None = None,
        trail_period_s: float = 5.0,
        trail_points: int = 400,
    ) -> None:
        if not trail_period_s > 0:
            raise ValueError(f"trail_period_s must be > 0 sim seconds, got {trail_period_s}")
        if trail_points < 2:
            raise ValueError(f"trail_points must be >= 2, got {trail_points}")
        self.geometry = geometry
        self.sinks: list[TeamChannels] = list(sinks)
        self.bog = bog
        self.trail_period_s = trail_period_s
        self.trail_points = trail_points
        self.last_map: tuple[Grid, int] | None = None  # (message, log time): resent on subscribe
        self.last_worlds: tuple[SceneUpdate, int] | None = None  # the same, local worlds
        self.final_map_seen = False
        self.counts: dict[str, int] = {}
        self._seen = _Seen()

    # --- the listener ---------------------------------------------------------------------
    def __call__(self, kind: str, view: TeamView, message: Any) -> None:
        if kind == "obs" and isinstance(message, Tick):
            self._obs(view, message)
        elif kind == "map" and isinstance(message, MapSnapshot):
            self._map(view, message)
        elif kind == "event" and isinstance(message, Event):
            self._event(view, message)
        elif kind == "health" and isinstance(message, HealthTable):
            self._health(view, message)
        elif kind == "world" and isinstance(message, WorldStatus):
            self._world(view, message)
        elif kind == "worlds" and isinstance(message, WorldPlan):
            self._plans(view, message)

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def _colour(self, robot: str) -> int:
        order = self._seen.order
        if robot not in order:
            order[robot] = len(order)
        return order[robot]

    def _obs(self, view: TeamView, tick: Tick) -> None:
        robot = next((r for r in view.robots.values() if r.obs is tick.obs), None)
        obs, g = tick.obs, self.geometry
        if robot is None or obs is None or g is None:
            return
        t = tick.sim_time
        ns = scene.nanos(t)
        pose = scene.pose_in_frame(obs.x, obs.y, obs.heading, g.height_m, t)
        tf = FrameTransforms(
            transforms=[scene.transform(robot.name, obs.x, obs.y, obs.heading, g.height_m, t)]
        )
        marker = scene.scene([self._marker(robot, obs, g, t)])
        cloud = None
        if obs.hit_cells:
            pts = scene.cell_points(obs.hit_cells, g.cols, g.resolution, g.height_m)
            cloud = scene.point_cloud(pts, t)
        for s in self.sinks:
            s.pose(robot.name).log(pose, log_time=ns)
            s.tf.log(tf, log_time=ns)
            s.scene.log(marker, log_time=ns)
            if cloud is not None:
                s.hit(robot.name).log(cloud, log_time=ns)
        self._count("pose")
        if t - self._seen.trail_at >= self.trail_period_s:
            self._trails(view, g, t)

    def _marker(self, robot: RobotView, obs: RobotObs, g: Geometry, t: float) -> SceneEntity:
        label = " ".join(x for x in (robot.health if robot.health != "unknown" else "",
                                     robot.task) if x)  # fmt: skip
        return scene.marker_entity(robot.name, self._colour(robot.name),
                                   (obs.x, obs.y, obs.heading), g.height_m, t,
                                   label, robot.name in self._seen.failed)  # fmt: skip

    def _trails(self, view: TeamView, g: Geometry, t: float) -> None:
        entities = []
        for name in sorted(view.robots):
            trail = view.robots[name].trail
            if len(trail) < 2:
                continue
            step = max(1, -(-len(trail) // self.trail_points))
            pts = trail[::step] if trail[-1] == trail[::step][-1] else [*trail[::step], trail[-1]]
            entities.append(scene.trail_entity(name, self._colour(name), pts, g.height_m, t))
        if entities:
            self._seen.trail_at = t
            update = scene.scene(entities)
            for s in self.sinks:
                s.scene.log(update, log_time=scene.nanos(t))
            self._count("trails")

    def _map(self, view: TeamView, snap: MapSnapshot) -> None:
        if view.grid is None:
            return
        if self.geometry is None:
            rows, cols = view.grid.shape
            self.geometry = Geometry(int(rows), int(cols), view.resolution)
        bog = view.bog if view.bog is not None and view.bog.any() else self.bog
        if bog is not None and bog.shape != view.grid.shape:
            bog = None
        grid = scene.grid_message(view.grid, view.resolution, snap.sim_time, bog)
        ns = scene.nanos(snap.sim_time)
        self.last_map = (grid, ns)
        self.final_map_seen = self.final_map_seen or snap.final
        for s in self.sinks:
            s.map.log(grid, log_time=ns)
        self._count("map")

    def _plans(self, view: TeamView, plan: WorldPlan) -> None:
        """Every planner's local worlds in one update (a planner gone from the view is
        deleted), coloured by explorer as the robots' markers and trails are."""
        g = self.geometry
        if g is None:
            return
        t = plan.sim_time
        entities = [
            scene.tiles_entity(name, p.tiles, {r: self._colour(r) for r in
                                               {x.explorer for x in p.tiles} if r is not None},
                               p.resolution, g.height_m, t)
            for name, p in sorted(view.plans.items())
        ]  # fmt: skip
        gone = sorted(self._seen.planners - set(view.plans))
        self._seen.planners = set(view.plans)
        update = scene.scene(entities, [f"worlds/{n}" for n in gone], t)
        ns = scene.nanos(t)
        self.last_worlds = (update, ns)
        for s in self.sinks:
            s.worlds.log(update, log_time=ns)
        self._count("worlds")

    def _event(self, view: TeamView, e: Event) -> None:
        t = e.sim_time if e.sim_time >= 0 else view.sim_time
        if (e.event == "failure_detected" and e.cause == "CF") or e.event == "complete_failure":
            self._seen.failed.add(e.robot)
        msg = scene.log(t, event_level(e.event), e.robot, event_text(e))
        for s in self.sinks:
            s.events.log(msg, log_time=scene.nanos(t))
        self._count("event")

    def _health(self, view: TeamView, table: HealthTable) -> None:
        t = table.sim_time
        ns = scene.nanos(t)
        lines = []
        for e in table.entries:
            now = (e.health, e.role, e.task)
            if self._seen.health.get(e.robot) != now:
                self._seen.health[e.robot] = now
                level = "error" if e.health == "failed" else (
                    "warning" if e.health == "suspect" else "info")  # fmt: skip
                task = f", task {e.task}" if e.task else ""
                lines.append(scene.log(t, level, e.robot, f"{e.health}, {e.role or 'no role'}"
                                                          f"{task}"))  # fmt: skip
            if e.health == "failed":
                self._seen.failed.add(e.robot)
        status = team_status(view)
        for s in self.sinks:
            for line in lines:
                s.health.log(line, log_time=ns)
            s.team.log(status, log_time=ns)
        self._count("health")

    def _world(self, view: TeamView, st: WorldStatus) -> None:
        if st.state == self._seen.world_state:
            return
        self._seen.world_state = st.state
        what: str = st.state
        if st.state == "paused":
            what = f"paused at breakpoint {st.breakpoint} s"
        elif st.state == "finished":
            what = f"finished: {st.outcome or 'ended'}"
        cov = f" (coverage {100 * st.coverage:.1f} %)" if st.coverage is not None else ""
        line = scene.log(st.sim_time, "info", "world", what + cov)
        for s in self.sinks:
            s.world.log(line, log_time=scene.nanos(st.sim_time))
        self._count("world")

    # --- for a live server: a subscriber joining late -------------------------------------
    def resend_map(self, sink: TeamChannels) -> None:
        """Log the last map again on ``sink`` (a live client subscribed after it was sent)."""
        if self.last_map is not None:
            grid, ns = self.last_map
            sink.map.log(grid, log_time=ns)

    def resend_worlds(self, sink: TeamChannels) -> None:
        """Log the last local worlds again on ``sink`` (they change every few sim seconds)."""
        if self.last_worlds is not None:
            update, ns = self.last_worlds
            sink.worlds.log(update, log_time=ns)


def team_status(view: TeamView) -> dict[str, Any]:
    """The ``/team`` JSON message (see :data:`TEAM_SCHEMA`)."""
    world = view.world
    return {
        "sim_time": view.sim_time,
        "coverage": world.coverage if world is not None else None,
        "explored_m2": view.explored_m2,
        "manager": view.manager,
        "term": view.term,
        "robots": {
            r.name: {"tier": r.tier, "role": r.role, "health": r.health, "task": r.task,
                     "tes": r.tes, "otes": r.otes, "ts": r.ts}
            for r in view.robots.values()
        },
    }
