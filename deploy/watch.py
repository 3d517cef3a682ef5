"""The live terminal view of a team (``fcoord watch``, ``fcoord demo --watch``).

Two halves, kept apart as the rest of the project keeps its cores from its I/O:

* **Render** — pure functions from a :class:`~deploy.observe.TeamView` to rich
  renderables: :func:`render` (the whole frame) built from :func:`status_lines`,
  :func:`robots_table`, :func:`explored_bar`, :func:`event_feed` and :func:`coarse_map`.
  They read the view and nothing else (no clock, no Zenoh), so a test renders a
  hand-built view into a recording console.
* **Live** — :func:`live_view` redraws an :class:`~deploy.observe.Observer`'s view in a
  rich ``Live`` on the event loop (never from rich's refresh thread: the observer mutates
  the view on the loop, so it is read only there), at most ``fps`` times a second and at
  once when something arrives, until the run ends, the caller's ``stop`` is set
  (Ctrl-C) or the caller's ``gone`` check says the run is no longer there.

The coarse map follows the world's frame (``worldsim.world``): row 0 at the top, ``x``
along the columns, ``y`` down the rows, cells of ``view.resolution`` metres.  Terminal
characters are about twice as tall as wide, so one character covers a block of cells
twice as tall as it is wide and a square world looks square.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    from deploy.observe import Observer, RobotView, TeamView
    from protocol.messages import Event

__all__ = [
    "HEALTH_STYLE",
    "coarse_map",
    "event_feed",
    "explored_bar",
    "explored_share",
    "live_view",
    "markers",
    "render",
    "robots_table",
    "status_lines",
]

HEALTH_STYLE = {"alive": "green", "suspect": "yellow", "failed": "bold red", "unknown": "dim"}
TIER_ORDER = {"grandmother": 0, "mother": 1, "daughter": 2}
MARKS = "123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"

# The feed shows what a person watches for; the manager's bookkeeping ("alive" at start,
# "roles" with its JSON) and a late pulse ("suspect", then "recovered": on a loaded
# machine, many a minute; the health column shows them while they last) stay in
# RUN/events.jsonl.  event → (label, style).
FEED: dict[str, tuple[str, str]] = {
    "failure_detected": ("FAILURE", "bold red"),
    "complete_failure": ("CF", "bold red"),
    "manager_failed": ("MANAGER LOST", "bold red"),
    "reallocation": ("realloc", "cyan"),
    "takeover": ("TAKEOVER", "bold magenta"),
    "step_down": ("step down", "magenta"),
    "readmitted": ("readmitted", "green"),
    "devolved": ("devolved", "blue"),
    "handover": ("handover", "blue"),
    "manager": ("manager", "blue"),
    "exploration_complete": ("COMPLETE", "bold green"),
    "exploration_stalled": ("STALLED", "bold yellow"),
}
FAILURE_NAMES = {"CF": "complete failure", "PF": "partial failure", "PP": "poor performance"}
OUTCOME_STYLE = {"complete": "bold green", "stalled": "bold yellow", "timeout": "bold yellow",
                 "no_manager": "bold red"}  # fmt: skip

Grid = npt.NDArray[np.int8]


# --- what the view says ---------------------------------------------------------------------
def explored_share(view: TeamView) -> tuple[float | None, str]:
    """The explored share in [0, 1] and where it comes from: the manager's map (known area
    over the world's area) when both are known, else the world's own coverage."""
    if view.explored_m2 is not None and view.total_m2:
        share = min(1.0, max(0.0, view.explored_m2 / view.total_m2))
        return share, f"{view.explored_m2:.1f} of {view.total_m2:.1f} m² in the manager's map"
    if view.world is not None and view.world.coverage is not None:
        return view.world.coverage, "the world's coverage"
    return None, "not known yet"


def ordered(view: TeamView) -> list[RobotView]:
    """Robots by tier (grandmothers first), then by name."""
    return sorted(view.robots.values(), key=lambda r: (TIER_ORDER.get(r.tier, 9), r.name))


def markers(view: TeamView) -> dict[str, str]:
    """One character per robot for the map, in the table's order."""
    return {r.name: MARKS[i % len(MARKS)] for i, r in enumerate(ordered(view))}


# --- the parts of a frame -------------------------------------------------------------------
def status_lines(view: TeamView) -> Group:
    """The header line, and a banner when the run has ended or lost its manager."""
    manager = view.manager or "none yet"
    head = Text.assemble(
        ("fcoord watch", "bold"),
        f"  team {view.team}  manager {manager}",
        f" (epoch {view.term})" if view.manager else "",
        f"  sim {view.sim_time:.1f} s",
        f"  world {view.world.state}" if view.world is not None else "",
    )
    lines: list[RenderableType] = [head]
    if view.ended:
        lines.append(Text(f"RUN ENDED at {view.sim_time:.1f} sim s: {view.ended}",
                          style=OUTCOME_STYLE.get(view.ended, "bold")))  # fmt: skip
    elif view.manager_gone:
        lines.append(Text("MANAGER GONE: its liveliness token went away and no standby "
                          "took over", style="bold red"))  # fmt: skip
    elif not view.health_answered:
        lines.append(Text("waiting for the manager's health table…", style="dim"))
    return Group(*lines)


def _num(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _pose(r: RobotView) -> str:
    if r.x is None or r.y is None:
        return "—"
    heading = "" if r.heading is None else f" {math.degrees(r.heading) % 360:3.0f}°"
    return f"{r.x:5.1f}, {r.y:5.1f}{heading}"


def _world(world: int | None) -> str:
    return "—" if world is None else f"W{world}"


def robots_table(view: TeamView) -> Table:
    """One row per robot: map mark, name, tier, role, health (coloured), task, the local
    world it explores (by its planner's plan), TES, OTES, TS (eq 15's task score) and pose
    (metres, heading in degrees clockwise from +x)."""
    table = Table(box=None, pad_edge=False, header_style="bold", expand=False)
    for col in ("", "robot", "tier", "role", "health", "task", "world"):
        table.add_column(col, no_wrap=True)
    for col in ("TES", "OTES", "TS"):
        table.add_column(col, justify="right", no_wrap=True)
    table.add_column("pose (m)", justify="right", no_wrap=True)
    marks = markers(view)
    for r in ordered(view):
        style = HEALTH_STYLE.get(r.health, "")
        table.add_row(
            Text(marks[r.name], style=style),
            r.name,
            r.tier,
            r.role or "—",
            Text(r.health, style=style),
            r.task or "—",
            _world(view.local_world_of(r.name)),
            _num(r.tes),
            _num(r.otes),
            _num(r.ts),
            _pose(r),
        )
    return table


def explored_bar(view: TeamView, width: int = 40) -> Table:
    """``explored [████░░░] 43.1 %`` and where the figure comes from."""
    share, source = explored_share(view)
    row = Table.grid(padding=(0, 1))
    row.add_column(no_wrap=True, min_width=8)
    row.add_column(no_wrap=True, min_width=width)
    row.add_column(no_wrap=True, overflow="ellipsis")
    bar = ProgressBar(total=1.0, completed=share or 0.0, width=width)
    figure = "   ? %" if share is None else f"{100 * share:5.1f} %"
    row.add_row("explored", bar, Text.assemble((figure, "bold"), f"  ({source})"))
    return row


def feed_lines(events: Iterable[Event], limit: int) -> list[Text]:
    """The last ``limit`` lines of events worth watching, oldest first (newest last).
    Events alike but for the robot (same event, cause, detail and sim time — say every
    robot ``readmitted`` after a partition heals) share a line that names them all."""
    groups: list[tuple[Event, list[str]]] = []
    for e in events:
        if e.event not in FEED:
            continue
        if groups:
            last, robots = groups[-1]
            if (last.event, last.cause, last.detail, last.sim_time, last.term) == (
                    e.event, e.cause, e.detail, e.sim_time, e.term):  # fmt: skip
                if e.robot not in robots:
                    robots.append(e.robot)
                continue
        groups.append((e, [e.robot]))
    out = []
    for e, robots in groups[-limit:] if limit > 0 else []:
        label, style = FEED[e.event]
        line = Text(f"{e.sim_time:7.1f} s  ", style="dim")
        line.append(f"{label:<10}", style=style)
        line.append(" " + ", ".join(robots), style="bold")
        if e.event == "failure_detected":
            what = FAILURE_NAMES.get(e.cause, e.cause)
            line.append(f" {e.cause}: {what}" + (f" in {e.detail}" if e.detail else ""))
        else:
            if e.cause:
                line.append(f" ({e.cause})")
            if e.detail:
                line.append(f" {e.detail}", style="dim")
        line.no_wrap = True
        line.overflow = "ellipsis"
        out.append(line)
    return out


def event_feed(view: TeamView, limit: int = 10) -> Panel:
    lines = feed_lines(view.events, limit)
    body: RenderableType = Group(*lines) if lines else Text("no events yet", style="dim")
    return Panel(body, title="events (newest last)", title_align="left", border_style="dim")


def _blocks(n: int, parts: int) -> npt.NDArray[np.intp]:
    """Start indices of ``parts`` nearly equal, non-empty blocks of ``range(n)``."""
    return np.unique(np.linspace(0, n, parts + 1).astype(np.intp)[:-1])


def map_chars(
    grid: Grid, resolution: float, robots: Sequence[tuple[str, float, float]],
    rows: int = 16, cols: int = 40, trail: npt.NDArray[np.float64] | None = None,
) -> list[list[tuple[str, str]]]:  # fmt: skip
    """The grid downsampled to at most ``rows`` × ``cols`` characters (each block twice as
    tall as wide), as ``(char, style)`` cells: ``░`` unknown (less than half of the block
    known), else by the occupied share of its known cells ``█`` a quarter or more, ``▒`` an
    eighth or more, `` `` less; then each of ``robots`` (mark, x, y in metres) at its
    cell, later ones on top."""
    h, w = grid.shape
    if h == 0 or w == 0:
        return []
    # block height b cells, width b/2: as large as needed to fit both limits
    b = max(h / rows, 2.0 * w / cols, 1.0)
    nr, nc = min(h, max(1, math.ceil(h / b))), min(w, max(1, math.ceil(w / (b / 2))))
    r0, c0 = _blocks(h, nr), _blocks(w, nc)
    known = np.add.reduceat(np.add.reduceat((grid >= 0).astype(np.int32), r0, 0), c0, 1)
    occ = np.add.reduceat(np.add.reduceat((grid == 100).astype(np.int32), r0, 0), c0, 1)
    ends_r = np.concatenate([r0, np.asarray([h], np.intp)])
    ends_c = np.concatenate([c0, np.asarray([w], np.intp)])
    cells = np.diff(ends_r)[:, None] * np.diff(ends_c)[None, :]
    out: list[list[tuple[str, str]]] = []
    for i in range(len(r0)):
        line = []
        for j in range(len(c0)):
            if known[i, j] * 2 < cells[i, j]:
                line.append(("░", "grey30"))
            elif occ[i, j] * 4 >= known[i, j]:
                line.append(("█", "grey70"))
            elif occ[i, j] * 8 >= known[i, j]:
                line.append(("▒", "grey50"))
            else:
                line.append((" ", ""))
        out.append(line)
    if trail is not None and len(trail):
        for i, j in _block_of(trail, resolution, r0, c0, h, w):
            out[i][j] = ("·", "")
    points = np.array([(x, y) for _, x, y in robots], dtype=np.float64).reshape(-1, 2)
    inside = _inside(points, resolution, h, w)
    for (mark, _, _), (i, j) in zip([r for r, ok in zip(robots, inside, strict=True) if ok],
                                    _block_of(points, resolution, r0, c0, h, w),
                                    strict=True):  # fmt: skip
        out[i][j] = (mark, "")
    return out


def _inside(
    xy: npt.NDArray[np.float64], resolution: float, h: int, w: int
) -> npt.NDArray[np.bool_]:
    col, row = np.floor(xy[:, 0] / resolution), np.floor(xy[:, 1] / resolution)
    return (row >= 0) & (row < h) & (col >= 0) & (col < w)


def _block_of(
    xy: npt.NDArray[np.float64], resolution: float, r0: npt.NDArray[np.intp],
    c0: npt.NDArray[np.intp], h: int, w: int,
) -> list[tuple[int, int]]:  # fmt: skip
    """The character block of each point (x, y metres) inside the grid, in order."""
    xy = xy[_inside(xy, resolution, h, w)]
    rows = np.floor(xy[:, 1] / resolution).astype(np.intp)
    cols = np.floor(xy[:, 0] / resolution).astype(np.intp)
    i = np.searchsorted(r0, rows, side="right") - 1
    j = np.searchsorted(c0, cols, side="right") - 1
    return list(zip(i.tolist(), j.tolist(), strict=True))


def coarse_map(view: TeamView, rows: int = 16, cols: int = 40) -> Panel:
    """The manager's map, coarse, with each robot's mark (coloured by its health) over
    the trails (cyan dots)."""
    title = "map" if view.grid is None else f"map at {view.map_sim_time:.0f} s"
    if view.grid is None or not view.resolution:
        note = Text("no map yet (the manager publishes it every few sim seconds)", style="dim")
        return Panel(note, title=title, title_align="left", border_style="dim")
    marks = markers(view)
    style_of = {marks[r.name]: HEALTH_STYLE.get(r.health, "") for r in view.robots.values()}
    trail = np.array([p for r in view.robots.values() for p in r.trail],
                     dtype=np.float64).reshape(-1, 2)  # fmt: skip
    poses = [(marks[r.name], r.x, r.y) for r in ordered(view)
             if r.x is not None and r.y is not None]  # fmt: skip
    chars = map_chars(view.grid, view.resolution, poses, rows, cols, trail)
    text = Text(no_wrap=True, overflow="crop")
    for k, line in enumerate(chars):
        for ch, style in line:
            if ch == "·":
                style = "cyan"
            elif ch in style_of:
                style = "bold " + (style_of[ch] or "white")
            text.append(ch, style=style)
        if k < len(chars) - 1:
            text.append("\n")
    legend = Text("█▒ obstacles  ░ unknown  · trail", style="dim")
    return Panel(Group(text, legend), title=title, title_align="left", border_style="dim",
                 expand=False)  # fmt: skip


def render(view: TeamView, *, events: int = 10, map_rows: int = 16, map_cols: int = 40,
           width: int | None = None) -> RenderableType:  # fmt: skip
    """One whole frame.  With ``width`` below ``map_cols + 60`` columns the map goes above
    the event feed instead of beside it; with ``events`` 0 there is no feed."""
    feed = event_feed(view, events)
    chart = coarse_map(view, map_rows, map_cols)
    if events <= 0:
        bottom: RenderableType = chart
    elif width is not None and width < map_cols + 60:
        bottom = Group(chart, feed)
    else:
        bottom = Table.grid(padding=(0, 1), expand=True)
        bottom.add_column(no_wrap=True)
        bottom.add_column(ratio=1)
        bottom.add_row(chart, feed)
    return Group(status_lines(view), Text(""), robots_table(view), Text(""),
                 explored_bar(view), bottom)  # fmt: skip


# --- the live loop --------------------------------------------------------------------------
def map_rows(height: int, robots: int) -> int:
    """Map rows that let a whole frame fit ``height`` lines (header, table, bar and the
    map's frame take about 12 lines besides one per robot): 6 to 16."""
    return max(6, min(16, height - 12 - robots))


async def live_view(
    observer: Observer,
    console: Console,
    *,
    stop: asyncio.Event,
    gone: Callable[[], str] | None = None,
    fps: float = 4.0,
    events: int = 10,
) -> str:
    """Redraw ``observer.view`` in ``console`` until the run ends (returns its outcome's
    sentence), ``stop`` is set (returns ``"detached"``) or ``gone()`` returns a reason
    (checked once a second; returned as it is).  The last frame stays on the screen."""
    changed = asyncio.Event()

    def on_change(kind: str, view: TeamView, message: object) -> None:
        del kind, view, message
        changed.set()

    observer.listeners.append(on_change)
    period = 1.0 / fps
    loop = asyncio.get_running_loop()
    why = ""
    next_check = drawn = -math.inf
    try:
        with Live(console=console, auto_refresh=False, redirect_stdout=False,
                  redirect_stderr=False, vertical_overflow="crop") as live:  # fmt: skip
            while True:
                view = observer.view
                if changed.is_set() or loop.time() - drawn >= 1.0 or view.ended:
                    changed.clear()
                    drawn = loop.time()
                    live.update(render(view, events=events, width=console.width,
                                       map_rows=map_rows(console.height, len(view.robots))),
                                refresh=True)  # fmt: skip
                if view.ended:
                    why = f"the run ended: {view.ended}"
                    break
                if stop.is_set():
                    why = "detached"
                    break
                if gone is not None and loop.time() >= next_check:
                    next_check = loop.time() + 1.0
                    why = gone()
                    if why:
                        break
                await asyncio.sleep(period)  # at most fps frames a second
    finally:
        with contextlib.suppress(ValueError):
            observer.listeners.remove(on_change)
    return why
