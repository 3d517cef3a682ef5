"""Worker task devolution (paper §4, eq 1–5, steps 1–9).

Everything is computed on dense numpy arrays indexed ``[task, robot, sub-resource]``;
tasks keep the team file's order, robots (workers only) are sorted by name, so an index
tie-break *is* a name tie-break.

Decisions on what the paper leaves open:

* **Zero requirements in eq 3.**  A task that requires 0 of a sub-resource but still weights
  it would divide by zero.  ``devolution.zero_requirement`` chooses:

  - ``"team_max"`` (default): the ratio is ``1 + r / max_team(r)``, i.e. 1 for a robot with
    none of it (it "just meets" a zero requirement, as a robot at exactly ``r = t`` does for
    a non-zero one) up to 2 for the best-equipped worker; surplus is still rewarded, on a
    scale comparable with ``r / t`` near the requirement.  If no worker has any, the ratio
    is 1.
  - ``"unit"``: the ratio is 1 — the weight adds a constant and never changes a ranking.

* **LH** (step 2) is ``Σ_type type_weights[type] · VOTS_type``; **TD** (step 3) is the number
  of *other* tasks the robot can execute; **V** (step 4, eq 4) is ``w_LH·LH + w_TD·TD``
  (``w_TD`` negative by default, see :mod:`agents.coordination.team`).

* **Resource utilisation RU (eq 5, step 9).**  For robot j holding task i, the sub-category
  ``ru_ij,cat,s`` is the share of robot j's sub-resource that task i claims,
  ``t_i rc_k / r_j rc_k`` (0 where the task requires none), which is in [0, 1] for a capable
  robot.  Categories map to resource types plan ← proc, comm ← comm, sense ← sense,
  act ← act; the per-category figure is the largest (bottleneck) sub-category share.
  A robot holding two tasks is **not split**: each task keeps its own claim, computed
  against the robot's whole capability, and the robot's total load in a category is the sum
  of its tasks' claims (the paper's capability test is per task, and the exploration tasks'
  claims are small; the sum is what a later RLS check compares with).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.coordination.team import RESOURCE_TYPES, SUB_RESOURCES, Resources, TeamConfig

__all__ = [
    "CATEGORY_OF_TYPE",
    "Allocation",
    "RankedRobot",
    "TeamArrays",
    "Utilisation",
    "assign",
    "build_arrays",
    "devolve",
    "rank",
    "utilisation",
]

#: Resource type (eq 1) → resource-utilisation category (eq 5).
CATEGORY_OF_TYPE: Mapping[str, str] = {"proc": "plan", "comm": "comm", "sense": "sense",
                                       "act": "act"}

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


@dataclass(frozen=True, slots=True, eq=False)
class TeamArrays:
    """A team as arrays: workers × tasks × sub-resources (eq 1–2).

    ``columns`` names each sub-resource ``"type.sub"``; ``column_type`` indexes
    :data:`RESOURCE_TYPES`.
    """

    tasks: tuple[str, ...]
    robots: tuple[str, ...]
    columns: tuple[str, ...]
    column_type: IntArray  # (K,)
    capability: FloatArray  # (R, K)  robot VOM, r_j rc_k
    requirement: FloatArray  # (T, K)  task VOTR, t_i rc_k
    weight: FloatArray  # (T, K)  KC, kc_k
    drive: NDArray[np.str_]  # (R,)  drive type per robot (reallocation rule 5)


@dataclass(frozen=True, slots=True)
class RankedRobot:
    """One row of the robot–task capability matrix: a robot and its value V."""

    robot: str
    value: float


@dataclass(frozen=True, slots=True)
class Utilisation:
    """Initial resource utilisation RU_ij (eq 5) of robot j for task i.

    Each category figure is the bottleneck share (max over its sub-categories) of the
    robot's own capacity claimed by the task, a unitless fraction in [0, 1].  ``claims``
    holds the sub-categories, ``("proc.memory", 0.25)`` etc., for every sub-resource the
    task requires.
    """

    plan: float
    comm: float
    sense: float
    act: float
    claims: tuple[tuple[str, float], ...]

    def as_dict(self) -> dict[str, float]:
        """``{plan, comm, sense, act}``."""
        return {"plan": self.plan, "comm": self.comm, "sense": self.sense, "act": self.act}


@dataclass(frozen=True, slots=True, eq=False)
class Allocation:
    """The outcome of devolution (§4) or of a reallocation (§6.2).

    Arrays are ``[task, robot]`` in ``tasks`` × ``robots`` order.  ``capable`` is the current
    robot–task capability matrix (rows removed by reallocation rules 1–2 are False);
    ``base_value`` is V of eq 4 from devolution; ``value`` the value the current ranking used
    (``base_value · OTES_ind`` after a reallocation); ``ranking[i]`` lists robot indices in
    rank order, the first ``capable[i].sum()`` of which form task i's matrix row.
    """

    team: TeamConfig
    arrays: TeamArrays
    capable: BoolArray
    suitability: FloatArray  # (T, R, 4) VOTS_type of eq 3, proc/comm/sense/act
    load_handling: FloatArray  # (T, R) LH
    task_diversity: IntArray  # (R,) TD
    base_value: FloatArray  # (T, R) V, eq 4
    value: FloatArray  # (T, R)
    ranking: IntArray  # (T, R)
    task_order: tuple[str, ...]
    quantity: Mapping[str, int]
    assignment: Mapping[str, tuple[str, ...]]
    utilisation: Mapping[str, Mapping[str, Utilisation]]
    demoted: frozenset[tuple[str, str]] = frozenset()

    @property
    def tasks(self) -> tuple[str, ...]:
        return self.arrays.tasks

    @property
    def robots(self) -> tuple[str, ...]:
        return self.arrays.robots

    def ranked(self, task: str) -> tuple[RankedRobot, ...]:
        """Task's row of the capability matrix: capable robots in rank order with V."""
        i = self.tasks.index(task)
        n = int(self.capable[i].sum())
        return tuple(
            RankedRobot(self.robots[j], float(self.value[i, j])) for j in self.ranking[i, :n]
        )

    def tasks_of(self, robot: str) -> tuple[str, ...]:
        """Tasks ``robot`` holds, in task order."""
        return tuple(t for t in self.task_order if robot in self.assignment[t])

    @property
    def unassigned_robots(self) -> tuple[str, ...]:
        """Workers holding no task (spares), by name."""
        held = {r for rs in self.assignment.values() for r in rs}
        return tuple(r for r in self.robots if r not in held)

    @property
    def vacancies(self) -> dict[str, int]:
        """Per task, how many of the wanted quantity could not be filled."""
        return {t: self.quantity[t] - len(self.assignment[t]) for t in self.task_order}

    def to_json(self) -> dict[str, object]:
        """The ``fcoord allocate --json`` object."""
        return {
            "capable": {
                t: [{"robot": rr.robot, "value": rr.value} for rr in self.ranked(t)]
                for t in self.task_order
            },
            "task_order": list(self.task_order),
            "assignment": {t: list(self.assignment[t]) for t in self.task_order},
            "utilisation": {
                r: {t: u.as_dict() for t, u in by_task.items()}
                for r, by_task in self.utilisation.items()
            },
            "unassigned_robots": list(self.unassigned_robots),
        }


def _getter(rtype: str, sub: str) -> Callable[[Resources], float]:
    """A fast accessor for ``rtype.sub`` (eq 1 sub-resource) of a :class:`Resources`."""
    if rtype == "sense":
        return lambda res: res.sense.get(sub, 0.0)
    return operator.attrgetter(f"{rtype}.{sub}")


def build_arrays(team: TeamConfig, exclude: Collection[str] = ()) -> TeamArrays:
    """Capabilities, requirements and weights of the team's workers as arrays (eq 1–2)."""
    workers = [r for r in team.workers if r.name not in set(exclude)]
    sensors = sorted(
        {s for r in workers for s in r.capabilities.sense}
        | {s for t in team.tasks for s in t.requires.sense}
        | {s for t in team.tasks for s in t.weights.sense}
    )
    cols: list[tuple[int, str, str]] = []
    for ti, rtype in enumerate(RESOURCE_TYPES):
        for sub in sensors if rtype == "sense" else SUB_RESOURCES[rtype]:
            cols.append((ti, rtype, sub))
    getters = [_getter(t, sub) for _, t, sub in cols]
    cap = np.array(
        [[g(r.capabilities) for g in getters] for r in workers], dtype=np.float64
    ).reshape(len(workers), len(cols))
    req = np.array(
        [[task.requires.get(t, s) for _, t, s in cols] for task in team.tasks], dtype=np.float64
    ).reshape(len(team.tasks), len(cols))
    kc = np.array(
        [[task.weights.get(t, s) for _, t, s in cols] for task in team.tasks], dtype=np.float64
    ).reshape(len(team.tasks), len(cols))
    return TeamArrays(
        tasks=tuple(t.name for t in team.tasks),
        robots=tuple(r.name for r in workers),
        columns=tuple(f"{t}.{s}" for _, t, s in cols),
        column_type=np.array([ti for ti, _, _ in cols], dtype=np.intp),
        capability=cap,
        requirement=req,
        weight=kc,
        drive=np.array([r.drive for r in workers], dtype=np.str_).reshape(len(workers)),
    )


def _suitability(team: TeamConfig, a: TeamArrays) -> tuple[BoolArray, FloatArray]:
    """Step 1 (capability test) and eq 3: ``capable[i, j]`` and ``VOTS[i, j, type]``.

    eq 3 is evaluated as a matrix product, ``Σ_k (kc_ik / t_ik) · r_jk``, so no
    task × robot × sub-resource array of ratios is built.
    """
    t, r, k = len(a.tasks), len(a.robots), len(a.columns)
    needed = np.flatnonzero((a.requirement > 0).any(axis=0))
    capable: BoolArray = np.all(
        a.capability[None, :, needed] >= a.requirement[:, None, needed], axis=2
    ).reshape(t, r)
    zero = a.requirement == 0.0  # (T, K)
    inv = np.divide(a.weight, a.requirement, out=np.zeros((t, k)), where=~zero)  # kc / t
    zero_w = np.where(zero, a.weight, 0.0)  # kc where t = 0
    if team.devolution.zero_requirement == "team_max":
        top = a.capability.max(axis=0) if r else np.zeros(k)
        fill = 1.0 + np.divide(a.capability, top, out=np.zeros((r, k)), where=top > 0)
    else:
        fill = np.ones((r, k))
    vots = np.zeros((t, r, len(RESOURCE_TYPES)))
    for ty in range(len(RESOURCE_TYPES)):
        cols = np.flatnonzero(a.column_type == ty)
        if cols.size:
            vots[:, :, ty] = (inv[:, cols] @ a.capability[:, cols].T
                              + zero_w[:, cols] @ fill[:, cols].T)
    return capable, vots


def rank(capable: BoolArray, value: FloatArray, group: IntArray | None = None) -> IntArray:
    """Steps 5 (and §6.2 re-ranking): per task, robot indices with capable robots first,
    then by ``group`` ascending (0 promoted, 1 normal, 2 bottom), then V descending, then
    index (= name) ascending."""
    t, r = capable.shape
    idx = np.broadcast_to(np.arange(r), (t, r))
    neg = -np.where(capable, value, 0.0)
    keys: list[NDArray[np.generic]] = [idx, neg]
    if group is not None:
        keys.append(group)
    keys.append(~capable)
    ranking: IntArray = np.lexsort(tuple(keys), axis=-1).astype(np.intp)
    return ranking


def task_order(tasks: tuple[str, ...], capable: BoolArray) -> tuple[str, ...]:
    """Step 6: tasks in ascending order of capable robots (ties by name)."""
    counts = capable.sum(axis=1)
    return tuple(sorted(tasks, key=lambda t: (int(counts[tasks.index(t)]), t)))


def assign(
    a: TeamArrays,
    capable: BoolArray,
    ranking: IntArray,
    order: tuple[str, ...],
    quantity: Mapping[str, int],
    max_tasks: int,
) -> dict[str, tuple[str, ...]]:
    """Step 8: in task order, give each task the first ``quantity`` robots of its matrix row
    that hold fewer than ``max_tasks`` tasks (greedy)."""
    load = np.zeros(len(a.robots), dtype=np.intp)
    out: dict[str, tuple[str, ...]] = {}
    for task in order:
        i = a.tasks.index(task)
        row = ranking[i, : int(capable[i].sum())]
        free = row[load[row] < max_tasks]
        chosen = free[: max(0, quantity[task])]
        load[chosen] += 1
        out[task] = tuple(a.robots[j] for j in chosen)
    return out


def utilisation(
    a: TeamArrays, assignment: Mapping[str, tuple[str, ...]]
) -> dict[str, dict[str, Utilisation]]:
    """Step 9, eq 5: RU of every assigned robot–task pair, robot → task → RU."""
    t_index = {t: i for i, t in enumerate(a.tasks)}
    r_index = {r: j for j, r in enumerate(a.robots)}
    pairs = [(t_index[t], r_index[r]) for t, rs in assignment.items() for r in rs]
    out: dict[str, dict[str, Utilisation]] = {}
    if not pairs:
        return out
    ti = np.array([p[0] for p in pairs], dtype=np.intp)
    rj = np.array([p[1] for p in pairs], dtype=np.intp)
    req = a.requirement[ti]
    cap = a.capability[rj]
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(req > 0, req / np.where(cap > 0, cap, 1.0), 0.0)
    per_cat = np.zeros((len(pairs), len(RESOURCE_TYPES)))
    for k, ty in enumerate(a.column_type):
        per_cat[:, ty] = np.maximum(per_cat[:, ty], share[:, k])
    required = [np.flatnonzero(a.requirement[i] > 0).tolist() for i in range(len(a.tasks))]
    names = [tuple(a.columns[k] for k in cols) for cols in required]
    cats = per_cat.tolist()
    shares = share.tolist()
    for n, (i, j) in enumerate(pairs):
        c, row = cats[n], shares[n]
        out.setdefault(a.robots[j], {})[a.tasks[i]] = Utilisation(
            plan=c[0], comm=c[1], sense=c[2], act=c[3],
            claims=tuple(zip(names[i], [row[k] for k in required[i]], strict=True)),
        )
    return {r: out[r] for r in sorted(out)}


def devolve(team: TeamConfig, *, exclude: Collection[str] = ()) -> Allocation:
    """Worker task devolution, steps 1–9 of §4.

    Workers are the robots whose tier is in ``devolution.worker_tiers`` minus ``exclude``
    (e.g. the manager).  Returns the capability matrix, task order, assignment (at most
    ``quantity`` robots per task, at most ``max_tasks_per_robot`` tasks per robot) and RU.
    """
    a = build_arrays(team, exclude)
    capable, vots = _suitability(team, a)  # step 1, eq 3
    tw = np.array([team.devolution.type_weight(t) for t in RESOURCE_TYPES])
    lh = vots @ tw  # step 2
    td = (capable.sum(axis=0) - 1).clip(min=0).astype(np.intp)  # step 3
    v = team.devolution.w_lh * lh + team.devolution.w_td * td[None, :]  # step 4, eq 4
    v = np.where(capable, v, 0.0)
    ranking = rank(capable, v)  # step 5
    order = task_order(a.tasks, capable)  # step 6; step 7: stored in the Allocation
    quantity = {t.name: t.quantity for t in team.tasks}
    assignment = assign(a, capable, ranking, order, quantity,
                        team.devolution.max_tasks_per_robot)  # step 8
    return Allocation(
        team=team,
        arrays=a,
        capable=capable,
        suitability=vots,
        load_handling=lh,
        task_diversity=td,
        base_value=v,
        value=v,
        ranking=ranking,
        task_order=order,
        quantity=quantity,
        assignment=assignment,
        utilisation=utilisation(a, assignment),  # step 9, eq 5
    )
