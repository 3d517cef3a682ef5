"""Local-world assignment: greedy utility − cost with the utility factor of eq 6, and ECT
(eq 16) when fewer unexplored local worlds remain than explorers (paper §5, §6.1).

Greedy trade-off (when there are at least as many free unexplored worlds as idle explorers)
    For every idle explorer ``j`` and every unexplored local world ``w`` that nobody holds::

        score(j, w) = uf_j(w) * A_w  -  cost_weight * d(j, w)

    ``A_w`` is ``w``'s unexplored area (m²), ``d(j, w)`` the straight-line distance (m)
    from ``j``'s cell centre to ``w``'s centre, ``cost_weight`` in m² per m.  The best
    (explorer, world) pair is fixed, both leave the pool, and so on until explorers or worlds
    run out (ties: explorer name, then world id).  Explorers whose current local world is
    still unexplored (and allowed to them) keep it.  A world needing a special drive (bog)
    goes only to explorers that have one.

Utility factor (eq 6)
    ``uf_j = 1 / TS_ej`` for ``j``'s own neighbour areas (its current tile and the tiles
    8-adjacent to it), ``TS_ej`` for another explorer's neighbour areas, 1 elsewhere (own
    takes precedence where they overlap); with task-score feedback off, ``uf_j = 1``.
    A weak explorer (TS < 1) thus favours local worlds near itself and leaves the others'
    surroundings to them.  By default TS is eq 15's ``TS_ej = OTES_ej,tm`` itself, as eq 6
    writes it.  That is a team figure (eq 12 divides by the summed expected achievement of
    all n explorers, so equal explorers each score about 1/n): even equal explorers then
    favour their own surroundings n-fold, and a lone explorer's uf is 1/TS ≥ 1 near itself.
    ``relative_task_scores=True`` (a scenario's ``task_scores = "relative"``) takes TS
    relative to the team mean (``TS_ej / mean_k TS_ek``) instead, so only differences in TS
    bias the choice — with equal scores, or one explorer, uf has no effect.

ECT (eq 16)
    When fewer free unexplored worlds remain than idle explorers, the remaining worlds go to
    the explorers expected to finish them first: for each remaining world (largest unexplored
    area first) every explorer allowed to enter it gets ``ECT_k`` for "finish my current
    world, then this one"; the smallest wins.  An idle winner is assigned the world; a busy
    winner (still exploring its current world) has the world *reserved* for it — nobody else
    gets it this round, and the busy explorer takes it once its current world is done.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum

from agents.exploration.grid import Cell
from agents.exploration.local_worlds import LocalWorlds


class NoWorld(Enum):
    """Explicit "no local world" (an idle explorer)."""

    NONE = "none"


NO_WORLD = NoWorld.NONE
WorldRef = int | NoWorld


def utility_factor(
    task_score: float, *, own_neighbour: bool, other_neighbour: bool, feedback: bool = True
) -> float:
    """Utility factor ``uf_j`` of eq 6 for one local world (dimensionless).

    ``1 / TS_ej`` if the world is one of explorer ``j``'s neighbour areas, ``TS_ej`` if it
    is one of another explorer's (own wins if both), else 1; always 1 with ``feedback`` off.
    """
    if not task_score > 0:
        raise ValueError(f"task_score must be positive, got {task_score!r}")
    if not feedback:
        return 1.0
    if own_neighbour:
        return 1.0 / task_score
    if other_neighbour:
        return task_score
    return 1.0


def estimated_completion(
    *,
    exploration_time_s: float,
    unexplored_current_m2: float,
    unexplored_new_m2: float,
    explored_total_m2: float,
    predicted_rate_m2_per_s: float,
    monitor_period_s: float,
) -> float:
    """Estimated completion time ECT_k of eq 16, in sim seconds: explorer k finishes its
    current local world, then a new one.

    ``exploration_time_s`` t_ek (s spent exploring), ``unexplored_current_m2`` Ā_ck and
    ``unexplored_new_m2`` Ā_n'k (m² unexplored in its current and in the new local world),
    ``explored_total_m2`` A_0 (m² it has explored in all), ``predicted_rate_m2_per_s`` E_0
    (m²/s), ``monitor_period_s`` T_m (s)::

        ECT_k = t_ek (Ā_ck + Ā_n'k) / A_0   if t_ek > T_m  (its observed rate A_0 / t_ek)
                (Ā_ck + Ā_n'k) / E_0         otherwise      (the predicted rate)

    Edges (eq 16 leaves them open), decided once for every caller:

    * **Nothing remains** (Ā_ck + Ā_n'k = 0): ``0.0`` — there is nothing left to finish,
      whatever the rate (eq 16 gives 0 for any positive rate; this also covers the 0/0 of
      a rate of 0).
    * **Rate 0** (A_0 = 0 after T_m, or E_0 = 0) with area remaining: ``math.inf`` — at
      that rate it never finishes, and ``inf`` ranks it after every explorer that will (the
      ECT assignment picks the smallest).  Both branches treat a zero rate alike.
    * Every input must be finite and ≥ 0, and T_m finite and > 0; otherwise ValueError.

    Of these the runtime reaches only A_0 = 0 after T_m (an explorer that has mapped nothing):
    :func:`assign_local_worlds` offers only worlds with unexplored area (Ā_n'k > 0), the
    planner floors E_0 at 1e-6 m²/s, and its t_ek and A_0 are sums of reported achievements
    (finite, ≥ 0: the wire model's ``NonNeg``).
    """
    for name, v in (
        ("exploration_time_s", exploration_time_s),
        ("unexplored_current_m2", unexplored_current_m2),
        ("unexplored_new_m2", unexplored_new_m2),
        ("explored_total_m2", explored_total_m2),
        ("predicted_rate_m2_per_s", predicted_rate_m2_per_s),
    ):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
    if not (math.isfinite(monitor_period_s) and monitor_period_s > 0):
        raise ValueError(f"monitor_period_s must be finite and > 0, got {monitor_period_s!r}")
    remaining = unexplored_current_m2 + unexplored_new_m2
    if remaining == 0:
        return 0.0
    if exploration_time_s > monitor_period_s:
        if explored_total_m2 == 0:
            return math.inf
        return exploration_time_s * remaining / explored_total_m2
    if predicted_rate_m2_per_s == 0:
        return math.inf
    return remaining / predicted_rate_m2_per_s


@dataclass(frozen=True, slots=True)
class ExplorerState:
    """What the planner knows about one explorer when it assigns local worlds.

    ``cell`` is its position ``(row, col)``; ``current_world`` the local world it is
    exploring (or ``NO_WORLD``); ``task_score`` TS_ej of eq 15, in (0, 1+];
    ``exploration_time_s`` t_ek (sim seconds exploring), ``explored_area_m2`` A_0,
    ``predicted_rate_m2_per_s`` E_0 (eq 16); ``special_drive`` whether it can drive on bog.
    """

    name: str
    cell: Cell
    current_world: WorldRef = NO_WORLD
    task_score: float = 1.0
    exploration_time_s: float = 0.0
    explored_area_m2: float = 0.0
    predicted_rate_m2_per_s: float = 0.1
    special_drive: bool = False

    def __post_init__(self) -> None:
        if not self.task_score > 0:
            raise ValueError(f"task_score of {self.name!r} must be positive, got {self.task_score}")


@dataclass(frozen=True, slots=True)
class AssignmentConfig:
    """Knobs of the assignment (see the module docstring).

    ``cost_weight_m2_per_m``: m² of unexplored area one metre of travel is worth;
    ``task_score_feedback``: eq 6 on/off (Table 2, column E); ``completion_estimates``: use
    ECT (eq 16) when worlds run short; ``monitor_period_s``: T_m (sim seconds);
    ``min_unexplored_m2``: a world with no more unexplored area than this counts as explored.
    """

    cost_weight_m2_per_m: float = 1.0
    task_score_feedback: bool = True
    relative_task_scores: bool = False
    completion_estimates: bool = True
    monitor_period_s: float = 30.0
    min_unexplored_m2: float = 0.0

    def __post_init__(self) -> None:
        if self.cost_weight_m2_per_m < 0:
            raise ValueError(f"cost_weight_m2_per_m must be >= 0, got {self.cost_weight_m2_per_m}")
        if self.monitor_period_s <= 0:
            raise ValueError(f"monitor_period_s must be positive, got {self.monitor_period_s}")
        if self.min_unexplored_m2 < 0:
            raise ValueError(f"min_unexplored_m2 must be >= 0, got {self.min_unexplored_m2}")


@dataclass(frozen=True, slots=True)
class Assignment:
    """Explorer → local world (or ``NO_WORLD``), in the explorers' input order.

    ``reserved`` holds ECT reservations ``(world, explorer)`` for busy explorers; ``mode`` is
    ``"greedy"`` or ``"ect"``.  No world appears twice across ``worlds`` and ``reserved``.
    """

    worlds: tuple[tuple[str, WorldRef], ...]
    reserved: tuple[tuple[int, str], ...] = ()
    mode: str = "greedy"

    def world_of(self, explorer: str) -> WorldRef:
        for name, w in self.worlds:
            if name == explorer:
                return w
        raise KeyError(explorer)

    def as_dict(self) -> dict[str, WorldRef]:
        return dict(self.worlds)

    def assigned_worlds(self) -> tuple[int, ...]:
        return tuple(w for _, w in self.worlds if not isinstance(w, NoWorld))


def assign_local_worlds(
    worlds: LocalWorlds,
    unexplored_m2: Sequence[float],
    explorers: Sequence[ExplorerState],
    config: AssignmentConfig = AssignmentConfig(),
    *,
    needs_special_drive: Sequence[bool] | None = None,
) -> Assignment:
    """Assign unexplored local worlds to explorers (module docstring; eq 6 and eq 16).

    ``unexplored_m2[w]`` is local world ``w``'s unexplored area in m² (e.g. from
    :meth:`LocalWorlds.unexplored_area_m2`); ``needs_special_drive[w]`` from
    :meth:`LocalWorlds.needs_special_drive` (default: no world needs one).
    """
    n_worlds = len(worlds.worlds)
    if len(unexplored_m2) != n_worlds:
        raise ValueError(f"unexplored_m2 has {len(unexplored_m2)} entries, expected {n_worlds}")
    special = tuple(needs_special_drive) if needs_special_drive is not None else (False,) * n_worlds
    if len(special) != n_worlds:
        raise ValueError(f"needs_special_drive has {len(special)} entries, expected {n_worlds}")
    names = [e.name for e in explorers]
    if len(set(names)) != len(names):
        raise ValueError(f"explorer names must be unique, got {names}")
    open_world = [a > config.min_unexplored_m2 for a in unexplored_m2]

    def allowed(e: ExplorerState, w: int) -> bool:
        return e.special_drive or not special[w]

    # Explorers keep an unexplored current world they may drive in (first claimant by name
    # if two claim one).
    result: dict[str, WorldRef] = {e.name: NO_WORLD for e in explorers}
    held: dict[int, str] = {}
    for e in sorted(explorers, key=lambda e: e.name):
        w = e.current_world
        if (
            isinstance(w, int) and 0 <= w < n_worlds and open_world[w] and w not in held
            and allowed(e, w)
        ):
            held[w] = e.name
            result[e.name] = w
    idle = [e for e in explorers if result[e.name] is NO_WORLD]
    free_worlds = [w for w in range(n_worlds) if open_world[w] and w not in held]

    reserved: list[tuple[int, str]] = []
    mode = "greedy"
    if config.completion_estimates and idle and len(free_worlds) < len(idle):
        mode = "ect"
        taken: set[str] = set()
        for w in sorted(free_worlds, key=lambda w: (-unexplored_m2[w], w)):
            best: tuple[float, str] | None = None
            for e in explorers:
                if e.name in taken or not allowed(e, w):
                    continue
                cur = result[e.name]
                a_cur = 0.0 if isinstance(cur, NoWorld) else float(unexplored_m2[cur])
                ect = estimated_completion(
                    exploration_time_s=e.exploration_time_s,
                    unexplored_current_m2=a_cur,
                    unexplored_new_m2=float(unexplored_m2[w]),
                    explored_total_m2=e.explored_area_m2,
                    predicted_rate_m2_per_s=e.predicted_rate_m2_per_s,
                    monitor_period_s=config.monitor_period_s,
                )
                if best is None or (ect, e.name) < best:
                    best = (ect, e.name)
            if best is None:
                continue
            winner = best[1]
            taken.add(winner)
            if result[winner] is NO_WORLD:
                result[winner] = w
            else:
                reserved.append((w, winner))
    else:
        factors = _utility_factors(worlds, explorers, config)
        scores: list[tuple[float, str, int]] = []
        for e in idle:
            cx = (e.cell[1] + 0.5) * worlds.cell_size_m
            cy = (e.cell[0] + 0.5) * worlds.cell_size_m
            for w in free_worlds:
                if not allowed(e, w):
                    continue
                wr, wc = worlds.worlds[w].centre
                d = math.hypot((wc + 0.5) * worlds.cell_size_m - cx,
                               (wr + 0.5) * worlds.cell_size_m - cy)
                u = factors[e.name](w) * float(unexplored_m2[w])
                scores.append((-(u - config.cost_weight_m2_per_m * d), e.name, w))
        scores.sort()
        used_worlds: set[int] = set()
        for _, name, w in scores:
            if result[name] is NO_WORLD and w not in used_worlds:
                result[name] = w
                used_worlds.add(w)
    return Assignment(
        worlds=tuple((e.name, result[e.name]) for e in explorers),
        reserved=tuple(sorted(reserved)),
        mode=mode,
    )


class _Factor:
    """uf_j(w) for one explorer: eq 6 over precomputed neighbour sets."""

    __slots__ = ("feedback", "other", "own", "score")

    def __init__(self, score: float, own: frozenset[int], other: frozenset[int], feedback: bool):
        self.score, self.own, self.other, self.feedback = score, own, other, feedback

    def __call__(self, w: int) -> float:
        return utility_factor(
            self.score,
            own_neighbour=w in self.own,
            other_neighbour=w in self.other,
            feedback=self.feedback,
        )


def _utility_factors(
    worlds: LocalWorlds, explorers: Sequence[ExplorerState], config: AssignmentConfig
) -> Mapping[str, _Factor]:
    areas: dict[str, frozenset[int]] = {}
    for e in explorers:
        home = worlds.world_at(e.cell)
        areas[e.name] = frozenset((home, *worlds.neighbours[home]))
    scores = [e.task_score for e in explorers]
    mean_ts = sum(scores) / len(scores) if scores else 1.0
    all_equal = bool(scores) and min(scores) == max(scores)
    out: dict[str, _Factor] = {}
    for e in explorers:
        others: frozenset[int] = frozenset().union(
            *(areas[k.name] for k in explorers if k.name != e.name)
        )
        if not config.relative_task_scores:
            ts = e.task_score
        else:  # exactly 1 when all scores are equal (no rounding bias)
            ts = 1.0 if all_equal else e.task_score / mean_ts
        out[e.name] = _Factor(ts, areas[e.name], others, config.task_score_feedback)
    return out
