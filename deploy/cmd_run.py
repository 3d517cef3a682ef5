"""Scenario sub-commands: run, scenario show, world-side fault injection, bench team."""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple, TextIO

from deploy.argtypes import cpu_list, share
from deploy.cli import CliError
from deploy.driver import RunError, RunOptions, run_sync
from deploy.scenario import (
    Scenario,
    ScenarioError,
    default_scenario,
    default_scenario_text,
    load_scenario,
)
from deploy.viz.flags import add_viz_flags


def _speed(text: str) -> float | str:
    from worldsim.pacing import parse_speed

    try:
        return parse_speed(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: Any, bench_sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario to its end (complete, stalled or timeout) and write its results",
        description="Run a scenario (default: the embedded one) and write OUT/results.json, "
        "OUT/map.png, OUT/events.jsonl, the manager's final map as OUT/global_map.npy and as "
        "a ROS map_server pair OUT/global_map.pgm + .yaml (-1 unknown → 205, 0 free → 254, "
        "100 occupied → 0; trinary), and the recording OUT/run.mcap (unless --no-record).",
    )
    p.add_argument("scenario", nargs="?", type=Path, help="scenario file (TOML)")
    p.add_argument("--seed", type=int, help="world and failure draw seed (default: the scenario's)")
    _add_hosting(p)
    p.add_argument(
        "--speed",
        type=_speed,
        help="'max' or sim seconds per wall second (default: the scenario's)",
    )
    p.add_argument("--out", type=Path,
                   help="output directory (default: a new temporary one); a previous run's "
                        "history/, acked/ and events.jsonl there are removed first, its "
                        "other files overwritten")
    p.add_argument("--timeout", type=float, help="override the scenario's timeout (sim seconds)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--scan-cache",
        type=Path,
        metavar="DIR",
        help="keep the world's line-scan table in DIR and reuse it for the same world "
        "(experiments pass one; about 26 MB per 38.4 m world)",
    )
    p.add_argument(
        "--no-map",
        action="store_true",
        help="do not draw OUT/map.png nor the world's picture OUT/world/world.png "
        "(experiments: drawing costs a matplotlib import and ~30 ms)",
    )
    p.add_argument(
        "--drop-mail",
        type=share,
        default=0.0,
        metavar="P",
        help="test hook: every robot loses this share of its mail at sending, drawn from "
        "the seed; the superstep protocol asks for it again, so results do not change",
    )
    p.add_argument("--insecure", action="store_true",
                   help="no per-run credentials and router access control (by default the "
                   "run directory gets RUN/secrets/: every agent authenticates and may "
                   "publish only under its own keys)")
    p.add_argument("--world", type=Path, metavar="FILE",
                   help="explore this world instead of the scenario's: a .map, a map_server "
                   ".yaml (e.g. a run's global_map.yaml) or a recorded run.mcap (its final "
                   "map; unknown cells are blocked)")  # fmt: skip
    add_viz_flags(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "demo",
        help="the embedded default scenario, paced to about 2 minutes, with progress",
        description="Run the embedded default scenario (1 planner, 3 explorers and spares on a "
        "generated 10 %% obstacle, 5 %% bog world, with a scripted poor performer, a partial "
        "failure and a kill), one process per robot, paced to finish in about --minutes, "
        "showing explored %%, failures and reallocations; writes a run directory.",
    )
    p.add_argument("--minutes", type=float, default=2.0, help="target wall time (default 2)")
    p.add_argument("--speed", type=_speed, help="override the pacing ('max' or sim s per wall s)")
    p.add_argument("--out", type=Path, help="run directory (default: ./runs/demo-<time>)")
    p.add_argument("--watch", action="store_true",
                   help="show the live view of `fcoord watch` in this terminal instead of "
                   "the progress line (Ctrl-C stops the demo, as without it)")
    _add_hosting(p)
    p.add_argument("--insecure", action="store_true",
                   help="no per-run credentials and router access control (by default the "
                   "run directory gets RUN/secrets/: every agent authenticates and may "
                   "publish only under its own keys)")
    add_viz_flags(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("scenario", help="scenario files")
    ssub = p.add_subparsers(dest="scenario_cmd", metavar="CMD", required=True)
    q = ssub.add_parser("show", help="print the embedded default scenario (a starting point)")
    q.set_defaults(func=cmd_scenario_show)
    q = ssub.add_parser("check", help="validate a scenario file")
    q.add_argument("file", type=Path)
    q.set_defaults(func=cmd_scenario_check)

    b = bench_sub.add_parser(
        "team",
        help="sim seconds per wall second of a live team",
        description="Run the default scenario without its scripted failures (1 planner, 3 "
        "explorers and spares, 38.4 m world) at full speed to completion and print one JSON "
        "object: sim_seconds_per_wall_second (the goal is 1000), supersteps, releases, "
        "set-up wall seconds (the kernels are loaded from numba's cache there), the wall "
        "seconds spent waiting for released robots and in physics, the robots' own split "
        "(brains, mail, messaging), the floor: Zenoh's round trip through a router, "
        "measured after the run, times the supersteps, and superstep_hops: the supersteps "
        "that released one robot split hop by hop (tick out, in transit, the robot's "
        "queue, thread hops, brain, publishing, the Done's transit, the world's commands "
        "and physics; medians in µs, from trace points every process of the run writes), "
        "those that released several split along the robot answering last, and cpu: each "
        "process's CPU seconds over the supersteps and its wait for a core (from /proc), "
        "with the rate the cores allow for that much work (cores_bound_sim_s_per_wall_s) "
        "and each process's CPU split between its Python and Zenoh's own threads "
        "(core_s_by_thread).",
    )
    _add_hosting(b)
    b.add_argument(
        "--timeout", type=float, default=3000.0, help="sim seconds to run at most (default 3000)"
    )
    b.add_argument("--seed", type=int, default=1, help="world seed (default 1)")
    b.add_argument("--insecure", action="store_true",
                   help="without per-run credentials, router access control and signed "
                   "messages (what security costs; by default the team runs as the demo)")
    b.add_argument("--cpus", type=cpu_list, metavar="LIST",
                   help="run the team on these CPUs only, as taskset -c takes them (0, 0,1, "
                   "0-3; default: every CPU this process may use): how the rate and the cpu "
                   "block's bound change with the cores")  # fmt: skip
    b.add_argument("--json", action="store_true", help="print JSON (the default)")
    b.set_defaults(func=cmd_bench_team)




def _add_hosting(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--hosting",
        choices=("processes", "tasks"),
        default="processes",
        help="one OS process per robot (default) or one asyncio task per robot",
    )


def _check_timeout(timeout: float) -> None:
    if not (timeout > 0 and math.isfinite(timeout)):
        raise CliError(f"--timeout must be > 0 sim seconds, got {timeout}")


def _load(path: Path | None) -> tuple[Scenario, Path | None]:
    try:
        if path is None:
            return default_scenario(), None
        return load_scenario(path), path.resolve().parent
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc


class ProgressLine:
    """The run's progress on standard error: on a terminal one line redrawn in place; in a
    pipe, a file or a CI log, a line each ``every_s`` sim seconds and at every scripted
    failure's moment, so that a captured log reads line by line."""

    def __init__(self, stream: TextIO | None = None, every_s: float = 50.0) -> None:
        self.stream = stream or sys.stderr
        # (deploy.progress.wanted says the same, but importing it brings rich: 28 ms more
        # at every fcoord run's start)
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._next = 0.0

    def __call__(self, p: dict[str, Any]) -> None:
        cov = p.get("coverage")
        cov_s = f"{100 * cov:5.1f} %" if isinstance(cov, float) else "   ?  "
        line = (f"  sim {p['sim_time_s']:8.1f} s   explored {cov_s}   failures {p['failures']}"
                f"   reallocations {p['reallocations']}   ")  # fmt: skip
        if self.tty:
            self.stream.write("\r" + line)
        elif p.get("at_breakpoint") or p["sim_time_s"] >= self._next:
            self._next = (p["sim_time_s"] // self.every_s + 1) * self.every_s
            self.stream.write(line.rstrip() + "\n")
        else:
            return
        self.stream.flush()

    def end(self) -> None:
        """After the run: end the line drawn in place (a log's lines are ended already)."""
        if self.tty:
            self.stream.write("\n")


def _with_world(scenario: Scenario, world: Path | None) -> Scenario:
    """``--world FILE``: the scenario with that world file (absolute, so that it does not
    depend on where the scenario lives)."""
    if world is None:
        return scenario
    if not world.is_file():
        raise CliError(f"--world: no such file: {world}")
    if world.suffix.lower() not in (".map", ".yaml", ".yml", ".mcap"):
        raise CliError(f"--world: expected a .map, .yaml or .mcap file, got {world}")
    section = scenario.world.model_copy(update={"file": str(world.resolve())})
    return scenario.model_copy(update={"world": section})


def cmd_run(args: argparse.Namespace) -> int:
    scenario, base = _load(args.scenario)
    scenario = _with_world(scenario, args.world)
    if args.timeout is not None:
        _check_timeout(args.timeout)
        scenario = scenario.model_copy(
            update={"run": scenario.run.model_copy(update={"timeout_s": args.timeout})}
        )
    out = args.out or Path(tempfile.mkdtemp(prefix="fcoord-run-"))
    seed = args.seed if args.seed is not None else scenario.seed
    progress = None if args.quiet else ProgressLine()
    opts = RunOptions(
        scenario=scenario,
        out=out,
        seed=seed,
        base_dir=base,
        hosting=args.hosting,
        speed=args.speed,
        progress=progress,
        scan_cache=args.scan_cache,
        draw_map=not args.no_map,
        drop_mail=args.drop_mail,
        secure=not args.insecure,
        record=not args.no_record,
        foxglove=args.foxglove,
    )
    t0 = time.monotonic()
    try:
        results = run_sync(opts)
    except RunError as exc:
        raise CliError(f"{exc} (run directory: {out})") from exc
    if progress is not None:
        progress.end()
    _summary(results, out, time.monotonic() - t0)
    return 1 if results.get("outcome") == "no_manager" else 0


def _summary(r: dict[str, Any], out: Path, wall: float) -> None:
    if r.get("outcome") == "no_manager":
        print(
            f"{r['scenario']} (seed {r['seed']}): ENDED at {r['timing']['sim_s']:.1f} sim s: "
            f"{r.get('ended_because', 'no manager')}; explored {r['explored_area_m2']:.1f} m² "
            f"({100 * r['explored_fraction']:.1f} %)"
        )
    else:
        status = ("TIMED OUT" if r["timed_out"] else
                  "STALLED (open local worlds nobody explores)"
                  if r.get("outcome") == "stalled" else "complete")  # fmt: skip
        mapped = r.get("mapped_area_m2")
        team_map = f"; the team's map holds {mapped:.1f} m²" if mapped is not None else ""
        print(
            f"{r['scenario']} (seed {r['seed']}): {status} at "
            f"{r['exploration_time_s']:.1f} sim s, explored {r['explored_area_m2']:.1f} m² "
            f"({100 * r['explored_fraction']:.1f} %){team_map}"
        )
    emp = r["workers_employed"]
    print(
        f"  workers employed: {emp.get('planner', 0)} planner(s), "
        f"{emp.get('explorer', 0)} explorer(s)"
    )
    for f in r["failures_detected"]:
        print(f"  detected {f['kind']} of {f['robot']} at {f['sim_time_s']:.1f} s")
    for t in r.get("takeovers", ()):
        print(f"  {t['manager']} took over from {t['from']} at {t['sim_time_s']:.1f} s "
              f"(epoch {t['epoch']})")  # fmt: skip
    h = r.get("history")
    if h and (r.get("takeovers") or h["acked_cells_lost"] or h["split_brain"]):
        print(f"  history: {h['acked_cells']} cells acknowledged, {h['acked_cells_lost']} lost; "
              f"split brain {h['split_brain']}")  # fmt: skip
    print(f"  reallocations: {r['reallocations']}")
    t = r["timing"]
    print(
        f"  wall {wall:.1f} s (setup {t['setup_wall_s']:.1f} s), "
        f"{t['sim_seconds_per_wall_second']} sim s per wall s"
    )
    drawn = f"  map: {out / 'map.png'}" if (out / "map.png").is_file() else ""
    print(f"  results: {out / 'results.json'}{drawn}  events: {out / 'events.jsonl'}")
    seen = [f"{out / name}" for name in ("global_map.yaml", "run.mcap") if (out / name).is_file()]
    if seen:
        print(f"  map_server map and recording: {'  '.join(seen)}")


def demo_speed(scenario: Scenario, minutes: float) -> float:
    """Pacing for the demo: the expected exploration time (7 × the lower bound of the
    default team's initial explorers: the default scenario completes at 1 027 s against a
    bound of 149 s) over the target."""
    from agents.coordination import devolve, select_manager
    from deploy.driver import lower_bound_s, make_world
    from deploy.scenario import resolve_team

    with tempfile.TemporaryDirectory() as tmp:
        _, team = resolve_team(scenario, None, Path(tmp))
    world = make_world(scenario, scenario.seed, None)
    alloc = devolve(team, exclude=[select_manager(team)])
    lb = lower_bound_s(world, team, list(alloc.assignment.get("explorer", ())))
    return max(1.0, round(7.0 * lb / (60.0 * minutes), 1))


def cmd_demo(args: argparse.Namespace) -> int:
    if not args.minutes > 0:
        raise CliError(f"--minutes must be > 0, got {args.minutes}")
    scenario = default_scenario()
    speed = args.speed if args.speed is not None else demo_speed(scenario, args.minutes)
    out = args.out or Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    print(
        f"fcoord demo: {scenario.name} scenario, seed {scenario.seed}, speed {speed} sim s per "
        f"wall s, {args.hosting}; run directory {out}"
    )
    for f in scenario.failures:
        extra = (
            f" x{f.factor}"
            if f.kind == "poor_performance"
            else (f" ({f.mode})" if f.kind == "partial_failure" else " (SIGKILL)")
        )
        print(f"  scripted: {f.kind}{extra} of {f.robot} at {f.at_s:.0f} s")
    sys.stdout.flush()  # (before the progress lines on standard error)
    progress = None if args.watch else ProgressLine()
    opts = RunOptions(
        scenario=scenario,
        out=out,
        seed=scenario.seed,
        hosting=args.hosting,
        speed=speed,
        progress=progress,
        secure=not args.insecure,
        record=not args.no_record,
        foxglove=args.foxglove,
    )
    t0 = time.monotonic()
    try:
        results = _run_watched(opts) if args.watch else run_sync(opts)
    except RunError as exc:
        raise CliError(f"{exc} (run directory: {out})") from exc
    if progress is not None:
        progress.end()
    _summary(results, out, time.monotonic() - t0)
    return 0


def _run_watched(opts: RunOptions) -> dict[str, Any]:
    from deploy import evloop
    from deploy.cmd_watch import console_for, run_watched
    from deploy.launcher import DeployError

    try:
        return evloop.run(run_watched(opts, console_for()))
    except* DeployError as group:
        raise RunError(str(group.exceptions[0])) from None


def cmd_scenario_show(args: argparse.Namespace) -> int:
    print(default_scenario_text(), end="")
    return 0


def cmd_scenario_check(args: argparse.Namespace) -> int:
    scenario, _ = _load(args.file)
    print(f"{args.file}: ok ({scenario.name}, {len(scenario.failures)} scheduled failure(s))")
    return 0


_STEPPED = re.compile(
    r"(\S+): stepped (\d+) releases: ([0-9.]+) s wall in the brain, ([0-9.]+) s tick to done, "
    r"([0-9.]+) s waiting for mail, (\d+) steps in the thread"
)


class AgentWalls(NamedTuple):
    """One agent's stepper summary (:data:`protocol.runtime.stepping.STEP_SUMMARY`)."""

    releases: int
    brain_s: float  # wall seconds in the brain
    release_s: float  # tick to Done published
    mail_s: float  # of which waiting for mail
    threaded: int  # steps taken in the worker thread


def _agent_walls(logs: Path) -> dict[str, AgentWalls]:
    """Per agent, its :class:`AgentWalls` from the line its stepper logs as it stops
    (agents hosted as processes log to ``logs/``)."""
    out: dict[str, AgentWalls] = {}
    for path in sorted(logs.glob("*.log")) if logs.is_dir() else []:
        for m in _STEPPED.finditer(path.read_text(encoding="utf-8", errors="replace")):
            out[m.group(1)] = AgentWalls(int(m.group(2)), float(m.group(3)),
                                         float(m.group(4)), float(m.group(5)),
                                         int(m.group(6)))  # fmt: skip
    return out


def cmd_bench_team(args: argparse.Namespace) -> int:
    _check_timeout(args.timeout)
    scenario = default_scenario().model_copy(update={"failures": ()})
    scenario = scenario.model_copy(
        update={"run": scenario.run.model_copy(update={"timeout_s": args.timeout, "speed": "max"})}
    )
    tmp = Path(tempfile.mkdtemp(prefix="fcoord-bench-team-"))
    opts = RunOptions(scenario=scenario, out=tmp, seed=args.seed, hosting=args.hosting,
                      record=False, secure=not args.insecure)  # (no observer either)
    from deploy import cpu
    from deploy.hops import read_points, superstep_hops
    from protocol.runtime import trace

    # Every process of the run (forked after this, or tasks here) writes its trace points
    # there: the hops of each superstep (deploy.hops).
    os.environ[trace.ENV] = str(tmp / "trace")
    # and the CPU each process of the run uses, against what the machine's cores allow
    sampler = cpu.CpuSampler(logs=tmp / "logs").start() if cpu.available() else None
    allowed = os.sched_getaffinity(0)
    if args.cpus is not None:  # every process of the run is started after this: inherited
        os.sched_setaffinity(0, args.cpus)
    try:
        r = run_sync(opts)
    except RunError as exc:  # its message may name a log in the run directory: keep it
        raise CliError(f"{exc} (run directory kept: {tmp})") from exc
    finally:
        os.sched_setaffinity(0, allowed)
        if sampler is not None:
            sampler.stop()
        del os.environ[trace.ENV]
        trace.reset()
    truth = json.loads((tmp / "truth.json").read_text(encoding="utf-8"))
    agents = _agent_walls(tmp / "logs")
    points = read_points(tmp / "trace")  # (read once: the hops and the CPU window)
    hops = superstep_hops(points)
    window = cpu.trace_window(points)
    cpu_use: dict[str, Any] | None = None
    if sampler is not None and window is not None:
        threads = cpu.thread_use(sampler.samples, *window)  # (interpolated once, for both)
        cpu_use = cpu.summary(cpu.by_process(threads), sampler.labels,
                              (window[1] - window[0]) / 1e9, r["timing"]["sim_s"],
                              len(args.cpus or allowed),
                              cpu.use_by_kind(threads, sampler.kinds))  # fmt: skip
        cpu_use["sampler_cpu_s"] = round(sampler.sampler_cpu_s, 3)
    secure = (tmp / "secrets").is_dir()  # what the run did: it made credentials
    shutil.rmtree(tmp, ignore_errors=True)
    from deploy.machine import python_loop_s
    from deploy.roundtrip import RoundTripError, measure

    loop_s = python_loop_s()  # after the run, as the round trip
    try:  # the floor: one release is at least one round trip through the router
        rtt: dict[str, Any] | None = measure(500)
    except RoundTripError as exc:
        print(f"warning: Zenoh round trip not measured: {exc}", file=sys.stderr)
        rtt = None
    brain = sum(a.brain_s for a in agents.values())
    release = sum(a.release_s for a in agents.values())
    mail = sum(a.mail_s for a in agents.values())
    print(
        json.dumps(
            {
                "hosting": args.hosting,
                "secure": secure,
                "sim_seconds_per_wall_second": r["timing"]["sim_seconds_per_wall_second"],
                "sim_s": r["timing"]["sim_s"],
                "run_wall_s": r["timing"]["run_wall_s"],
                "setup_wall_s": r["timing"]["setup_wall_s"],
                "steps": r["steps"],
                # where the run's wall time went: waiting for the released robots (their
                # brains and the round trips) and the world's physics and sensing
                "releases": truth["releases"],
                "resent_releases": truth["resent_releases"],  # unanswered within 0.2 s+
                "watch_wakes": truth["watch_wakes"],
                "wall_release_s": truth["wall_release_s"],
                "wall_physics_s": truth["wall_physics_s"],
                # the robots' own account (summed over agents, which step in parallel): wall
                # seconds in their brains' steps, and from a release's tick to its Done
                # published (the brain plus mail, thread hop, codec and publishing), and of
                # that the wait for the mails the tick counts
                "agents_brain_wall_s": round(brain, 3),
                "agents_release_wall_s": round(release, 3),
                "agents_mail_wait_s": round(mail, 3),
                # the rest of the robots' side of a release: the hop to the brain's thread,
                # encoding, signing and publishing (and, for the manager, the standby hold)
                "agents_messaging_wall_s": round(release - brain - mail, 3),
                # Zenoh's round trip through a router here (this process → router process
                # → an echo process → back, 64 bytes), and that times the supersteps
                "zenoh_round_trip_ms": rtt["median_ms"] if rtt else None,
                "zenoh_round_trip_p90_ms": rtt["p90_ms"] if rtt else None,
                "zenoh_floor_s": round(r["steps"] * rtt["median_ms"] / 1e3, 3) if rtt else None,
                # (threaded_steps: steps its brain took in the worker thread, the first
                # and any after one of 20 ms or more; see Stepper.in_thread)
                "agents": {n: {"releases": a.releases, "brain_wall_s": a.brain_s,
                               "release_wall_s": a.release_s, "mail_wait_s": a.mail_s,
                               "threaded_steps": a.threaded}
                           for n, a in sorted(agents.items())},
                # the supersteps that released one robot, split hop by hop (deploy.hops:
                # medians in µs, from trace points on the machine's monotonic clock)
                "superstep_hops": hops,
                # every process's CPU over the supersteps and its wait for a core
                # (deploy.cpu), and the rate the machine's cores allow for that much work
                # (None where /proc has no per-thread schedstat)
                "cpu": cpu_use,
                "explored_fraction": r["explored_fraction"],
                "timed_out": r["timed_out"],
                # this machine's speed at a fixed piece of Python (deploy.machine), to tell a
                # slower day from a slower change when comparing runs
                "machine_python_loop_s": loop_s,
                "goal": 1000,
            }
        )
    )
    return 0
