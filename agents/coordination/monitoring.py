"""Performance monitoring and failure detection (paper §6.1, eq 7–16).

The manager calls this every ``T_m`` (sim seconds).  Each interval it hands the achievements
RA (eq 7) and best-case expectations RA′ it has for the robots executing each task;
:meth:`Monitor.record_interval` returns a new :class:`MonitorState` with the interval's
values and the sums ORA, ORA′ over all N intervals so far (eq 8–9).
:meth:`Monitor.assess` turns a state into TES_ind (eq 11), TES_tm (eq 12), their overall
forms OTES_ind / OTES_tm, RLS, the task score TS (eq 15) and a :class:`Verdict` per robot
(CF, PF eq 13, PP eq 14).  Nothing here reads a clock: time is in the inputs.

RA′ is defined once, by :func:`expected_achievement`, which the workers' tallies
(:mod:`agents.brains.achievement`) call to fill in the ``expected`` side of their reports.
ECT (eq 16) is defined once, by :func:`agents.exploration.assignment.estimated_completion`,
where the planner's local-world assignment uses it.

Where the values come from (team file, per task):

* ``achievement_weights.<cat>.<sub>`` — KA (eq 10), the sub-category weights ka.
* ``category_weights.<cat>`` — w_cat (eq 11–12).  The effective weight of a sub-category is
  ``w_cat · ka``.
* ``load_weights.<cat>.<sub>`` — KA for RLS (RU against RU′), with the same w_cat.

Decisions on what the paper leaves open:

* **Unit interval.**  "All performance monitoring variables are normalised to unit interval
  values": every ratio ``ra / ra′`` is clipped to [0, 1] (and so is ``ra_j / Σ_j ra′_j``).
* **Nothing expected → not judged.**  A sub-category whose expectation is 0 (ra′ = 0, or
  Σ_j ra′_j = 0 for the team forms) is not judged: it drops out and the remaining weights
  are scaled up to the same total, so ``TES = Σw · Σ_judged w·ratio / Σ_judged w``, which
  is exactly eq 11 when every sub-category is judged.  If none is judged the figure is the
  explicit neutral value :data:`NEUTRAL` (1.0 for individual figures; ``1/n`` — an equal
  share — for team figures) and its ``judged`` flag is False.  A robot none of whose figures
  is judged gets :attr:`Verdict.NOT_JUDGED`.
* **CF** needs both: the robot is in ``pulse_lost`` (an input fact from the runtime) *and*
  sent no achievement report this interval.  A robot that pulses but sent no report is not
  judged on TES this interval (PF is not raised), but OTES still judges PP.
* **Team sums** (eq 12) run over the robots currently assigned the task that have data
  (this interval's reports for TES_tm, all intervals for OTES_tm).
* Defaults (team file ``[monitoring]``): ``T_m`` = 10 s, ``TES_T`` = 0.15, ``OTES_T`` = 0.4.
  eq 13 only works if a hardware fault drives TES_ind near zero, so the default weights put
  almost all of a task's weight on the achievement any fault of its hardware stops: 0.9 on
  area mapped for an explorer (a dead laser or a stalled drive maps nothing; 0.1 on
  distance/speed, 0 on messages), 0.9 on plans made for a planner (0.1 on messages).  A
  robot whose laser died but which still drives scores ≤ 0.1 < TES_T; one degraded to 30 %
  of its speed scores OTES ≈ 0.3 < OTES_T.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from agents.coordination.team import (
    ACHIEVEMENT_CATEGORIES,
    Category,
    MonitoringConfig,
    TaskConfig,
    TeamConfig,
)

__all__ = [
    "FLOOR_RATE",
    "MAX_SPEEDUP",
    "NEUTRAL",
    "SWATH_EFFICIENCY",
    "Assessment",
    "Judgement",
    "Monitor",
    "MonitorState",
    "PairAssessment",
    "Report",
    "Role",
    "Schema",
    "TaskBatch",
    "Verdict",
    "expected_achievement",
    "exploration_rate",
    "success",
    "team_success",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_T = TypeVar("_T", bound=np.generic)

#: The explicit value of an individual success figure that could not be judged.
NEUTRAL = 1.0

Achievements = Mapping[str, Mapping[str, float]]  # category → sub-category → value


class Verdict(enum.IntEnum):
    """Failure detection outcome for one robot–task pair (§6.1), most severe last."""

    NOT_JUDGED = 0  # no expected achievement yet
    OK = 1
    POOR_PERFORMANCE = 2  # PP, eq 14: OTES_ind < OTES_T
    PARTIAL_FAILURE = 3  # PF, eq 13: TES_ind < TES_T
    COMPLETE_FAILURE = 4  # CF: no achievement data and no pulse

    @property
    def failed(self) -> bool:
        """True for CF, PF and PP (the verdicts that trigger reallocation)."""
        return self >= Verdict.POOR_PERFORMANCE


@dataclass(frozen=True, slots=True, eq=False)
class Schema:
    """The sub-categories of one task's RA (or RU) vector and their weights ``w_cat·ka``."""

    task: str
    keys: tuple[tuple[str, str], ...]  # (category, sub-category)
    weight: FloatArray  # (S,)

    @classmethod
    def achievement(cls, task: TaskConfig) -> Schema:
        """RA schema from ``achievement_weights`` (KA, eq 10) and ``category_weights``."""
        return cls._build(task.name, task.achievement_weights, task.category_weights)

    @classmethod
    def load(cls, task: TaskConfig) -> Schema:
        """RU schema for RLS from ``load_weights`` and ``category_weights``."""
        return cls._build(task.name, task.load_weights, task.category_weights)

    @classmethod
    def _build(
        cls, name: str, ka: Mapping[Category, dict[str, float]], w: Mapping[Category, float]
    ) -> Schema:
        keys: list[tuple[str, str]] = []
        weights: list[float] = []
        for cat in ACHIEVEMENT_CATEGORIES:
            for sub in sorted(ka.get(cat, {})):
                keys.append((cat, sub))
                weights.append(float(w.get(cat, 0.0)) * float(ka[cat][sub]))
        return cls(name, tuple(keys), np.array(weights, dtype=np.float64))

    def vector(self, values: Achievements, what: str) -> FloatArray:
        """``{cat: {sub: x}}`` → the schema's vector (missing entries are 0).

        Raises ValueError naming ``what`` for an unknown key or a negative/non-finite value.
        """
        out = np.zeros(len(self.keys))
        index = {k: n for n, k in enumerate(self.keys)}
        for cat, subs in values.items():
            for sub, x in subs.items():
                n = index.get((cat, sub))
                if n is None:
                    raise ValueError(
                        f"{what}: task {self.task!r} has no sub-category {cat}.{sub} "
                        f"(known: {', '.join(f'{c}.{s}' for c, s in self.keys) or 'none'})"
                    )
                if not math.isfinite(x) or x < 0:
                    raise ValueError(f"{what}: {cat}.{sub} must be finite and ≥ 0, got {x!r}")
                out[n] = x
        return out


@dataclass(frozen=True, slots=True, eq=False)
class Report:
    """One robot's data for one task over one interval: RA and RA′ (eq 7), optionally RU and
    RU′ for RLS.  Units are the sub-category's (m², m, m/s, counts)."""

    robot: str
    task: str
    achieved: Achievements
    expected: Achievements
    load: Achievements = field(default_factory=dict)
    expected_load: Achievements = field(default_factory=dict)


@dataclass(frozen=True, slots=True, eq=False)
class TaskBatch:
    """The array form of many :class:`Report` s for one task: rows follow ``robots``,
    columns the task's :class:`Schema` (``load`` arrays may be omitted)."""

    task: str
    robots: tuple[str, ...]
    achieved: FloatArray  # (n, S)
    expected: FloatArray  # (n, S)
    load: FloatArray | None = None
    expected_load: FloatArray | None = None
    #: Set by :meth:`Monitor.batch`, which built the arrays from reports checked value by
    #: value and shaped by the schema: :meth:`Monitor.record_interval` checks the arrays of
    #: every other batch (an OTES window records each interval's batches several times).
    checked: bool = field(default=False, compare=False, repr=False)


@dataclass(frozen=True, slots=True, eq=False)
class MonitorState:
    """Accumulated monitoring data after ``interval`` intervals (N).

    One row per robot–task pair that has ever reported (rows in first-report order):
    the latest interval's RA/RA′ (``ra``, ``ra_exp``), the sums ORA/ORA′ of eq 8–9 (``ora``,
    ``ora_exp``), and the same for RU/RU′.  Columns follow the task's :class:`Schema`,
    zero-padded to the widest task.
    """

    interval: int
    pair_task: NDArray[np.intp]  # (P,) index into Monitor.tasks
    pair_robot: tuple[str, ...]  # (P,)
    index: Mapping[tuple[str, str], int]  # (task, robot) → row
    reported: BoolArray  # (P,) reported in the latest interval
    intervals: NDArray[np.int64]  # (P,) intervals with a report
    ra: FloatArray  # (P, S)
    ra_exp: FloatArray
    ora: FloatArray
    ora_exp: FloatArray
    ru: FloatArray  # (P, S_load)
    ru_exp: FloatArray
    oru: FloatArray
    oru_exp: FloatArray

    def overall(self, task: str, robot: str) -> tuple[FloatArray, FloatArray]:
        """ORA and ORA′ (eq 8–9) of ``robot`` for ``task`` (padded to the widest schema)."""
        j = self.index[(task, robot)]
        return self.ora[j].copy(), self.ora_exp[j].copy()


def success(
    actual: FloatArray, expected: FloatArray, weight: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Eq 11 for rows of ``actual``/``expected`` (n, S) with weights ``w_cat·ka`` — one row
    (S,) for all, or one per row (n, S).

    Returns ``(value, judged)``: ``Σw · Σ_judged w·clip(ra/ra′) / Σ_judged w`` over the
    sub-categories with ra′ > 0, and :data:`NEUTRAL` where none is judged.  Also RLS (with RU,
    RU′) and, with ORA/ORA′, OTES_ind.
    """
    # The ufuncs themselves (np.clip's and .sum's Python wrappers were a third of the
    # cost on a manager's few rows); clip(x, 0, 1) is min(max(x, 0), 1), value for value.
    mask = expected > 0
    ratio = np.divide(actual, expected, out=np.zeros(actual.shape), where=mask)
    np.maximum(ratio, 0.0, out=ratio)
    np.minimum(ratio, 1.0, out=ratio)
    wm = weight * mask
    den = np.add.reduce(wm, axis=1)
    ratio *= wm
    num = np.add.reduce(ratio, axis=1)
    total = np.add.reduce(weight, axis=-1)
    judged = den > 0
    value = np.full(den.shape, NEUTRAL)
    np.divide(total * num, den, out=value, where=judged)
    return value, judged


def team_success(
    actual: FloatArray, expected: FloatArray, weight: FloatArray, members: BoolArray
) -> tuple[FloatArray, BoolArray]:
    """Eq 12 for one task: like :func:`success` but each ratio is ``ra_j / Σ_{members} ra′``
    — the robot's fraction of what the whole team executing the task was expected to achieve.

    Where nothing is judged the value is ``1/n`` (an equal share of n members) and
    ``judged`` is False.
    """
    n = int(members.sum())
    total = expected[members].sum(axis=0)[None, :]  # (1, S)
    value, judged = success(actual, np.broadcast_to(total, actual.shape), weight)
    share = 1.0 / n if n else NEUTRAL
    return np.where(judged, value, share), judged


class Judgement(enum.Enum):
    """Whether a figure was computed or is the explicit neutral value."""

    JUDGED = "judged"
    NOT_JUDGED = "not judged"


@dataclass(frozen=True, slots=True)
class PairAssessment:
    """One robot–task pair: success figures in [0, 1] (eq 11–12, 15) and the verdict."""

    robot: str
    task: str
    tes_ind: float
    tes_tm: float
    otes_ind: float
    otes_tm: float
    rls: float
    tes_status: Judgement
    otes_status: Judgement
    verdict: Verdict

    @property
    def task_score(self) -> float:
        """TS (eq 15) = OTES_tm."""
        return self.otes_tm


@dataclass(frozen=True, slots=True, eq=False)
class Assessment:
    """Monitoring results at one interval: one row per assigned robot–task pair (by task,
    then robot name), plus OTES_ind for every pair with data (``history_*``), which
    reallocation multiplies V by."""

    interval: int
    tasks: tuple[str, ...]
    robots: tuple[str, ...]
    index: Mapping[tuple[str, str], int]  # (robot, task) → row
    tes_ind: FloatArray
    tes_tm: FloatArray
    otes_ind: FloatArray
    otes_tm: FloatArray
    rls: FloatArray
    tes_judged: BoolArray
    otes_judged: BoolArray
    verdict: NDArray[np.int8]
    history_tasks: tuple[str, ...]
    history_robots: tuple[str, ...]
    history_otes_ind: FloatArray
    history_judged: BoolArray

    def pair(self, robot: str, task: str) -> PairAssessment:
        """The figures of ``robot`` for ``task`` (KeyError if it does not hold it)."""
        j = self.index[(robot, task)]
        return PairAssessment(
            robot=robot,
            task=task,
            tes_ind=float(self.tes_ind[j]),
            tes_tm=float(self.tes_tm[j]),
            otes_ind=float(self.otes_ind[j]),
            otes_tm=float(self.otes_tm[j]),
            rls=float(self.rls[j]),
            tes_status=Judgement.JUDGED if self.tes_judged[j] else Judgement.NOT_JUDGED,
            otes_status=Judgement.JUDGED if self.otes_judged[j] else Judgement.NOT_JUDGED,
            verdict=Verdict(int(self.verdict[j])),
        )

    def pairs(self) -> tuple[PairAssessment, ...]:
        """Every assessed pair, by task then robot name."""
        return tuple(self.pair(r, t) for t, r in zip(self.tasks, self.robots, strict=True))

    def verdicts(self) -> dict[tuple[str, str], Verdict]:
        """``(robot, task) → verdict`` for every assessed pair."""
        return {
            (r, t): Verdict(v)
            for r, t, v in zip(self.robots, self.tasks, self.verdict.tolist(), strict=True)
        }

    def failures(self) -> dict[tuple[str, str], Verdict]:
        """Only the CF/PF/PP pairs (what triggers reallocation)."""
        rows = np.flatnonzero(self.verdict >= Verdict.POOR_PERFORMANCE)
        return {(self.robots[k], self.tasks[k]): Verdict(int(self.verdict[k])) for k in rows}

    def task_scores(self, task: str) -> dict[str, float]:
        """TS_ej = OTES_ej,tm (eq 15) for every robot executing ``task``."""
        return {r: float(self.otes_tm[k]) for k, (r, t) in
                enumerate(zip(self.robots, self.tasks, strict=True)) if t == task}

    def overall_success(self, task: str) -> dict[str, float]:
        """OTES_ind of every robot with data for ``task`` (current and past holders), judged
        pairs only."""
        return {
            r: float(v)
            for t, r, v, ok in zip(self.history_tasks, self.history_robots,
                                   self.history_otes_ind, self.history_judged, strict=True)
            if ok and t == task
        }


@dataclass(frozen=True, slots=True, eq=False)
class Monitor:
    """Monitoring configuration: one RA/RU schema per task and the thresholds."""

    config: MonitoringConfig
    schemas: Mapping[str, Schema]
    load_schemas: Mapping[str, Schema]
    tasks: tuple[str, ...]
    weight: FloatArray  # (T, S) w_cat·ka per task, zero-padded
    load_weight: FloatArray  # (T, S_load)

    @classmethod
    def from_team(cls, team: TeamConfig) -> Monitor:
        schemas = {t.name: Schema.achievement(t) for t in team.tasks}
        load = {t.name: Schema.load(t) for t in team.tasks}
        tasks = tuple(t.name for t in team.tasks)
        return cls(team.monitoring, schemas, load, tasks, _pad([schemas[t].weight for t in tasks]),
                   _pad([load[t].weight for t in tasks]))

    def start(self) -> MonitorState:
        """The state before the first interval (N = 0)."""
        s, sl = self.weight.shape[1], self.load_weight.shape[1]
        z, zl = np.zeros((0, s)), np.zeros((0, sl))
        return MonitorState(0, np.zeros(0, np.intp), (), {}, np.zeros(0, bool),
                            np.zeros(0, np.int64), z, z, z, z, zl, zl, zl, zl)

    def batch(self, reports: Iterable[Report]) -> list[TaskBatch]:
        """Group dict-shaped reports into per-task array batches (rows by robot name)."""
        by_task: dict[str, list[Report]] = {}
        for rep in reports:
            if rep.task not in self.schemas:
                raise ValueError(f"report from {rep.robot!r}: unknown task {rep.task!r}")
            by_task.setdefault(rep.task, []).append(rep)
        out = []
        for task in sorted(by_task):
            reps = sorted(by_task[task], key=lambda r: r.robot)
            s, sl = self.schemas[task], self.load_schemas[task]
            out.append(
                TaskBatch(
                    task,
                    tuple(r.robot for r in reps),
                    _rows(s, reps, "achieved"),
                    _rows(s, reps, "expected"),
                    _rows(sl, reps, "load"),
                    _rows(sl, reps, "expected_load"),
                    checked=True,
                )
            )
        return out

    def record_interval(
        self, state: MonitorState, data: Iterable[Report | TaskBatch]
    ) -> MonitorState:
        """Close one monitoring interval: this interval's RA/RA′ (and RU/RU′) per reporting
        robot, added to ORA/ORA′ (eq 8–9).  Pairs without data this interval count as not
        reported (and add nothing).  Returns the new state (``interval`` + 1)."""
        batches = self._batches(data)
        # New pairs get rows at the end.
        index = dict(state.index)
        pair_task = list(state.pair_task.tolist())
        pair_robot = list(state.pair_robot)
        self._add_pairs(batches, index, pair_task, pair_robot)
        p = len(pair_robot)
        ra, ra_exp, ru, ru_exp, reported = self._fill(batches, index, p)
        old = len(state.pair_robot)

        def grow(x: FloatArray) -> FloatArray:
            if old == p:
                return x
            out = np.zeros((p, x.shape[1]))
            out[:old] = x
            return out

        intervals = np.zeros(p, np.int64)
        intervals[:old] = state.intervals
        intervals += reported
        return MonitorState(
            state.interval + 1, np.array(pair_task, np.intp).reshape(p), tuple(pair_robot),
            index, reported, intervals, ra, ra_exp, grow(state.ora) + ra,
            grow(state.ora_exp) + ra_exp, ru, ru_exp, grow(state.oru) + ru,
            grow(state.oru_exp) + ru_exp,
        )

    def window(self, data: Sequence[Iterable[Report | TaskBatch]]) -> MonitorState:
        """The state after recording each interval of ``data`` in turn from :meth:`start`
        — the same arrays, bit for bit, as folding :meth:`record_interval` over them, made
        in one pass.  An OTES window (the manager's, each ``T_m``) is its last few intervals
        recorded afresh; the fold built every intermediate state (index, rows, sums) only
        to drop it, three to four times the work (a fortieth of a Table 1 run)."""
        per = [self._batches(d) for d in data]
        index: dict[tuple[str, str], int] = {}
        pair_task: list[int] = []
        pair_robot: list[str] = []
        for batches in per:
            self._add_pairs(batches, index, pair_task, pair_robot)
        p = len(pair_robot)
        s, sl = self.weight.shape[1], self.load_weight.shape[1]
        # Each sum starts from 0 and adds the intervals in order, element by element: the
        # fold's ``grow(sum) + ra`` (a new pair's earlier intervals are its zero rows).
        ora, ora_exp = np.zeros((p, s)), np.zeros((p, s))
        oru, oru_exp = np.zeros((p, sl)), np.zeros((p, sl))
        intervals = np.zeros(p, np.int64)
        ra, ra_exp, ru, ru_exp = ora.copy(), ora.copy(), oru.copy(), oru.copy()
        reported = np.zeros(p, bool)
        for batches in per:
            ra, ra_exp, ru, ru_exp, reported = self._fill(batches, index, p)
            ora += ra
            ora_exp += ra_exp
            oru += ru
            oru_exp += ru_exp
            intervals += reported
        return MonitorState(
            len(per), np.array(pair_task, np.intp).reshape(p), tuple(pair_robot), index,
            reported, intervals, ra, ra_exp, ora, ora_exp, ru, ru_exp, oru, oru_exp,
        )

    def _batches(self, data: Iterable[Report | TaskBatch]) -> list[TaskBatch]:
        """One interval's data as batches, one per task, each robot in it once (else a
        ValueError naming the task)."""
        items = list(data)
        batches = [b for b in items if isinstance(b, TaskBatch)]
        batches += self.batch(r for r in items if isinstance(r, Report))
        seen: set[str] = set()
        for b in batches:
            if b.task not in self.schemas:
                raise ValueError(f"unknown task {b.task!r}")
            if b.task in seen:
                raise ValueError(f"task {b.task!r}: more than one batch in one interval")
            if len(set(b.robots)) != len(b.robots):
                raise ValueError(f"task {b.task!r}: a robot appears twice in one interval")
            seen.add(b.task)
        return batches

    def _add_pairs(self, batches: Sequence[TaskBatch], index: dict[tuple[str, str], int],
                   pair_task: list[int], pair_robot: list[str]) -> None:
        """Rows at the end for the pairs of ``batches`` not in ``index`` yet."""
        t_index = {t: i for i, t in enumerate(self.tasks)}
        for b in batches:
            for r in b.robots:
                if (b.task, r) not in index:
                    index[(b.task, r)] = len(pair_robot)
                    pair_task.append(t_index[b.task])
                    pair_robot.append(r)

    def _fill(
        self, batches: Sequence[TaskBatch], index: Mapping[tuple[str, str], int], p: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
        """One interval's RA, RA′, RU, RU′ (``p`` rows, by ``index``) and who reported."""
        s, sl = self.weight.shape[1], self.load_weight.shape[1]
        ra, ra_exp = np.zeros((p, s)), np.zeros((p, s))
        ru, ru_exp = np.zeros((p, sl)), np.zeros((p, sl))
        reported = np.zeros(p, bool)
        for b in batches:
            n = len(b.robots)
            w, wl = len(self.schemas[b.task].keys), len(self.load_schemas[b.task].keys)
            rows = np.fromiter((index[(b.task, r)] for r in b.robots), np.intp, n)
            if b.checked:
                ra[rows, :w], ra_exp[rows, :w] = b.achieved, b.expected
                if b.load is not None:
                    ru[rows, :wl] = b.load
                if b.expected_load is not None:
                    ru_exp[rows, :wl] = b.expected_load
            else:
                ra[rows, :w] = _checked(b.achieved, (n, w), f"task {b.task!r} achieved")
                ra_exp[rows, :w] = _checked(b.expected, (n, w), f"task {b.task!r} expected")
                ru[rows, :wl] = _checked(b.load, (n, wl), f"task {b.task!r} load")
                ru_exp[rows, :wl] = _checked(b.expected_load, (n, wl),
                                             f"task {b.task!r} expected_load")
            reported[rows] = True
        return ra, ra_exp, ru, ru_exp, reported

    def assess(
        self,
        state: MonitorState,
        assignment: Mapping[str, Sequence[str]],
        pulse_lost: Collection[str] = (),
    ) -> Assessment:
        """TES/OTES (eq 11–12), RLS, TS (eq 15) and failure detection (eq 13–14, CF) for
        every robot in ``assignment`` (task → robots executing it, e.g.
        ``Allocation.assignment``), using the latest interval of ``state``.

        ``pulse_lost``: robots whose pulse/liveliness is gone (health is an input fact).
        """
        unknown = sorted(set(assignment) - set(self.schemas))
        if unknown:
            raise ValueError(f"assignment names unknown task(s) {unknown!r}")
        t_index = {t: i for i, t in enumerate(self.tasks)}
        m_tasks: list[str] = []
        m_robots: list[str] = []
        for task in sorted(assignment):
            members = sorted(set(assignment[task]))
            m_tasks += [task] * len(members)
            m_robots += members
        m = len(m_robots)
        p = len(state.pair_robot)
        # Gather member rows; a member that never reported maps to an all-zero row p.
        rows = np.fromiter((state.index.get((t, r), p) for t, r in zip(m_tasks, m_robots,
                                                                      strict=True)), np.intp, m)
        g = np.fromiter((t_index[t] for t in m_tasks), np.intp, m)

        missing = rows == p
        some_missing = bool(missing.any())
        safe = np.minimum(rows, p - 1) if p else rows

        def gather(x: NDArray[_T]) -> NDArray[_T]:
            """Members' rows of ``x``; zeros (False) for a member that never reported."""
            if not p:
                return np.zeros((m, *x.shape[1:]), x.dtype)
            out = x[safe]
            if some_missing:
                out[missing] = 0
            return out

        rep = gather(state.reported)
        ra, ra_exp = gather(state.ra), gather(state.ra_exp)
        ora, ora_exp = gather(state.ora), gather(state.ora_exp)
        w = self.weight[g]
        # eq 11 and its overall form.
        tes_ind, tes_j = success(ra, ra_exp, w)
        tes_j &= rep
        tes_ind = np.where(tes_j, tes_ind, NEUTRAL)
        otes_ind, otes_j = success(ora, ora_exp, w)
        rls, _ = success(gather(state.oru), gather(state.oru_exp), self.load_weight[g])
        # eq 12 and its overall form: totals over the task's members.
        n_t = np.bincount(g, minlength=len(self.tasks))
        team_exp = np.zeros((len(self.tasks), ra.shape[1]))
        np.add.at(team_exp, g, ra_exp * rep[:, None])
        team_oexp = np.zeros_like(team_exp)
        np.add.at(team_oexp, g, ora_exp)
        share = 1.0 / np.maximum(n_t[g], 1)
        tes_tm, tes_tm_j = success(ra, team_exp[g], w)
        tes_tm = np.where(tes_tm_j & rep, tes_tm, share)
        otes_tm, otes_tm_j = success(ora, team_oexp[g], w)
        otes_tm = np.where(otes_tm_j, otes_tm, share)
        # Failure detection: eq 14 (PP), eq 13 (PF), then CF (most severe wins).
        cfg = self.config
        verdict = np.full(m, Verdict.OK, np.int8)
        verdict[~(tes_j | otes_j)] = Verdict.NOT_JUDGED
        verdict[otes_j & (otes_ind < cfg.otes_threshold)] = Verdict.POOR_PERFORMANCE
        verdict[tes_j & (tes_ind < cfg.tes_threshold)] = Verdict.PARTIAL_FAILURE
        lost = set(pulse_lost)
        if lost:
            alive = {state.pair_robot[k] for k in np.flatnonzero(state.reported)}
            cf = np.fromiter((r in lost and r not in alive for r in m_robots), bool, m)
            verdict[cf] = Verdict.COMPLETE_FAILURE
        hist, hist_j = success(state.ora, state.ora_exp, self.weight[state.pair_task])
        return Assessment(
            interval=state.interval,
            tasks=tuple(m_tasks),
            robots=tuple(m_robots),
            index={(r, t): k for k, (t, r) in enumerate(zip(m_tasks, m_robots, strict=True))},
            tes_ind=tes_ind, tes_tm=tes_tm, otes_ind=otes_ind, otes_tm=otes_tm, rls=rls,
            tes_judged=tes_j, otes_judged=otes_j, verdict=verdict,
            history_tasks=tuple(self.tasks[i] for i in state.pair_task.tolist()),
            history_robots=state.pair_robot,
            history_otes_ind=hist,
            history_judged=hist_j,
        )


def _pad(rows: Sequence[FloatArray]) -> FloatArray:
    width = max((len(r) for r in rows), default=0)
    out = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def _rows(sch: Schema, reps: Sequence[Report], attr: str) -> FloatArray:
    return np.array(
        [sch.vector(getattr(r, attr), f"report from {r.robot!r} for {sch.task!r} ({attr})")
         for r in reps]
    ).reshape(len(reps), len(sch.keys))


def _checked(x: FloatArray | None, shape: tuple[int, int], what: str) -> FloatArray:
    if x is None:
        return np.zeros(shape)
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    # min ≥ 0 fails on NaN and -inf, a finite max rules out +inf: two reductions instead
    # of two temporaries and np.all/np.any's Python wrappers.
    if a.size and not (a.min() >= 0.0 and math.isfinite(a.max())):
        raise ValueError(f"{what}: values must be finite and ≥ 0")
    return a


#: ρ, m² per sim second: what a working line scanner would at least have mapped while an
#: explorer's scans came back empty although it had work (5 cells of 0.1 m a second).
FLOOR_RATE = 0.05
#: Cap on the speed-up ``v_nom·t_cmd / distance`` of the best-case mapped area (a robot that
#: barely moved), dimensionless.
MAX_SPEEDUP = 10.0

#: η: the share of the best-case swath (2·laser × distance at nominal speed) that an explorer
#: maps anew while it covers unknown space.  Measured in the role tests' harness runs:
#: 0.4–0.9 (the mean ratio of mapped area to 2·laser·v_nom·t over healthy intervals).
SWATH_EFFICIENCY = 0.5


def exploration_rate(laser_range_m: float, nominal_speed_m_per_s: float) -> float:
    """Predicted exploration rate E_0 of eq 16 (m² per sim second) from an explorer's
    capabilities: ``η · 2 · laser range · nominal speed``."""
    return SWATH_EFFICIENCY * 2.0 * laser_range_m * nominal_speed_m_per_s


Role = Literal["explorer", "planner"]


def expected_achievement(
    role: Role,
    *,
    messages_sent: float = 0.0,
    plans_requested: float = 0.0,
    nominal_speed_m_per_s: float = 0.0,
    mapped_m2: float = 0.0,
    driven_m: float = 0.0,
    work_s: float = 0.0,
    commanded_s: float = 0.0,
    blind_s: float = 0.0,
) -> dict[str, dict[str, float]]:
    """Best-case achievement RA′ (eq 7; summed to ORA′ by eq 9) of one robot over one
    monitoring interval, from what it did in that interval — the values the workers report
    (:mod:`agents.brains.achievement`), ``{category: {sub-category: ra′}}``.

    ``role`` picks the sub-categories (what the runtime's explorer and planner report;
    arguments of the other role are ignored):

    * ``"explorer"``, from ``nominal_speed_m_per_s`` v_nom (the robot's VOM
      ``act.base_performance``), ``mapped_m2`` (area it newly mapped), ``driven_m`` (distance
      driven), ``work_s`` t_work (s with a job), ``commanded_s`` t_cmd (s with a path
      commanded), ``blind_s`` t_blind (s with work while its scans came back empty):

      - ``sense.area`` (m²) = ``mapped · min(v_nom·t_cmd / driven, MAX_SPEEDUP) +
        FLOOR_RATE · t_blind`` — what it would have mapped at its nominal speed (a line
        scanner on the move maps at a rate proportional to its speed), plus the floor ρ a
        working scanner maps while this one saw nothing.  Having driven nothing, the factor
        is MAX_SPEEDUP if a path was commanded, else 0; having mapped nothing (driving
        through known space) it expects only the floor;
      - ``act.distance`` (m) = ``v_nom · t_work``;
      - ``act.speed`` (m/s) = ``v_nom`` if a path was commanded (t_cmd > 0), else 0;
      - ``comm.acked`` (messages) = ``messages_sent`` (map patches sent).
    * ``"planner"``: ``plan.plans`` = ``plans_requested`` (explorers asking for work),
      ``comm.acked`` = ``messages_sent`` (area assignments sent).

    An expectation of 0 leaves the sub-category not judged (module docstring).  Inputs are
    not checked here: the monitor rejects a negative or non-finite RA′ (:meth:`Schema.vector`).

    Why ``sense.area`` scales what was mapped instead of being the capability figure
    ``E_0 · t`` (:func:`exploration_rate`) alone: measured on the in-test worlds (16 m and
    38.4 m, healthy teams), ``mapped / (E_0 · t)`` per interval had p10 0.1–0.3, minima near
    0 and p90 2–6 — with t the time a frontier lay within laser range, or the time the last
    scan found new cells — and every healthy run raised false PF and PP (clutter limits the
    swath far below 2·laser; cleaning up a local world's edges maps little while moving).
    The area a healthy scanner maps depends on the world more than on the robot, so the
    best case keeps the world's part (what was mapped) and takes the robot's part from its
    capability (nominal speed over actual).  This is a model difference from the paper.
    """
    if role == "planner":
        return {"plan": {"plans": float(plans_requested)},
                "comm": {"acked": float(messages_sent)}}
    if role != "explorer":
        raise ValueError(f"no RA′ for role {role!r} (known: explorer, planner)")
    nominal = nominal_speed_m_per_s * commanded_s
    if driven_m > 0:
        factor = min(nominal / driven_m, MAX_SPEEDUP)
    else:
        factor = MAX_SPEEDUP if nominal > 0 else 0.0
    return {
        "sense": {"area": mapped_m2 * factor + FLOOR_RATE * blind_s},
        "act": {"distance": nominal_speed_m_per_s * work_s,
                "speed": nominal_speed_m_per_s if commanded_s > 0 else 0.0},
        "comm": {"acked": float(messages_sent)},
    }
