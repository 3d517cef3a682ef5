"""A read-only view of a running team, for ``fcoord watch``, Foxglove and recordings.

:class:`Observer` opens an operator session (with the run's operator credentials) and
follows what the team already publishes — it sends nothing but health queries, so attaching
and detaching never disturbs a run:

* the world's per-robot observations (``world/obs/<robot>``: pose, line-scan cells),
* the world's status (sim time, running/finished, outcome, ground-truth coverage),
* the manager's events (failures detected, reallocations, takeovers) and its map
  snapshots (``manager/map``, :class:`protocol.messages.MapSnapshot`),
* each planner's local worlds and who explores which (``<planner>/worlds``,
  :class:`protocol.messages.WorldPlan`),
* the manager's health table (``manager/status``: tier, role, health, task, TES/OTES/TS),
  asked every ``health_period_s`` wall seconds,
* liveliness tokens, to tell when the manager is gone.

It keeps :attr:`Observer.view` (a :class:`TeamView`) up to date and calls each of
:attr:`Observer.listeners` as ``fn(kind, view, message)`` on the event loop, ``kind`` one of
``"obs"``, ``"map"``, ``"event"``, ``"health"``, ``"world"``, ``"worlds"``, ``"liveliness"``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from deploy.launcher import load_run
from deploy.operator import Operator, OperatorError
from protocol.mapgrid import decode_bog, decode_grid
from protocol.messages import (
    Event,
    HealthTable,
    MapSnapshot,
    Message,
    RobotObs,
    Tick,
    WorldPlan,
    WorldStatus,
)
from protocol.signing import Signing

log = logging.getLogger("fcoord.observe")

TRAIL_POINTS = 2000  # poses kept per robot (older ones are thinned, not dropped: see _trail)
EVENTS_KEPT = 500
MANAGER_GONE_AFTER_S = 3.0  # wall seconds without a manager token and no takeover
PLAN_STALE_S = 15.0  # sim seconds: a planner's plan older than the newest by this is dropped


@dataclass(slots=True)
class RobotView:
    name: str
    tier: str = ""
    role: str = ""
    health: str = "unknown"
    task: str = ""
    tes: float | None = None
    otes: float | None = None
    ts: float | None = None
    x: float | None = None
    y: float | None = None
    heading: float | None = None
    trail: list[tuple[float, float]] = field(default_factory=list)
    obs: RobotObs | None = None
    obs_time: float = 0.0  # sim time of ``obs``


@dataclass(slots=True)
class TeamView:
    team: str
    sim_time: float = 0.0
    world: WorldStatus | None = None
    manager: str = ""
    term: int = 0
    robots: dict[str, RobotView] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    grid: npt.NDArray[np.int8] | None = None  # -1 unknown / 0 free / 100 occupied
    bog: npt.NDArray[np.bool_] | None = None
    resolution: float = 0.0  # metres per cell
    map_sim_time: float = 0.0
    map_final: bool = False
    plans: dict[str, WorldPlan] = field(default_factory=dict)  # planner → its last plan
    ended: str = ""  # the world's outcome once it says finished
    manager_gone: bool = False
    health_answered: bool = False

    @property
    def explored_m2(self) -> float | None:
        """The manager map's known area (free or occupied cells), m²."""
        if self.grid is None:
            return None
        return float(np.count_nonzero(self.grid != -1)) * self.resolution**2

    @property
    def total_m2(self) -> float | None:
        """The task area, m²."""
        if self.grid is None:
            return None
        return float(self.grid.size) * self.resolution**2

    def local_world_of(self, robot: str) -> int | None:
        """The local world ``robot`` explores, by its planner's last plan."""
        for plan in self.plans.values():
            for tile in plan.tiles:
                if tile.explorer == robot:
                    return tile.world
        return None

    def robot(self, name: str) -> RobotView:
        view = self.robots.get(name)
        if view is None:
            view = self.robots[name] = RobotView(name)
        return view


Listener = Callable[[str, TeamView, Any], None]


class Observer:
    """``async with Observer(endpoint, team_id, auth) as obs:`` — see the module docstring."""

    def __init__(
        self, endpoint: str, team_id: str = "default", auth: tuple[tuple[str, str], ...] = (),
        signing: Signing | None = None, *, health_period_s: float = 0.5,
    ) -> None:  # fmt: skip
        self.op = Operator(endpoint, team_id, auth, signing)
        self.view = TeamView(team=team_id)
        self.listeners: list[Listener] = []
        self.health_period_s = health_period_s
        self._poll: asyncio.Task[None] | None = None
        self._no_token_since: float | None = None

    @classmethod
    def for_run(cls, run_dir: Path, *, health_period_s: float = 0.5) -> Observer:
        """The observer of the live deployment in ``run_dir`` (``RUN/agents.json``); raises
        :class:`deploy.launcher.DeployError` naming what is wrong when it is not running."""
        doc = load_run(run_dir)
        return cls(doc["router"], doc["team_id"], doc["auth"], doc["signing"],
                   health_period_s=health_period_s)  # fmt: skip

    async def __aenter__(self) -> Observer:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        keys = self.op.keys
        self.op.on_event = self._on_event
        await self.op.open()
        self.op.rt.subscribe(f"{keys.prefix}/world/obs/*", self._on_tick, (Tick,))
        self.op.watch(keys.world_status, self._on_world)
        self.op.watch(keys.map, self._on_map)
        self.op.rt.subscribe(keys.all_worlds, self._on_plan, (WorldPlan,))
        self._poll = asyncio.create_task(self._poll_health(), name="observer-health")

    async def close(self) -> None:
        if self._poll is not None:
            self._poll.cancel()
            await asyncio.gather(self._poll, return_exceptions=True)
            self._poll = None
        await self.op.close()

    # --- inputs ----------------------------------------------------------------------------
    def _emit(self, kind: str, message: object) -> None:
        for fn in list(self.listeners):
            try:
                fn(kind, self.view, message)
            except Exception:  # a broken view must not stop the others
                log.exception("observer listener %r failed on %s", fn, kind)

    def _on_tick(self, key: str, message: Message) -> None:
        if not isinstance(message, Tick) or message.obs is None:
            return
        view = self.view
        view.sim_time = max(view.sim_time, message.sim_time)
        obs = message.obs
        robot = view.robot(self.op.keys.robot_of(key))
        robot.x, robot.y, robot.heading = obs.x, obs.y, obs.heading
        robot.obs, robot.obs_time = obs, message.sim_time
        _trail(robot.trail, (obs.x, obs.y))
        self._emit("obs", message)

    def _on_world(self, message: Message) -> None:
        if not isinstance(message, WorldStatus):
            return
        view = self.view
        view.world = message
        view.sim_time = max(view.sim_time, message.sim_time)
        if message.state == "finished":
            view.ended = message.outcome or "finished"
        self._emit("world", message)

    def _on_map(self, message: Message) -> None:
        if not isinstance(message, MapSnapshot):
            return
        if message.term < self.view.term:
            return  # a stale manager's map
        try:
            grid, bog = decode_grid(message), decode_bog(message)
        except ValueError as exc:
            log.warning("%s", exc)
            return
        view = self.view
        view.grid, view.bog, view.resolution = grid, bog, message.resolution
        view.map_sim_time, view.map_final = message.sim_time, message.final
        self._emit("map", message)

    def _on_plan(self, key: str, message: Message) -> None:
        if not isinstance(message, WorldPlan):
            return
        plans = self.view.plans
        last = plans.get(message.sender)
        if last is not None and (last.sim_time, last.seq) > (message.sim_time, message.seq):
            return  # an older copy
        if message.tiles:
            plans[message.sender] = message
        else:
            plans.pop(message.sender, None)  # it stopped planning
        newest = max(p.sim_time for p in plans.values()) if plans else 0.0
        for planner in [n for n, p in plans.items() if p.sim_time < newest - PLAN_STALE_S]:
            del plans[planner]  # a planner that went silent (failed, or relieved)
        self._emit("worlds", message)

    def _on_event(self, message: Event) -> None:
        view = self.view
        view.events.append(message)
        del view.events[:-EVENTS_KEPT]
        view.manager, view.term = self.op.manager or view.manager, max(view.term, self.op.term)
        if message.event in ("takeover", "manager"):
            view.manager_gone = False
        self._emit("event", message)

    async def _poll_health(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            with contextlib.suppress(OperatorError, TimeoutError):  # nobody answered (yet)
                table = await self.op.health(within=max(0.2, self.health_period_s))
                self._on_health(table)
            self._judge_manager(loop.time())
            await asyncio.sleep(self.health_period_s)

    def _on_health(self, table: HealthTable) -> None:
        view = self.view
        if table.term < view.term or table.role != "active":
            return  # a stale manager's, or a standby's (it knows no tasks or figures)
        view.health_answered = True
        view.manager, view.term = table.sender, table.term
        view.sim_time = max(view.sim_time, table.sim_time)
        for e in table.entries:
            robot = view.robot(e.robot)
            robot.tier, robot.role, robot.health = e.tier, e.role, e.health
            robot.task, robot.tes, robot.otes, robot.ts = e.task, e.tes, e.otes, e.ts
        self._emit("health", table)

    def _judge_manager(self, now: float) -> None:
        """The manager is gone when its liveliness token has been absent for a while and no
        takeover named another; said once, cleared by a takeover or a new answer."""
        view = self.view
        if not view.manager or view.ended:
            return
        if view.manager in self.op.live:
            self._no_token_since = None
            if view.manager_gone:
                view.manager_gone = False
                self._emit("liveliness", view.manager)
            return
        if self._no_token_since is None:
            self._no_token_since = now
        elif now - self._no_token_since >= MANAGER_GONE_AFTER_S and not view.manager_gone:
            view.manager_gone = True
            self._emit("liveliness", view.manager)


def _trail(trail: list[tuple[float, float]], point: tuple[float, float]) -> None:
    """Append ``point``, skipping repeats; past :data:`TRAIL_POINTS`, keep every other old
    point so the whole path stays drawn at a coarser spacing."""
    if trail and trail[-1] == point:
        return
    trail.append(point)
    if len(trail) > TRAIL_POINTS:
        half = len(trail) // 2
        trail[:half] = trail[:half:2]
