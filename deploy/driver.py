"""``fcoord run``: one scenario, start to finish, and its results.

The driver makes the world (generated from the seed, or loaded), resolves the failure
schedule, writes ``OUT/scenario.json``, deploys the team (one process per robot, or one
task per robot with ``--hosting tasks``), and then only reacts: at each breakpoint the
world pauses, the driver injects the failures due there — complete failure by a real
SIGKILL through the same path as ``fcoord inject kill`` (a task abort when hosted as tasks),
waiting until the manager has seen it, then telling the world to drop the robot at that
same sim time (``WorldControl.killed``); poor performance and partial failures through the
world — and resumes.  The world ends the run when the manager records
``exploration_complete`` (no open local world left) or ``exploration_stalled`` (open worlds
remain, but nobody explores them and nothing is left to give out — the paper's explorers
that "become idle when no suitable unexplored areas remain", §6), or at the timeout.
Results: ``OUT/results.json``, ``OUT/map.png``, ``OUT/events.jsonl``, the manager's final map
as ``OUT/global_map.npy`` and as a map_server pair ``OUT/global_map.pgm`` + ``.yaml``
(:func:`worldsim.files.save_team_map`), and the recording ``OUT/run.mcap``
(:mod:`deploy.viz`; ``record=False`` skips it, ``foxglove=PORT`` serves the run live too).

Area explored.  ``mapped_area_m2`` is what the team's map holds at the end: explorable
cells known in the manager's global map, i.e. what the robots explored *and reported* — the
paper's "overall area explored by the robots" (§7), which a failed robot's unreported
surroundings do not add to.  ``explored_area_m2`` is the ground truth: explorable area any
robot's scans saw, reported or not.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import sys
import time
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from deploy import evloop
from deploy.history import check_run
from deploy.launcher import DeployError, Deployment, DeployOptions, process_state
from deploy.netns import Hosts, NetnsError, unavailable
from deploy.operator import complete_failure_of, gone_of, takeover_from
from deploy.scenario import (
    Failure,
    Resolved,
    Scenario,
    ScenarioError,
    draw_failures,
    resolve_team,
)
from protocol.messages import Event, Fault, Message, WorldControl, WorldStatus
from worldsim.files import load_world, save_team_map, save_world
from worldsim.generate import generate_world
from worldsim.world import World

if TYPE_CHECKING:
    from deploy.viz.session import RunViz


class RunError(RuntimeError):
    """The run could not be carried out; the message says why."""


@dataclass(frozen=True, slots=True)
class RunOptions:
    scenario: Scenario
    out: Path
    seed: int
    base_dir: Path | None = None  # where the scenario file lives (relative paths)
    hosting: str = "processes"
    speed: float | str | None = None  # None: the scenario's
    wall_limit_s: float = 3600.0
    progress: Callable[[dict[str, Any]], None] | None = None
    scan_cache: Path | None = None  # the world keeps built scan tables here
    draw_map: bool = True  # write OUT/map.png and OUT/world/world.png
    drop_mail: float = 0.0  # test hook: every robot loses this share of its mail at sending
    # Run beside the driver once the team is up (benches and chaos inject faults of their
    # own); when it returns, the run is finished.
    during: Callable[[Deployment], Awaitable[None]] | None = None
    hosts: Hosts | None = None  # robots on hosts in network namespaces (deploy.netns)
    placement: tuple[tuple[str, str], ...] = ()  # robot → host
    secure: bool = True  # per-run credentials and router access control (deploy.secrets)
    # Seeing the run (deploy.viz): RUN/run.mcap unless record is off; a live Foxglove
    # server on this port (0: any free one) when not None.
    record: bool = True
    foxglove: int | None = None


def make_world(scenario: Scenario, seed: int, base: Path | None) -> World:
    w = scenario.world
    if w.file:
        path = Path(w.file)
        if not path.is_absolute() and base is not None:
            path = base / path
        if path.suffix.lower() == ".mcap":  # a recorded run: its final map as the world
            from deploy.viz.record import recorded_world

            return recorded_world(path)
        return load_world(path, cell_size=w.cell_size)
    return generate_world(
        size_m=w.size_m,
        cell_size=w.cell_size,
        obstacle_density=w.obstacles,
        bog_fraction=w.bog,
        seed=seed,
    )


# Wall seconds a breakpoint waits for the manager's ``gone`` after a robot's complete
# failure: a lost token makes it at once, a hung robot's token outlives it by its session's
# lease (1 s), a token kept by a hang inside Python by ``hang_grace`` (2 s).
GONE_WITHIN_S = 5.0


@dataclass(slots=True)
class _Driver:
    d: Deployment
    failures: tuple[Failure, ...]
    status: asyncio.Queue[WorldStatus] = field(default_factory=asyncio.Queue)
    last: WorldStatus | None = None
    injected: list[dict[str, Any]] = field(default_factory=list)
    resumes: dict[float, WorldControl] = field(default_factory=dict)
    away: set[str] = field(default_factory=set)  # hung or cut now, back at a resume or heal
    dead: set[str] = field(default_factory=set)  # killed
    early: set[int] = field(default_factory=set)  # indices of returns made ahead of time

    def _hosts(self) -> Hosts:
        if self.d.options.hosts is None:
            raise RunError("a cut needs hosts in network namespaces (none were made)")
        return self.d.options.hosts

    def _host_of(self, robot: str) -> str:
        host = dict(self.d.options.placement).get(robot, "a")
        if host == "a":
            raise RunError(f"{robot} is on host a (with the world): cut a robot on its own host")
        return host

    def on_status(self, msg: Message) -> None:
        if isinstance(msg, WorldStatus):
            self.status.put_nowait(msg)

    async def breakpoint(self, bp: float) -> None:
        """Inject what is due at ``bp`` once, then tell the world to resume.  The world
        repeats its ``paused`` status until it hears the resume, so a repeat only resends
        the resume (never injects twice)."""
        if bp in self.resumes:
            self.d.publish(self.d.keys.world_control, self.resumes[bp])
            return
        due = [f for i, f in enumerate(self.failures)
               if abs(f.at_s - bp) < 1e-6 and i not in self.early]  # fmt: skip
        faults: list[Fault] = []
        killed: list[str] = []  # dropped at bp by the world, not when it judges their tokens
        headless = False  # the manager failed here and nobody took over
        for f in due:
            if f.kind in ("complete_failure", "hang", "cut"):
                (self.dead if f.kind == "complete_failure" else self.away).add(f.robot)
                sig = signal.SIGKILL if f.kind == "complete_failure" else signal.SIGSTOP
                t0 = time.time()
                manager, epoch = self.d.manager, self.d.term
                since = len(self.d.events)  # (a robot hung, resumed and hung again)
                try:
                    if f.kind == "cut":
                        self._hosts().cut(self._host_of(f.robot))
                    else:
                        self.d.signal(f.robot, sig)
                except (DeployError, NetnsError) as exc:
                    raise RunError(f"failures: {f.kind} of {f.robot}: {exc}") from None
                how = "its link was cut" if f.kind == "cut" else sig.name
                if f.robot == manager:
                    seen = self._capable_left() and await self._takeover_after(f.robot, epoch)
                    headless = not seen
                else:
                    try:
                        await self.d.wait_event(complete_failure_of(f.robot), 15.0, since)
                        seen = True
                    except TimeoutError:
                        raise RunError(f"the manager never saw {f.robot} fail after {how}"
                                       ) from None  # fmt: skip
                detect_ms = round((time.time() - t0) * 1000, 1)
                if f.robot != manager:
                    # Sim time holds until coordination treats the robot as failed too:
                    # at once for a lost token, a session lease later (in wall time) for a
                    # hung robot or a cut link, whose token outlives its pulses.  Resumed
                    # any earlier, the manager would act on it at whichever of its releases
                    # came after the lease, a different one from run to run.
                    try:
                        await self.d.wait_event(gone_of(f.robot), GONE_WITHIN_S, since)
                    except TimeoutError:  # (lost on the way: a router stalled, chaos saw)
                        print(f"fcoord: warning: no word that coordination treats {f.robot} "
                              f"as failed {GONE_WITHIN_S:g} s after {how}; resuming anyway "
                              "(the run may differ from a rerun)", file=sys.stderr,
                              flush=True)  # fmt: skip
                if f.kind == "complete_failure":
                    killed.append(f.robot)
                self.injected.append(
                    {
                        "robot": f.robot,
                        "kind": "CF",
                        "signal": "cut" if f.kind == "cut" else sig.name,
                        "sim_time_s": bp,
                        "detect_ms": detect_ms if seen else None,
                    }
                )
            elif f.kind in ("heal", "resume"):
                await self._back_again(f, bp)
            elif f.kind == "poor_performance":
                faults.append(Fault(robot=f.robot, fault="degrade", factor=f.factor))
                self.injected.append(
                    {"robot": f.robot, "kind": "PP", "sim_time_s": bp, "factor": f.factor}
                )
            else:
                faults.append(
                    Fault(robot=f.robot, fault="sensor" if f.mode == "sensor" else "drive")
                )
                self.injected.append(
                    {"robot": f.robot, "kind": "PF", "sim_time_s": bp, "mode": f.mode}
                )
        await self._end_headless(bp, headless)
        resume = WorldControl(
            sender="operator", action="resume", breakpoint=bp, faults=tuple(faults),
            killed=tuple(killed),
        )  # (after a manager's failure, the world holds sim time until a takeover)
        self.resumes[bp] = resume
        self.d.publish(self.d.keys.world_control, resume)

    def _capable_left(self) -> bool:
        """Whether a manager-capable robot is neither killed nor away (hung or cut)."""
        return any(m not in self.dead and m not in self.away for m in self.d.managers)

    async def _end_headless(self, bp: float, headless: bool) -> None:
        """Bring back now, ahead of the schedule, what a team without a manager waits for.

        A team without a live manager holds sim time (the world waits for a takeover, and
        ends the run when none can come), so a heal or resume due later in sim time would
        never come.  Chaos runs ended ``no_manager`` for it, although nobody was lost for
        good. With every manager-capable robot killed or away, one comes back: the
        manager of the latest epoch if it is away, else the first due.  When the manager
        failed here, a capable robot is left, and none took over (it hears too few robots
        for the majority a takeover needs, the rest hung or cut), every away robot comes
        back.  These returns happen at ``bp``: the outage took no sim
        time, because no sim time passed (``planned_s`` records the schedule's time)."""
        if self._capable_left() and not headless:
            return
        later = sorted((f.at_s, i) for i, f in enumerate(self.failures)
                       if f.kind in ("heal", "resume") and f.at_s > bp + 1e-6
                       and i not in self.early and f.robot in self.away)  # fmt: skip
        if not self._capable_left():
            # The manager of the latest epoch first: it holds the log and goes on in its
            # epoch.  An older one back first could only step down before it, standing by
            # for nobody, and with too few robots heard for a takeover of its own the run
            # ended no_manager (chaos seed 29 run 1: gm hung, gm2 took over, gm2 cut).
            current = self.d.manager
            later = sorted(((t, i) for t, i in later if self.failures[i].robot in self.d.managers),
                           key=lambda ti: (self.failures[ti[1]].robot != current, ti))[:1]
        for _ in range(int(GONE_WITHIN_S / 0.05)):  # gone first: the team sees them go
            if not any(self.failures[i].robot in self.d.live for _, i in later):
                break
            await asyncio.sleep(0.05)
        back = []
        for planned, i in later:  # all at once: the readmissions wait for the takeover
            self.early.add(i)
            back.append((self.failures[i], planned, *self._bring_back(self.failures[i])))
        for f, planned, t0, since in back:
            await self._say_back(f, bp, t0, since, planned)

    async def _rejoined(self, robot: str, since: int, within: float,
                        headless: bool = False) -> bool:  # fmt: skip
        """Whether a healed robot came back within ``within`` s: readmitted as a spare,
        stepped down (an old manager), or, healed while the team had no manager (or as
        the manager of a team that had no other), its liveliness token present again:
        nobody was there to readmit it."""
        deadline = time.monotonic() + within
        while True:
            if (headless or self.d.manager == robot) and robot in self.d.live:
                return True
            try:
                await self.d.wait_event(_back(robot), within=0.1, since=since)
                return True
            except TimeoutError:
                if time.monotonic() > deadline:
                    return False

    async def _back_again(self, f: Failure, bp: float) -> None:
        """A heal of a cut robot's link, or a SIGCONT of a hung one, at ``bp``."""
        await self._say_back(f, bp, *self._bring_back(f))

    def _bring_back(self, f: Failure) -> tuple[float, int]:
        """Heal ``f.robot``'s link or SIGCONT it; returns the wall time and the events'
        count then (its return is judged only from later events)."""
        self.away.discard(f.robot)
        t0, since = time.time(), len(self.d.events)
        try:
            if f.kind == "heal":
                self._hosts().heal(self._host_of(f.robot))
            else:
                self.d.signal(f.robot, signal.SIGCONT)
        except (NetnsError, DeployError) as exc:
            raise RunError(f"failures: {f.kind} of {f.robot}: {exc}") from None
        return t0, since

    async def _say_back(self, f: Failure, bp: float, t0: float, since: int,
                        planned: float | None = None) -> None:  # fmt: skip
        """Wait for a robot brought back to be back, and record it (``planned``: the sim
        time the schedule gave its return, when it was made ahead of it)."""
        early = {} if planned is None else {"planned_s": planned}
        if f.kind == "heal":
            back = await self._rejoined(f.robot, since, 15.0, headless=planned is not None)
            rejoin = round((time.time() - t0) * 1000, 1) if back else None
            self.injected.append({"robot": f.robot, "kind": "heal", "sim_time_s": bp,
                                  "rejoin_ms": rejoin, **early})  # fmt: skip
        else:
            await asyncio.sleep(0.5)  # the resumed robot hears the news (a newer epoch)
            self.injected.append({"robot": f.robot, "kind": "resume", "sim_time_s": bp,
                                  **early})  # fmt: skip

    async def _takeover_after(self, manager: str, epoch: int, within: float = 5.0) -> bool:
        """Wait for a standby to take over from ``manager`` past ``epoch`` (False: none did
        in time — the world then ends the run if no manager-capable robot is left)."""
        try:
            await self.d.wait_event(takeover_from(manager, epoch), within=within)
        except TimeoutError:
            return False
        return True


async def run_scenario(opts: RunOptions) -> dict[str, Any]:
    t_setup = time.monotonic()
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    sc = opts.scenario
    try:
        team_path, team = resolve_team(sc, opts.base_dir, out)
        world = make_world(sc, opts.seed, opts.base_dir)
        failures = draw_failures(sc, team, opts.seed)
    except (ScenarioError, ValueError, OSError) as exc:
        raise RunError(str(exc)) from exc
    saved = save_world(world, out / "world" / "world", png=opts.draw_map)
    speed = opts.speed if opts.speed is not None else sc.run.speed
    resolved = Resolved(
        world_file=str(saved.yaml),
        team_file=str(team_path),
        seed=opts.seed,
        timeout_s=sc.run.timeout_s,
        speed=speed,
        breakpoints=tuple(sorted({f.at_s for f in failures})),
        tr_feedback=sc.feedback.tr_feedback,
        task_score_feedback=sc.feedback.task_score_feedback,
        period_s=sc.feedback.period_s,
        tes_threshold=sc.feedback.tes_threshold,
        otes_threshold=sc.feedback.otes_threshold,
        policy=sc.feedback.policy,
        task_scores=sc.feedback.task_scores,
        failures=failures,
        name=sc.name,
    )
    stops = sorted({f"{f.kind} of {f.robot} at {f.at_s:g} s" for f in failures
                    if f.kind in ("hang", "resume")})  # fmt: skip
    if stops and opts.hosting != "processes":  # said before the run, not at the breakpoint
        raise RunError(f"failures: {', '.join(stops)}: SIGSTOP and SIGCONT need "
                       "--hosting processes (a task cannot be stopped)")  # fmt: skip
    scenario_json = out / "scenario.json"
    scenario_json.write_text(resolved.to_json() + "\n", encoding="utf-8")
    hosts, placement, made = _hosts_for_cuts(opts, failures)
    options = DeployOptions(
        run_dir=out,
        team_path=team_path,
        scenario=scenario_json,
        hosting=opts.hosting,
        ready_timeout=120.0,
        scan_cache=opts.scan_cache,
        drop_mail=opts.drop_mail,
        seed=opts.seed,
        hosts=hosts,
        placement=placement,
        secure=opts.secure,
    )
    try:
        setup_s, wall_run, injected = await _deployed(opts, options, failures, team,
                                                      t_setup, world)  # fmt: skip
    finally:
        if made and hosts is not None:
            hosts.close()
    results = collect_results(out, world, team, resolved, injected, setup_s, wall_run)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    write_map_files(out, world)
    if opts.draw_map:
        try:
            render_map(out, world, results)
        except Exception as exc:  # a picture must never lose the results
            print(f"warning: map.png not written: {exc}", file=sys.stderr)
    return results


def _back(robot: str) -> Callable[[Event], bool]:
    """A healed robot is back: readmitted as a spare, or (an old manager) stepped down."""
    return lambda e: e.robot == robot and e.event in ("readmitted", "step_down")


def _hosts_for_cuts(
    opts: RunOptions, failures: tuple[Failure, ...]
) -> tuple[Hosts | None, tuple[tuple[str, str], ...], bool]:
    """The hosts a run's link cuts need: each robot to be cut alone on a host of its own
    (made here, unless the caller brought hosts and a placement).  Returns the hosts, the
    placement and whether they were made here (and so are removed after the run)."""
    cut = sorted({f.robot for f in failures if f.kind in ("cut", "heal")})
    if opts.hosts is not None or not cut:
        return opts.hosts, opts.placement, False
    if opts.hosting != "processes":
        raise RunError("link cuts need --hosting processes (hosts are network namespaces)")
    why = unavailable()
    if why is not None:
        raise RunError(f"link cuts need hosts in network namespaces: {why}")
    names = [f"b{i}" for i in range(1, len(cut) + 1)]
    try:
        hosts = Hosts.create(names)
    except (NetnsError, ValueError) as exc:
        raise RunError(f"could not make hosts for the link cuts: {exc}") from None
    return hosts, tuple(zip(cut, names, strict=True)), True


async def _deployed(
    opts: RunOptions, options: DeployOptions, failures: tuple[Failure, ...], team: Any,
    t_setup: float, world: World,
) -> tuple[float, float, list[dict[str, Any]]]:  # fmt: skip
    out = opts.out
    wall_run = 0.0
    viz = _viz(opts, world, team)
    async with contextlib.AsyncExitStack() as stack:
        if viz is not None:
            stack.push_async_callback(viz.close)
            try:
                viz.open_sinks()
            except ValueError as exc:  # (LiveError, RecordingError: a busy port, a bad path)
                raise RunError(str(exc)) from None
        d = await stack.enter_async_context(Deployment(options))
        if viz is not None:
            stack.push_async_callback(viz.close)  # (first out: before the team stops)
            await viz.attach()
            viz.seen_before(d.events)
        setup_s = time.monotonic() - t_setup
        driver = _Driver(d, failures)
        d.watch(d.keys.world_status, driver.on_status)
        t_run = time.monotonic()
        deadline = t_run + opts.wall_limit_s
        last_progress = 0.0
        side = asyncio.create_task(_beside(d, opts.during)) if opts.during else None
        heard, told = time.monotonic(), False  # the last world status; silence reported
        while True:
            try:  # (a dead world sends no status: it is looked for between them too)
                async with asyncio.timeout(min(WORLD_LOOK_S,
                                               max(0.1, deadline - time.monotonic()))):
                    st = await driver.status.get()
            except TimeoutError:
                _world_alive(d, out)
                if time.monotonic() >= deadline:
                    raise RunError(
                        f"run did not finish within {opts.wall_limit_s:.0f} wall seconds"
                    ) from None
                if not told and time.monotonic() - heard > WORLD_SILENT_S:
                    told = True
                    print(f"fcoord: no status from the world for {WORLD_SILENT_S:g} s "
                          f"({_world_state(d)}); waiting", file=sys.stderr, flush=True)
                continue
            if told:
                print("fcoord: the world is back", file=sys.stderr, flush=True)
            heard, told = time.monotonic(), False
            driver.last = st
            if st.state == "finished":
                break
            paused = st.state == "paused"
            first_pause = paused and st.breakpoint not in driver.resumes  # (not a repeat)
            # A scripted failure's moment is always shown; otherwise every 0.5 s of wall.
            if opts.progress is not None and (first_pause
                                              or time.monotonic() - last_progress > 0.5):
                last_progress = time.monotonic()
                opts.progress(_progress(st, d, at_breakpoint=first_pause))
            if paused:
                assert st.breakpoint is not None, "the world pauses only at a breakpoint"
                await driver.breakpoint(st.breakpoint)
            _world_alive(d, out)
        wall_run = time.monotonic() - t_run
        if side is not None:
            side.cancel()
            await asyncio.gather(side, return_exceptions=True)
        if viz is not None:
            await viz.finish(within=3.0)  # the manager's final map, for the recording
        if opts.hosting == "processes":
            await asyncio.sleep(0.2)  # the manager process's last events reach its file
    return setup_s, wall_run, driver.injected


WORLD_LOOK_S = 0.5  # wall seconds without a world status before the driver looks for it
WORLD_SILENT_S = 15.0  # ... and before it says so (past the world's 10 s wait for a takeover)


def _world_state(d: Deployment) -> str:
    """What the world's process is doing, for a user waiting on a silent run."""
    child = d.children.get("world")
    if child is None or child.task is not None:
        return "hosted as a task"
    state = process_state(child.pid)
    if state is None:
        return f"pid {child.pid}"
    if state in ("T", "t"):
        return f"its process, pid {child.pid}, is stopped: SIGCONT resumes it"
    return f"its process, pid {child.pid}, is alive; see {d.run_dir / 'logs' / 'world.log'}"


def _world_alive(d: Deployment, out: Path) -> None:
    """Raise :class:`RunError` if the world has exited: its state is the run, so the run
    cannot go on (a router that dies is restarted; robots' deaths are the run's subject)."""
    child = d.children.get("world")
    code = child.poll() if child is not None else None
    if code is not None:
        how = f"exit code {code}"
        if code < 0:
            with contextlib.suppress(ValueError):
                how = f"killed by {signal.Signals(-code).name}"
        raise RunError(f"the world process died ({how}); the run cannot go on without it: "
                       f"see {out / 'logs' / 'world.log'}")  # fmt: skip


# --- seeing the run (deploy.viz) ---------------------------------------------------------------
def _viz(opts: RunOptions, world: World, team: Any) -> RunViz | None:
    """The recorder and live server of a run, or None when neither is wanted."""
    from deploy.viz.publish import Geometry  # (foxglove-sdk: only for runs that use it)
    from deploy.viz.session import RunViz, VizOptions

    options = VizOptions(record=opts.record, foxglove=opts.foxglove)
    if not options.active:
        return None
    meta = {
        "scenario": opts.scenario.name, "seed": str(opts.seed), "team": options_team(team),
        "rows": str(world.rows), "cols": str(world.cols), "resolution": repr(world.cell_size),
        "start_x": repr(world.start[0]), "start_y": repr(world.start[1]),
        "start_radius": repr(world.start_radius_m), "frame": "map: x east, y north, origin "
        "at the grid's lower-left corner (worldsim y = rows * resolution - map y)",
    }  # fmt: skip
    return RunViz(opts.out, options, Geometry(world.rows, world.cols, world.cell_size), meta,
                  bog=world.bog)  # fmt: skip


def options_team(team: Any) -> str:
    return ", ".join(f"{r.name} ({r.tier})" for r in team.robots)


def write_map_files(out: Path, world: World) -> None:
    """``OUT/global_map.pgm`` + ``.yaml`` of ``OUT/global_map.npy`` (if the manager wrote
    it), with the world's bog and start: loadable again as a world."""
    path = out / "global_map.npy"
    if not path.is_file():
        return
    try:
        states = np.load(path)
        save_team_map(states, out / "global_map", world.cell_size,
                      bog=world.bog if world.bog.shape == states.shape else None,
                      start=world.start, start_radius_m=world.start_radius_m)  # fmt: skip
    except (OSError, ValueError) as exc:  # a picture of the map must never lose the results
        print(f"warning: global_map.pgm not written: {exc}", file=sys.stderr)


async def _beside(d: Deployment, during: Callable[[Deployment], Awaitable[None]]) -> None:
    await during(d)
    d.publish(d.keys.world_control, WorldControl(sender="operator", action="finish"))


def _progress(st: WorldStatus, d: Deployment, *, at_breakpoint: bool) -> dict[str, Any]:
    return {
        "sim_time_s": st.sim_time,
        "at_breakpoint": at_breakpoint,  # the world has just paused: a scripted failure is due
        "coverage": st.coverage,
        "failures": sum(1 for e in d.events if e.event == "failure_detected"),
        "reallocations": reallocation_rounds(
            e.sim_time for e in d.events if e.event == "reallocation"
        ),
    }


def reallocation_rounds(times: Iterable[float]) -> int:
    """Rounds of reallocation: one per feedback step (sim time) that changed any task."""
    return len({round(t, 6) for t in times})


def read_events(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            out.append(json.loads(line))
    return out


def lower_bound_s(world: World, team: Any, explorers: list[str]) -> float:
    """Explorable area ÷ Σ(sweep width × nominal speed) over the explorers (seconds)."""
    rate = sum(2 * team.robot(r).laser_range * team.robot(r).speed for r in explorers)
    return world.explorable_area_m2 / rate if rate > 0 else math.inf


def mapped_area_m2(out: Path, world: World) -> float | None:
    """Explorable area (m²) the manager's final global map knows (None without the map)."""
    path = out / "global_map.npy"
    if not path.is_file():
        return None
    try:
        states = np.load(path)
    except (OSError, ValueError):
        return None
    if states.shape != world.explorable.shape:
        return None
    known = (states != -1) & world.explorable
    return round(float(np.count_nonzero(known)) * world.cell_area_m2, 3)


def collect_results(
    out: Path,
    world: World,
    team: Any,
    resolved: Resolved,
    injected: list[dict[str, Any]],
    setup_s: float,
    wall_run_s: float,
) -> dict[str, Any]:
    truth = json.loads((out / "truth.json").read_text()) if (out / "truth.json").is_file() else {}
    events = read_events(out / "events.jsonl")
    complete = [e for e in events
                if e["event"] in ("exploration_complete", "exploration_stalled")]
    sim_end = float(truth.get("sim_time_s", resolved.timeout_s))
    outcome = str(truth.get("finished") or ("complete" if complete else "timeout"))
    timed_out = not complete and outcome != "no_manager"
    takeovers = list(truth.get("takeovers", ()))  # as the world saw them (exact sim time)
    exploration_time = float(complete[0]["sim_time"]) if complete else resolved.timeout_s
    employed: dict[str, set[str]] = {"planner": set(), "explorer": set()}
    first_explorers: list[str] = []
    for e in events:
        if e["event"] != "roles":
            continue
        held = json.loads(e.get("detail") or "{}").get("roles", {})
        for robot, tasks in held.items():
            for t in tasks:
                if t in employed:
                    employed[t].add(robot)
        if not first_explorers:
            first_explorers = sorted(r for r, tasks in held.items() if "explorer" in tasks)
    failures = [
        {"robot": e["robot"], "kind": e["cause"], "sim_time_s": e["sim_time"]}
        for e in events
        if e["event"] == "failure_detected"
    ]
    realloc_rounds = reallocation_rounds(
        e["sim_time"] for e in events if e["event"] == "reallocation"
    )
    lb = lower_bound_s(world, team, first_explorers)
    return {
        "scenario": resolved.name,
        "seed": resolved.seed,
        "exploration_time_s": round(exploration_time, 3),
        "mapped_area_m2": mapped_area_m2(out, world),
        "explored_area_m2": round(float(truth.get("seen_m2", 0.0)), 3),
        "explorable_area_m2": round(world.explorable_area_m2, 3),
        "explored_fraction": round(float(truth.get("coverage", 0.0)), 6),
        "timed_out": timed_out,
        "outcome": outcome,
        **({"ended_because": truth["ended_because"]} if truth.get("ended_because") else {}),
        "takeovers": takeovers,
        "history": check_run(out).as_dict(),
        "workers_employed": {k: len(v) for k, v in employed.items()},
        "workers_employed_names": {k: sorted(v) for k, v in employed.items()},
        "failures_injected": injected,
        "failures_detected": failures,
        "reallocations": realloc_rounds,
        "reallocation_changes": sum(1 for e in events if e["event"] == "reallocation"),
        "tr_feedback": resolved.tr_feedback,
        "task_score_feedback": resolved.task_score_feedback,
        "policy": resolved.policy,
        "task_scores": resolved.task_scores,
        "lower_bound_s": round(lb, 3) if math.isfinite(lb) else None,
        "time_over_lower_bound": round(exploration_time / lb, 4)
        if lb and math.isfinite(lb)
        else None,
        "steps": truth.get("steps"),
        "timing": {
            "setup_wall_s": round(setup_s, 3),
            "run_wall_s": round(wall_run_s, 3),
            "sim_s": round(sim_end, 3),
            "sim_seconds_per_wall_second": round(sim_end / wall_run_s, 1)
            if wall_run_s > 0
            else None,
        },
    }


def render_map(out: Path, world: World, results: dict[str, Any]) -> None:
    """``OUT/map.png``: the manager's final map (else ground-truth seen area), trails, failures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rgb = np.full((*world.occupied.shape, 3), 0.78)  # unknown: grey
    truth = out / "truth.npz"
    trails: dict[str, np.ndarray] = {}
    seen = np.zeros(world.occupied.shape, dtype=bool)
    if truth.is_file():
        with np.load(truth) as z:
            seen = z["seen"]
            trails = {k[len("trail_") :]: z[k] for k in z.files if k.startswith("trail_")}
    gmap = out / "global_map.npy"
    if gmap.is_file():
        states = np.load(gmap)
        rgb[states == 0] = 1.0
        rgb[states == 100] = 0.1
    else:
        rgb[seen & ~world.occupied] = 1.0
        rgb[seen & world.occupied] = 0.1
    rgb[world.bog & (rgb[..., 0] > 0.9)] = (0.85, 0.75, 0.55)
    h, w = world.occupied.shape
    ext = (0, w * world.cell_size, h * world.cell_size, 0)
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    ax.imshow(rgb, extent=ext, interpolation="nearest")
    colours = plt.get_cmap("tab10")
    for i, (name, tr) in enumerate(sorted(trails.items())):
        if len(tr) < 2:
            continue
        ax.plot(tr[:, 1], tr[:, 2], lw=0.8, color=colours(i % 10), label=name)
    for f in results.get("failures_detected", []):
        path = trails.get(f["robot"])
        if path is None or not len(path):
            continue
        # Where the robot was when the manager detected the failure.
        at = np.searchsorted(path[:, 0], f["sim_time_s"], side="right") - 1
        k = int(np.clip(at, 0, len(path) - 1))
        ax.plot(path[k, 1], path[k, 2], "x", ms=10, mew=2, color="red")
        ax.annotate(
            f"{f['robot']} {f['kind']} {f['sim_time_s']:.0f} s",
            (path[k, 1], path[k, 2]),
            color="red",
            fontsize=8,
            xytext=(4, 4),
            textcoords="offset points",
        )
    # (a stalled run's map said "complete" until chaos drew one)
    outcome = results.get("outcome") or ("timeout" if results["timed_out"] else "complete")
    status = {"timeout": "timed out", "no_manager": "ended without a manager"}.get(outcome,
                                                                                   outcome)
    ax.set_title(
        f"{results['scenario']} seed {results['seed']}: {status} at "
        f"{results['exploration_time_s']:.0f} s, "
        f"{100 * results['explored_fraction']:.1f} % explored"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "map.png")
    plt.close(fig)


def run_sync(opts: RunOptions) -> dict[str, Any]:
    try:
        return evloop.run(run_scenario(opts))
    except* DeployError as group:
        raise RunError(str(group.exceptions[0])) from None
