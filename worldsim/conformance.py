"""Conformance checks any world-simulator implementation can run (PettingZoo's
``api_test`` / ``parallel_seed_test`` are the model).

``make_sim(seed)`` must build a fresh simulator whose world *and* noise come from ``seed``
(different seeds should give different worlds).  The checks raise ``AssertionError`` with a
message saying what broke::

    from worldsim.conformance import check_api, check_seed
    check_api(lambda seed: Sim(generate_world(seed=seed), seed=seed))
    check_seed(lambda seed: Sim(generate_world(seed=seed), seed=seed))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from worldsim.robots import (
    Command,
    CommandError,
    Coverage,
    Drive,
    Event,
    EventKind,
    FloatArray,
    FollowPath,
    Pose,
    RobotSpec,
    RobotState,
    Scan,
    ScanResult,
    Stop,
)
from worldsim.world import World


class WorldSimAPI(Protocol):
    """What the agents' server and the experiments rely on (``worldsim.sim.Sim`` has it)."""

    world: World

    @property
    def now(self) -> float: ...
    @property
    def robots(self) -> tuple[str, ...]: ...
    @property
    def agents(self) -> tuple[str, ...]: ...
    def reset(self, seed: int) -> None: ...
    def add_robot(self, spec: RobotSpec, pose: Pose | None = None) -> Pose: ...
    def remove_robot(self, name: str) -> None: ...
    def pose(self, name: str) -> Pose: ...
    def state(self, name: str) -> RobotState: ...
    def command(self, name: str, cmd: Command) -> ScanResult | None: ...
    def step(self, commands: Mapping[str, Command | Iterable[Command]], dt: float) -> Any: ...
    def advance(self, dt: float) -> tuple[Event, ...]: ...
    def advance_until(
        self,
        t: float,
        *,
        until_event: bool = False,
        scan_period: float | None = None,
        scanners: Sequence[str] | None = None,
    ) -> Any: ...
    def scan(self, name: str) -> ScanResult: ...
    def degrade(self, name: str, factor: float) -> None: ...
    def drive_fault(self, name: str, failed: bool = True) -> None: ...
    def sensor_fault(self, name: str, failed: bool = True) -> None: ...
    def kill(self, name: str) -> None: ...
    def coverage(self) -> Coverage: ...
    def trail_array(self, name: str) -> FloatArray: ...


MakeSim = Callable[[int], WorldSimAPI]


def _check(ok: object, what: str) -> None:
    if not ok:
        raise AssertionError(what)


def _raises(exc: type[BaseException], fn: Callable[[], object], what: str) -> BaseException:
    try:
        fn()
    except exc as e:
        return e
    raise AssertionError(f"expected {exc.__name__}: {what}")


def _clear_heading(sim: WorldSimAPI, pose: Pose, dist: float) -> tuple[float, float] | None:
    """A point ``dist`` metres away along a direction whose straight path is free."""
    w = sim.world
    for k in range(16):
        a = 2 * math.pi * k / 16
        ok = True
        for f in np.linspace(0.0, 1.0, 41):
            x = pose.x + math.cos(a) * (dist + 0.5) * f
            y = pose.y + math.sin(a) * (dist + 0.5) * f
            if not w.in_bounds(x, y):
                ok = False
                break
            r, c = w.world_to_cell(x, y)
            lo_r, hi_r = max(0, r - 4), min(w.rows, r + 5)
            lo_c, hi_c = max(0, c - 4), min(w.cols, c + 5)
            if w.occupied[lo_r:hi_r, lo_c:hi_c].any():
                ok = False
                break
        if ok:
            return pose.x + math.cos(a) * dist, pose.y + math.sin(a) * dist
    return None


def check_scan(sim: WorldSimAPI, scan: ScanResult, spec: RobotSpec) -> None:
    """A scan is well formed: ranges within limits, seen cells free, hit cells occupied."""
    w = sim.world
    n = spec.ray_offsets().size
    _check(scan.n_rays == n, f"scan has {scan.n_rays} rays, spec says {n}")
    _check(scan.angles.shape == scan.ranges.shape == scan.hit.shape, "scan arrays differ in shape")
    _check(
        bool(np.all((scan.ranges >= 0) & (scan.ranges <= spec.sensor_range_m + 1e-9))),
        "ranges outside [0, max range]",
    )
    rows, cols = scan.cells_seen
    _check(rows.size > 0, "a working scanner sees at least its own cell")
    inside = (rows >= 0) & (rows < w.rows) & (cols >= 0) & (cols < w.cols)
    _check(bool(inside.all()), "cells_seen outside the grid")
    hr, hc = scan.cells_hit
    _check(hr.size == int(scan.hit.sum()), "one hit cell per hit ray")
    _check(bool(w.occupied[hr, hc].all()), "a hit cell is not occupied")
    hit_set = set(zip(hr.tolist(), hc.tolist(), strict=True))
    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        if w.occupied[r, c]:
            _check((r, c) in hit_set, f"an occupied cell {(r, c)} was seen through, not hit")


def check_api(make_sim: MakeSim, seed: int = 0) -> None:
    """Exercise the whole API once and check the contract other modules rely on."""
    sim = make_sim(seed)
    _check(sim.now == 0.0, f"a fresh sim starts at now=0, got {sim.now}")
    _check(sim.robots == () and sim.agents == (), "a fresh sim has no robots")
    spec = RobotSpec("r1", speed_mps=0.5)
    p0 = sim.add_robot(spec)
    _check(sim.world.in_bounds(p0.x, p0.y), f"default pose {p0} outside the world")
    _check(sim.agents == ("r1",) and sim.robots == ("r1",), "added robot not listed")
    _raises(ValueError, lambda: sim.add_robot(spec), "adding a robot twice")
    e = _raises(CommandError, lambda: sim.command("ghost", Stop()), "command to unknown robot")
    _check(isinstance(e, ValueError), "CommandError must be a ValueError")

    # Time: advance moves the clock exactly; no going back.
    sim.advance(0.5)
    _check(abs(sim.now - 0.5) < 1e-9, f"advance(0.5) from 0 gave now={sim.now}")
    _raises(ValueError, lambda: sim.advance_until(0.1), "advance_until into the past")
    _check(sim.pose("r1") == p0, "an idle robot moved")

    # Scan.
    s = sim.scan("r1")
    _check(s.robot == "r1" and s.time == sim.now and not s.empty, "scan metadata")
    check_scan(sim, s, spec)
    cov = sim.coverage()
    _check(0 < cov.fraction <= 1, f"coverage after a scan must be in (0, 1], got {cov.fraction}")

    # Follow a short free path to its end.
    goal = _clear_heading(sim, p0, 1.0)
    _check(goal is not None, "no free direction near the start area (world too cluttered)")
    assert goal is not None
    t0 = sim.now
    sim.command("r1", FollowPath((goal,)))
    res = sim.advance_until(t0 + 60.0, until_event=True)
    evs = [e for e in res.events if e.robot == "r1"]
    _check(len(evs) == 1 and evs[0].kind is EventKind.PATH_DONE, f"expected path_done, {evs}")
    p1 = sim.pose("r1")
    _check(math.hypot(p1.x - goal[0], p1.y - goal[1]) < 1e-6, f"ended at {p1}, goal {goal}")
    _check(evs[0].time - t0 >= 1.0 / spec.speed_mps - 1e-6, "moved faster than the speed limit")
    _check(sim.now == evs[0].time, "until_event must stop the clock at the event")
    tr = sim.trail_array("r1")
    _check(bool(np.all(np.diff(tr[:, 0]) >= 0)), "trail times must not decrease")

    # step(): PettingZoo-style, with a scan observation.
    out = sim.step({"r1": [Stop(), Scan()]}, 0.1)
    _check("r1" in out.scans, "step() must return the requested scan")

    # Faults: sensor.
    sim.sensor_fault("r1")
    _check(sim.scan("r1").empty, "a failed sensor must return nothing")
    sim.sensor_fault("r1", failed=False)
    _check(not sim.scan("r1").empty, "a healed sensor must work again")

    # Faults: drive.
    back = (p0.x, p0.y)
    sim.drive_fault("r1")
    before = sim.pose("r1")
    sim.command("r1", FollowPath((back,)))
    sim.advance(2.0)
    _check(sim.pose("r1") == before, "a stalled drive must not move")
    sim.drive_fault("r1", failed=False)
    sim.advance(0.5)
    _check(sim.pose("r1") != before, "a healed drive must move again")

    # Faults: degrade halves the distance covered in the same time.
    sim.command("r1", Stop())
    a = sim.pose("r1")
    sim.command("r1", FollowPath(((p0.x, p0.y),)))
    sim.advance(0.4)
    d_full = math.dist((a.x, a.y), (sim.pose("r1").x, sim.pose("r1").y))
    sim.degrade("r1", 0.5)
    b = sim.pose("r1")
    sim.advance(0.4)
    d_half = math.dist((b.x, b.y), (sim.pose("r1").x, sim.pose("r1").y))
    _check(d_half <= 0.5 * d_full + 1e-6, f"degrade 0.5: moved {d_half} vs {d_full} at full")
    _raises(ValueError, lambda: sim.degrade("r1", 0.0), "degrade factor 0")
    sim.degrade("r1", 1.0)

    # Complete failure: the body stays, never moves, refuses everything.
    sim.add_robot(RobotSpec("r2"))
    sim.command("r2", FollowPath(((p0.x, p0.y),)))
    sim.kill("r2")
    dead = sim.pose("r2")
    _check("r2" not in sim.agents and "r2" in sim.robots, "a killed robot stays as a body")
    _raises(CommandError, lambda: sim.command("r2", Stop()), "command to a killed robot")
    _raises(CommandError, lambda: sim.scan("r2"), "scan by a killed robot")
    _raises(CommandError, lambda: sim.kill("r2"), "killing twice")
    _raises(ValueError, lambda: sim.add_robot(RobotSpec("r2")), "a dead robot coming back")
    sim.advance(5.0)
    _check(sim.pose("r2") == dead, "a killed robot moved")

    # Removal.
    sim.remove_robot("r2")
    _check("r2" not in sim.robots, "removed robot still listed")
    _raises(CommandError, lambda: sim.pose("r2"), "pose of a removed robot")

    # Malformed commands are refused with a reason and change nothing.
    here = sim.pose("r1")
    for bad in (
        FollowPath(()),
        FollowPath(((math.nan, 1.0),)),
        FollowPath(((-5.0, -5.0),)),
        FollowPath(((p0.x, p0.y),), speed_mps=-1.0),
    ):

        def send(cmd: Command = bad) -> object:
            return sim.command("r1", cmd)

        err = _raises(CommandError, send, f"bad command {bad}")
        _check(bool(getattr(err, "reason", "")), "a refused command carries a reason")
    _check(sim.pose("r1") == here, "a refused command moved the robot")

    # reset() empties the world and restarts the clock.
    sim.reset(seed)
    _check(sim.now == 0.0 and sim.robots == (), "reset must clear robots and time")


def _script(sim: WorldSimAPI, seed: int, duration: float) -> dict[str, Any]:
    """A seeded run: three robots, random goals among explorable cells, periodic scans."""
    rng = np.random.default_rng(seed)
    w = sim.world
    names = ["a", "b", "c"]
    for i, n in enumerate(names):
        drive: Drive = "tracked" if i == 2 else "wheeled"
        sim.add_robot(RobotSpec(n, speed_mps=0.4 + 0.2 * i, drive=drive))
    cells = np.argwhere(w.explorable)
    events: list[tuple[float, str, str, str]] = []
    ranges: list[FloatArray] = []
    t = 0.0
    while t < duration:
        for n in names:
            if n in sim.agents and not sim.state(n).moving:
                pts = []
                here = sim.pose(n)
                for _ in range(3):
                    # goals within a few metres of the robot, among explorable cells
                    near = cells[
                        (np.abs((cells[:, 0] + 0.5) * w.cell_size - here.y) < 4.0)
                        & (np.abs((cells[:, 1] + 0.5) * w.cell_size - here.x) < 4.0)
                    ]
                    r, c = near[int(rng.integers(len(near)))]
                    pts.append(w.cell_to_world(int(r), int(c)))
                sim.command(n, FollowPath(tuple(pts)))
        t = min(duration, t + 5.0)
        res = sim.advance_until(t, scan_period=0.5)
        events.extend((e.time, e.robot, str(e.kind), e.reason) for e in res.events)
        ranges.extend(s.ranges for s in res.scans)
        if t >= duration / 2 and "b" in sim.agents:
            sim.kill("b")
    return {
        "occupied": w.occupied.copy(),
        "trails": {n: sim.trail_array(n) for n in names},
        "events": events,
        "ranges": np.concatenate(ranges) if ranges else np.zeros(0),
        "coverage": sim.coverage().seen_m2,
    }


def check_seed(make_sim: MakeSim, seed: int = 42, duration: float = 30.0) -> None:
    """Same seed + same commands → identical run, bit for bit; another seed → another world."""
    r1 = _script(make_sim(seed), seed, duration)
    r2 = _script(make_sim(seed), seed, duration)
    _check(np.array_equal(r1["occupied"], r2["occupied"]), "same seed, different world")
    for n, tr in r1["trails"].items():
        other = r2["trails"][n]
        _check(
            tr.shape == other.shape and tr.tobytes() == other.tobytes(),
            f"same seed, robot {n}'s trajectory differs",
        )
    _check(r1["events"] == r2["events"], "same seed, different events")
    _check(r1["ranges"].tobytes() == r2["ranges"].tobytes(), "same seed, different scans")
    _check(r1["coverage"] == r2["coverage"], "same seed, different coverage")
    moved = any(tr.shape[0] > 1 for tr in r1["trails"].values())
    _check(moved, "the seed script moved nobody (world too cluttered?)")
    r3 = _script(make_sim(seed + 1), seed + 1, duration)
    _check(not np.array_equal(r1["occupied"], r3["occupied"]), "different seeds, same world")
    # Reset must reproduce too.
    sim = make_sim(seed)
    _script(sim, seed, duration / 3)
    sim.reset(seed)
    r4 = _script(sim, seed, duration)
    for n, tr in r1["trails"].items():
        _check(tr.tobytes() == r4["trails"][n].tobytes(), f"after reset, {n}'s trajectory differs")
