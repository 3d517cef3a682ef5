"""``fcoord watch``: a live terminal view of a running ``deploy``, ``run`` or ``demo``; and
the glue that lets ``fcoord demo --watch`` show the same view in its own terminal.

The view only listens (:class:`deploy.observe.Observer`: the operator's credentials, the
team's health, maps, events and world status over Zenoh); it sends the team nothing but
the health queries any ``fcoord status`` sends, so attaching and detaching (Ctrl-C) leave
the run as it was.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from deploy.argtypes import CliError, positive
from deploy.launcher import DeployError, pid_alive
from deploy.observe import EVENTS_KEPT

if TYPE_CHECKING:
    from rich.console import Console

    from deploy.driver import RunOptions
    from deploy.observe import Observer, TeamView
    from protocol.messages import Event

ONCE_WIDTH = 110  # columns of a frame printed to a file or a pipe


def register(sub: Any, bench_sub: Any) -> None:
    del bench_sub
    p = sub.add_parser(
        "watch",
        help="a live terminal view of a running deploy, run or demo",
        description="Attach to the run in DIR (started by `fcoord deploy`, `run` or `demo`) "
        "and show, live: every robot's tier, role, health, task and TES/OTES/TS as the "
        "manager reports them and its pose as the world does; the explored share of the "
        "manager's map; the event feed (failures detected, reallocations, takeovers; "
        "newest last); and a coarse map with the robots and their trails.  It only "
        "listens (and asks the manager for its health table, as `fcoord status` does): "
        "Ctrl-C detaches (exit 0) and the run goes on.  It says when the run ends (with "
        "its outcome) or its manager is gone, and leaves when the run ends or stops.",
    )
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR",
                   help="the run directory (it holds agents.json while the run is up)")
    p.add_argument("--once", action="store_true",
                   help="print one frame to standard output and exit (for scripts): exit 1 "
                   "if the manager's health table did not arrive within --wait")
    p.add_argument("--wait", type=positive(float), default=5.0, metavar="S",
                   help="with --once: wall seconds to wait for the health table, the map "
                   "and the world's status (default 5)")
    p.add_argument("--events", type=int, default=10, metavar="N",
                   help="events shown, newest last (default 10)")
    p.add_argument("--width", type=positive(int), metavar="COLUMNS",
                   help=f"frame width (default: the terminal's; {ONCE_WIDTH} when standard "
                   "output is not a terminal)")
    p.set_defaults(func=cmd_watch)


def console_for(width: int | None = None) -> Console:
    from rich.console import Console

    probe = Console()
    if width is None and not probe.is_terminal:
        width = ONCE_WIDTH
    return Console(width=width) if width is not None else probe


def cmd_watch(args: argparse.Namespace) -> int:
    if args.events < 0:
        raise CliError(f"--events must be >= 0, got {args.events}")
    try:
        return asyncio.run(watch(args.run_dir, once=args.once, wait_s=args.wait,
                                 events=args.events, console=console_for(args.width)))  # fmt: skip
    except* DeployError as group:
        raise CliError(str(group.exceptions[0])) from None


def _launcher_gone(run_dir: Path) -> str:
    """Why the run is no longer there ("" while its launcher lives)."""
    try:
        pid = int(json.loads((run_dir / "agents.json").read_text(encoding="utf-8"))
                  ["launcher_pid"])  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError):
        return f"the run stopped ({run_dir / 'agents.json'} is gone)"
    return "" if pid_alive(pid) else f"the run stopped (its launcher, pid {pid}, is gone)"


async def settle(observer: Observer, wait_s: float, grace_s: float = 2.0) -> bool:
    """Wait until the view holds two health tables (the first query after subscribing can
    race the routes to the active manager and hear only a standby), the map and the world's
    status, at most ``wait_s``; once a table is in, at most ``grace_s`` more for the rest.
    True if the health table arrived."""
    tables = 0

    def count(kind: str, view: TeamView, message: object) -> None:
        nonlocal tables
        tables += kind == "health"

    observer.listeners.append(count)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    try:
        while loop.time() < deadline:
            v = observer.view
            if v.health_answered:
                if tables >= 2 and v.grid is not None and v.world is not None:
                    break
                deadline = min(deadline, loop.time() + grace_s)
                grace_s = float("inf")  # (the grace starts once)
            await asyncio.sleep(0.05)
    finally:
        observer.listeners.remove(count)
    return observer.view.health_answered


def backfill(view: TeamView, path: Path) -> int:
    """Put the events the manager wrote to ``RUN/events.jsonl`` before this watch attached
    ahead of the ones heard live (the file's lines first, then live ones the file did not
    yet hold), so a view attached mid-run shows what happened before.  Lines that are not
    manager events (the launcher's supervisor lines) are skipped.  Returns how many were
    added."""
    from pydantic import ValidationError

    from protocol.messages import Event

    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return 0
    older: list[Event] = []
    for line in lines:
        try:
            older.append(Event.model_validate_json(line))
        except ValidationError:
            continue
    seen = {_event_key(e) for e in older}
    view.events[:] = (older + [e for e in view.events if _event_key(e) not in seen])[-EVENTS_KEPT:]
    return len(older)


def _event_key(e: Event) -> tuple[object, ...]:
    return (e.sender, e.event, e.robot, e.cause, e.sim_time, e.term, e.detail)


async def watch(run_dir: Path, *, once: bool, wait_s: float, events: int,
                console: Console) -> int:  # fmt: skip
    from deploy.observe import Observer
    from deploy.watch import live_view, render

    async with Observer.for_run(run_dir) as obs:
        backfill(obs.view, run_dir / "events.jsonl")  # (after subscribing: no gap)
        if once:
            heard = await settle(obs, wait_s)
            console.print(render(obs.view, events=events, width=console.width))
            if not heard:
                print(f"fcoord watch: warning: the manager did not answer within {wait_s:g} s",
                      file=sys.stderr)  # fmt: skip
                return 1
            return 0
        print(f"fcoord watch: attached to {run_dir} (Ctrl-C detaches; the run goes on)",
              file=sys.stderr, flush=True)  # fmt: skip
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            why = await live_view(obs, console, stop=stop, events=events,
                                  gone=lambda: _launcher_gone(run_dir))  # fmt: skip
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
    print(f"fcoord watch: {why}", file=sys.stderr)
    return 0


# --- fcoord demo --watch ------------------------------------------------------------------------
async def _attach(run_dir: Path, run: asyncio.Task[Any], since: float) -> Observer | None:
    """The observer of the run being set up in ``run_dir`` once its agents.json is there
    (written after ``since``: not one an earlier run left) and its manager answers, or
    None if the run ended first.

    (Waiting for the manager's first answer works around the observer's health poll,
    which ends for good at the first query nobody answers — as during a team's start.)"""
    import zenoh

    from deploy.launcher import load_run
    from deploy.observe import Observer
    from deploy.operator import Operator, OperatorError

    path = run_dir / "agents.json"
    while not run.done():
        try:
            if path.stat().st_mtime >= since:
                doc = load_run(run_dir)
                async with Operator(doc["router"], doc["team_id"], doc["auth"],
                                    doc["signing"]) as op:  # fmt: skip
                    while not run.done():
                        with contextlib.suppress(OperatorError):
                            await op.health(within=1.0)
                            return Observer.for_run(run_dir)
                        await asyncio.sleep(0.2)
                return None
        except (OSError, DeployError, zenoh.ZError):
            pass  # not written yet, or half set up: look again
        await asyncio.sleep(0.2)
    return None


async def run_watched(opts: RunOptions, console: Console) -> dict[str, Any]:
    """Run a scenario (:func:`deploy.driver.run_scenario`) with the live view in
    ``console`` while the team is up; returns the run's results.  The view is a guest: if
    it fails, it says so and the run goes on without it."""
    from deploy.driver import run_scenario
    from deploy.watch import live_view

    since = time.time() - 1.0  # (file times are coarse on some file systems)
    run = asyncio.create_task(run_scenario(opts))
    stop = asyncio.Event()
    run.add_done_callback(lambda _: stop.set())
    console.print("setting up the team…", style="dim")
    try:
        observer = await _attach(opts.out, run, since)
        if observer is not None:
            async with observer as obs:
                backfill(obs.view, opts.out / "events.jsonl")
                why = await live_view(obs, console, stop=stop)
            if why != "detached":
                console.print(f"{why}; writing the results…")
    except Exception as exc:  # the view must never cost the run
        console.print(f"warning: the live view stopped: {type(exc).__name__}: {exc}")
    return await run
