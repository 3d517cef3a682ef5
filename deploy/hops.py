"""Where a superstep's wall time goes, hop by hop: the trace points of a run
(:mod:`protocol.runtime.trace`, written by the world and every robot into one directory)
joined per superstep.

A superstep that released exactly one robot is one chain (world → robot → world →
physics), so each hop's time is its own.  One that released several waits for the robot
whose Done came last; it is split along that robot's chain (``multi``), whose hops then
include waiting for the others: ``tick_out`` the world building every tick before its,
the robot's hops the others' use of the machine's cores.

The hops, named as ``fcoord bench team`` prints them (the points are in the trace module)::

    tick_out        w_release → w_tick     the world builds and publishes the tick
    tick_transit    w_tick → a_tick        Zenoh through the router, and decoding
    agent_queue     a_tick → a_release     the dispatch task hands it to the stepper
    to_brain        a_release → a_brain    mail wait, the brain's input, the thread hop
    brain           a_brain → a_stepped    the brain's decision
    from_brain      a_stepped → a_back     the hop back to the event loop
    before_publish  a_back → a_ready       the manager: its standby holds the release
    publish         a_ready → a_done       encoding and publishing mails and Done
    done_transit    a_done → w_done        Zenoh through the router, and decoding
    world_wake      w_done → w_dones       the world's release task wakes
    commands        w_dones → w_cmds       commands applied (paths checked, plans started)
    physics         w_cmds → next w_release   physics and sensing to the next superstep
"""

from __future__ import annotations

import itertools
import statistics
from collections import Counter, defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

HOPS: tuple[tuple[str, str, str], ...] = (
    ("tick_out", "w_release", "w_tick"),
    ("tick_transit", "w_tick", "a_tick"),
    ("agent_queue", "a_tick", "a_release"),
    ("to_brain", "a_release", "a_brain"),
    ("brain", "a_brain", "a_stepped"),
    ("from_brain", "a_stepped", "a_back"),
    ("before_publish", "a_back", "a_ready"),
    ("publish", "a_ready", "a_done"),
    ("done_transit", "a_done", "w_done"),
    ("world_wake", "w_done", "w_dones"),
    ("commands", "w_dones", "w_cmds"),
    ("physics", "w_cmds", "w_next"),
)
WORLD_WIDE = frozenset({"w_release", "w_dones", "w_cmds"})  # once per superstep, no robot
CHAIN = tuple(dict.fromkeys(p for _, a, b in HOPS for p in (a, b) if p != "w_next"))
"""The points a release passes, in order (``w_next`` is the next superstep's start)."""
MIN_PER_ROBOT = 10  # single releases a robot needs to be listed on its own


class TraceError(ValueError):
    """A trace line that is not ``<ns> <point> <step> <robot>`` (names the file and line)."""


def read_points(where: Path) -> dict[tuple[str, int, str], int]:
    """Every ``*.trace`` file under ``where``: the first time (ns) each (point, step, robot)
    was passed (a repeated tick passes the agent's points again: the first pass counts).
    World-wide points have robot ``""``."""
    first: dict[tuple[str, int, str], int] = {}
    for path in sorted(where.glob("*.trace")):
        with path.open(encoding="ascii", errors="replace") as f:
            for n, line in enumerate(f, 1):
                parts = line.split()
                if not parts:
                    continue
                try:
                    ns, name, step, robot = int(parts[0]), parts[1], int(parts[2]), parts[3]
                except (IndexError, ValueError):
                    raise TraceError(f"{path}:{n}: not '<ns> <point> <step> <robot>': "
                                     f"{line.strip()[:80]!r}") from None  # fmt: skip
                key = (name, step, "" if robot == "-" else robot)
                if key not in first or ns < first[key]:
                    first[key] = ns
    return first


def superstep_hops(pts: Mapping[tuple[str, int, str], int]) -> dict[str, Any]:
    """The hops of a run's trace points (:func:`read_points`; see the module docstring):
    medians in µs over single-release supersteps, overall and per robot with at least
    :data:`MIN_PER_ROBOT` of them; the same along the last robot's chain over those that
    released several, with how often each robot was last; and the wall seconds of both."""
    starts = {step: ns for (name, step, _), ns in pts.items() if name == "w_release"}
    released: dict[int, list[str]] = defaultdict(list)
    for name, step, robot in pts:
        if name == "w_tick":
            released[step].append(robot)
    order = sorted(starts)
    nxt = dict(itertools.pairwise(order))
    hops: dict[str, dict[str, list[float]]] = {"single": defaultdict(list),
                                               "multi": defaultdict(list)}  # fmt: skip
    per_robot: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    totals: dict[str, list[float]] = {"single": [], "multi": []}
    last_robot: Counter[str] = Counter()
    wall = {"single": 0.0, "multi": 0.0}
    counts = {"single": 0, "multi": 0}
    for step in order:
        if step not in nxt:
            continue  # the last: no physics after it to time
        span = (starts[nxt[step]] - starts[step]) / 1e9
        robots = released.get(step, [])
        kind = "single" if len(robots) == 1 else "multi"
        wall[kind] += span
        counts[kind] += 1
        dones = {r: pts.get(("w_done", step, r)) for r in robots}
        if not robots or None in dones.values():
            continue  # fenced, dropped or cut short: no last Done to follow
        robot = max(robots, key=lambda r: dones[r] or 0)
        times = {p: pts.get((p, step, "" if p in WORLD_WIDE else robot)) for p in CHAIN}
        if None in times.values():
            continue  # not a whole chain
        times["w_next"] = starts[nxt[step]]
        for hop, a, b in HOPS:
            us = (times[b] - times[a]) / 1e3  # type: ignore[operator]
            hops[kind][hop].append(us)
            if kind == "single":
                per_robot[robot][hop].append(us)
        totals[kind].append(span * 1e6)
        if kind == "multi":
            last_robot[robot] += 1

    def medians(by_hop: dict[str, list[float]]) -> dict[str, float]:
        return {hop: round(statistics.median(by_hop[hop]), 1) for hop, _, _ in HOPS
                if by_hop.get(hop)}  # fmt: skip

    def median(xs: list[float]) -> float | None:
        return round(statistics.median(xs), 1) if xs else None

    return {
        "single_release_supersteps": counts["single"],
        "single_release_wall_s": round(wall["single"], 3),
        "multi_release_supersteps": counts["multi"],
        "multi_release_wall_s": round(wall["multi"], 3),
        "split": len(totals["single"]),
        "median_us": medians(hops["single"]),
        "median_total_us": median(totals["single"]),
        "by_robot": {
            r: {"split": len(h["brain"]), "median_us": medians(h)}
            for r, h in sorted(per_robot.items())
            if len(h["brain"]) >= MIN_PER_ROBOT
        },
        # the supersteps that released several robots, along the chain of the one answering
        # last (its tick_out includes building the ticks before its own)
        "multi": {
            "split": len(totals["multi"]),
            "median_us": medians(hops["multi"]),
            "median_total_us": median(totals["multi"]),
            "last_robot": dict(sorted(last_robot.items())),
        },
    }
