"""Performance monitoring and failure detection (paper §6.1, eq 7–16).

The manager calls this every ``T_m`` (sim seconds).  Each interval it hands the achievements
RA (eq 7) and best-case expectations RA′ it has for the robots executing each task;
:meth:`Monitor.record_interval` returns a new :class:`MonitorState` with the interval's
values and the sums ORA, ORA′ over all N intervals so far (eq 8–9).
:meth:`Monitor.assess` turns a state into TES_ind (eq 11), TES_tm (eq 12), their overall
forms OTES_ind / OTES_tm, RLS, the task score TS (eq 15) and a :class:`Verdict` per robot
(CF, PF eq 13, PP eq 14).  Nothing here reads a clock: time is in the inputs.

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

import numpy as np
from numpy.typing import NDArray

from agents.coordination.team import (
    ACHIEVEMENT_CATEGORIES,
    Category,
    MonitoringConfig,
    RobotConfig,
    TaskConfig,
    TeamConfig,
)

__all__ = [
    "NEUTRAL",
    "Assessment",
    "Judgement",
    "Monitor",
    "MonitorState",
    "PairAssessment",
    "Report",
    "Schema",
    "TaskBatch",
    "Verdict",
    "estimated_completion",
    "expected_achievement",
    "success",
    "team_success",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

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


@dataclass(frozen=True, slots=True, eq=False)
class _Ledger:
    """One task's instantaneous and summed values per robot row (eq 8–9)."""

    robots: tuple[str, ...]
    index: Mapping[str, int]
    reported: BoolArray  # (n,) reported in the latest interval
    intervals: NDArray[np.int64]  # (n,) intervals with a report, N
    ra: FloatArray  # (n, S)
    ra_exp: FloatArray
    ora: FloatArray
    ora_exp: FloatArray
    ru: FloatArray  # (n, S_load)
    ru_exp: FloatArray
    oru: FloatArray
    oru_exp: FloatArray

    @classmethod
    def empty(cls, s: int, s_load: int) -> _Ledger:
        z, zl = np.zeros((0, s)), np.zeros((0, s_load))
        return cls((), {}, np.zeros(0, bool), np.zeros(0, np.int64), z, z, z, z, zl, zl, zl, zl)


@dataclass(frozen=True, slots=True, eq=False)
class MonitorState:
    """Accumulated monitoring data: ``interval`` intervals recorded so far (N)."""

    interval: int
    ledgers: Mapping[str, _Ledger]

    def overall(self, task: str, robot: str) -> tuple[FloatArray, FloatArray]:
        """ORA and ORA′ (eq 8–9) of ``robot`` for ``task`` in the task's schema order."""
        led = self.ledgers[task]
        j = led.index[robot]
        return led.ora[j].copy(), led.ora_exp[j].copy()


def success(
    actual: FloatArray, expected: FloatArray, weight: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Eq 11 for rows of ``actual``/``expected`` (n, S) with weights ``w_cat·ka`` (S,).

    Returns ``(value, judged)``: ``Σw · Σ_judged w·clip(ra/ra′) / Σ_judged w`` over the
    sub-categories with ra′ > 0, and :data:`NEUTRAL` where none is judged.  Also RLS (with RU,
    RU′) and, with ORA/ORA′, OTES_ind.
    """
    mask = expected > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(mask, np.clip(actual / np.where(mask, expected, 1.0), 0.0, 1.0), 0.0)
    den = (mask * weight).sum(axis=1)
    num = (ratio * weight).sum(axis=1)
    judged = den > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.where(judged, weight.sum() * num / np.where(judged, den, 1.0), NEUTRAL)
    return value, judged


def team_success(
    actual: FloatArray, expected: FloatArray, weight: FloatArray, members: BoolArray
) -> tuple[FloatArray, BoolArray]:
    """Eq 12: like :func:`success` but each ratio is ``ra_j / Σ_{members} ra′`` — the robot's
    fraction of what the whole team executing the task was expected to achieve.

    Rows not in ``members`` get a value too (against the members' total).  Where nothing is
    judged the value is ``1/n`` (an equal share of n members) and ``judged`` is False.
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
class _TaskResult:
    robots: tuple[str, ...]  # members (assigned robots), by name
    tes_ind: FloatArray
    tes_tm: FloatArray
    otes_ind: FloatArray
    otes_tm: FloatArray
    rls: FloatArray
    tes_judged: BoolArray
    otes_judged: BoolArray
    verdict: NDArray[np.int8]
    all_robots: tuple[str, ...]  # every ledger row (members and past holders)
    all_otes_ind: FloatArray
    all_otes_judged: BoolArray


@dataclass(frozen=True, slots=True, eq=False)
class Assessment:
    """Monitoring results for every assigned robot–task pair at one interval."""

    interval: int
    results: Mapping[str, _TaskResult]

    def pair(self, robot: str, task: str) -> PairAssessment:
        """The figures of ``robot`` for ``task`` (KeyError if it does not hold it)."""
        res = self.results[task]
        try:
            j = res.robots.index(robot)
        except ValueError:
            raise KeyError((robot, task)) from None
        return PairAssessment(
            robot=robot,
            task=task,
            tes_ind=float(res.tes_ind[j]),
            tes_tm=float(res.tes_tm[j]),
            otes_ind=float(res.otes_ind[j]),
            otes_tm=float(res.otes_tm[j]),
            rls=float(res.rls[j]),
            tes_status=Judgement.JUDGED if res.tes_judged[j] else Judgement.NOT_JUDGED,
            otes_status=Judgement.JUDGED if res.otes_judged[j] else Judgement.NOT_JUDGED,
            verdict=Verdict(int(res.verdict[j])),
        )

    def pairs(self) -> tuple[PairAssessment, ...]:
        """Every assessed pair, by task then robot name."""
        return tuple(self.pair(r, t) for t in sorted(self.results) for r in
                     self.results[t].robots)

    def verdicts(self) -> dict[tuple[str, str], Verdict]:
        """``(robot, task) → verdict`` for every assessed pair."""
        out: dict[tuple[str, str], Verdict] = {}
        for t in sorted(self.results):
            res = self.results[t]
            for r, v in zip(res.robots, res.verdict.tolist(), strict=True):
                out[(r, t)] = Verdict(v)
        return out

    def failures(self) -> dict[tuple[str, str], Verdict]:
        """Only the CF/PF/PP pairs (what triggers reallocation)."""
        return {k: v for k, v in self.verdicts().items() if v.failed}

    def task_scores(self, task: str) -> dict[str, float]:
        """TS_ej = OTES_ej,tm (eq 15) for every robot executing ``task``."""
        res = self.results[task]
        return dict(zip(res.robots, res.otes_tm.tolist(), strict=True))

    def overall_success(self, task: str) -> dict[str, float]:
        """OTES_ind of every robot with data for ``task`` (current and past holders), judged
        rows only — what reallocation multiplies V by."""
        res = self.results[task]
        return {
            r: float(v)
            for r, v, ok in zip(res.all_robots, res.all_otes_ind, res.all_otes_judged,
                                strict=True)
            if ok
        }


@dataclass(frozen=True, slots=True, eq=False)
class Monitor:
    """Monitoring configuration: one RA/RU schema per task and the thresholds."""

    config: MonitoringConfig
    schemas: Mapping[str, Schema]
    load_schemas: Mapping[str, Schema]

    @classmethod
    def from_team(cls, team: TeamConfig) -> Monitor:
        return cls(
            config=team.monitoring,
            schemas={t.name: Schema.achievement(t) for t in team.tasks},
            load_schemas={t.name: Schema.load(t) for t in team.tasks},
        )

    def start(self) -> MonitorState:
        """The state before the first interval (N = 0)."""
        return MonitorState(
            0,
            {
                t: _Ledger.empty(len(s.keys), len(self.load_schemas[t].keys))
                for t, s in self.schemas.items()
            },
        )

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
                )
            )
        return out

    def record_interval(
        self, state: MonitorState, data: Iterable[Report | TaskBatch]
    ) -> MonitorState:
        """Close one monitoring interval: this interval's RA/RA′ (and RU/RU′) per reporting
        robot, added to ORA/ORA′ (eq 8–9).  Robots without data this interval are marked as
        not reported.  Returns the new state (``interval`` + 1)."""
        items = list(data)
        batches = [b for b in items if isinstance(b, TaskBatch)]
        batches += self.batch(r for r in items if isinstance(r, Report))
        by_task: dict[str, TaskBatch] = {}
        for b in batches:
            if b.task in by_task:
                raise ValueError(f"task {b.task!r}: more than one batch in one interval")
            by_task[b.task] = b
        ledgers = dict(state.ledgers)
        for task, led in state.ledgers.items():
            got = by_task.pop(task) if task in by_task else None
            ledgers[task] = self._update(led, got) if got is not None else _idle(led)
        if by_task:
            raise ValueError(f"unknown task(s) {sorted(by_task)!r}")
        return MonitorState(state.interval + 1, ledgers)

    def _update(self, led: _Ledger, b: TaskBatch) -> _Ledger:
        s, sl = len(self.schemas[b.task].keys), len(self.load_schemas[b.task].keys)
        n_in = len(b.robots)
        if len(set(b.robots)) != n_in:
            raise ValueError(f"task {b.task!r}: a robot appears twice in one interval")
        ach = _checked(b.achieved, (n_in, s), f"task {b.task!r} achieved")
        exp = _checked(b.expected, (n_in, s), f"task {b.task!r} expected")
        ld = _checked(b.load, (n_in, sl), f"task {b.task!r} load")
        lde = _checked(b.expected_load, (n_in, sl), f"task {b.task!r} expected_load")
        new = [r for r in b.robots if r not in led.index]
        if new:
            robots = tuple(sorted((*led.robots, *new)))
            old_rows = np.array([robots.index(r) for r in led.robots], dtype=np.intp)
            n = len(robots)

            def grow(a: FloatArray) -> FloatArray:
                out = np.zeros((n, a.shape[1]))
                out[old_rows] = a
                return out

            intervals = np.zeros(n, np.int64)
            intervals[old_rows] = led.intervals
            led = _Ledger(robots, {r: k for k, r in enumerate(robots)}, np.zeros(n, bool),
                          intervals, grow(led.ra), grow(led.ra_exp), grow(led.ora),
                          grow(led.ora_exp), grow(led.ru), grow(led.ru_exp), grow(led.oru),
                          grow(led.oru_exp))
        rows = np.fromiter((led.index[r] for r in b.robots), np.intp, n_in)
        n = len(led.robots)

        def place(x: FloatArray) -> FloatArray:
            out = np.zeros((n, x.shape[1]))
            out[rows] = x
            return out

        reported = np.zeros(n, bool)
        reported[rows] = True
        intervals = led.intervals.copy()
        intervals[rows] += 1
        ra, ra_exp, ru, ru_exp = place(ach), place(exp), place(ld), place(lde)
        return _Ledger(led.robots, led.index, reported, intervals, ra, ra_exp,
                       led.ora + ra, led.ora_exp + ra_exp, ru, ru_exp,
                       led.oru + ru, led.oru_exp + ru_exp)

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
        lost = set(pulse_lost)
        reported_any: set[str] = set()
        for led in state.ledgers.values():
            reported_any.update(np.asarray(led.robots, dtype=object)[led.reported].tolist())
        cfg = self.config
        results: dict[str, _TaskResult] = {}
        for task in sorted(assignment):
            if task not in state.ledgers:
                raise ValueError(f"assignment names unknown task {task!r}")
            led = state.ledgers[task]
            w = self.schemas[task].weight
            wl = self.load_schemas[task].weight
            members = tuple(sorted(set(assignment[task])))
            has_row = [r in led.index for r in members]
            if all(has_row):
                rows = np.fromiter((led.index[r] for r in members), np.intp, len(members))
                sub = _select(led, rows)
            else:
                sub = _select_padded(led, members)
            m_all = np.ones(len(members), bool)
            tes_ind, tes_j = success(sub.ra, sub.ra_exp, w)
            tes_j &= sub.reported
            tes_ind = np.where(tes_j, tes_ind, NEUTRAL)
            tes_tm, _ = team_success(sub.ra, sub.ra_exp, w, sub.reported)
            tes_tm = np.where(sub.reported, tes_tm, 1.0 / max(1, len(members)))
            otes_ind, otes_j = success(sub.ora, sub.ora_exp, w)
            otes_tm, _ = team_success(sub.ora, sub.ora_exp, w, m_all)
            rls, _ = success(sub.oru, sub.oru_exp, wl)
            verdict = np.full(len(members), Verdict.OK, np.int8)
            verdict[~(tes_j | otes_j)] = Verdict.NOT_JUDGED
            verdict[otes_j & (otes_ind < cfg.otes_threshold)] = Verdict.POOR_PERFORMANCE
            verdict[tes_j & (tes_ind < cfg.tes_threshold)] = Verdict.PARTIAL_FAILURE
            cf = np.fromiter((r in lost and r not in reported_any for r in members), bool,
                             len(members))
            verdict[cf] = Verdict.COMPLETE_FAILURE
            all_otes, all_j = success(led.ora, led.ora_exp, w)
            results[task] = _TaskResult(
                members, tes_ind, tes_tm, otes_ind, otes_tm, rls,
                tes_j, otes_j, verdict, led.robots, all_otes, all_j,
            )
        return Assessment(state.interval, results)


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
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{what}: values must be finite and ≥ 0")
    return a


def _idle(led: _Ledger) -> _Ledger:
    """A ledger for an interval in which no robot reported for the task."""
    z, zl = np.zeros_like(led.ra), np.zeros_like(led.ru)
    return _Ledger(led.robots, led.index, np.zeros(len(led.robots), bool), led.intervals,
                   z, z, led.ora, led.ora_exp, zl, zl, led.oru, led.oru_exp)


def _select(led: _Ledger, rows: NDArray[np.intp]) -> _Ledger:
    return _Ledger(
        tuple(led.robots[k] for k in rows), {}, led.reported[rows], led.intervals[rows],
        led.ra[rows], led.ra_exp[rows], led.ora[rows], led.ora_exp[rows],
        led.ru[rows], led.ru_exp[rows], led.oru[rows], led.oru_exp[rows],
    )


def _select_padded(led: _Ledger, members: tuple[str, ...]) -> _Ledger:
    """Like :func:`_select`, with all-zero rows for members that never reported."""
    n = len(members)
    src = np.array([led.index.get(r, -1) for r in members], dtype=np.intp)
    have = src >= 0

    def pick(a: FloatArray) -> FloatArray:
        out = np.zeros((n, a.shape[1]))
        out[have] = a[src[have]]
        return out

    reported = np.zeros(n, bool)
    reported[have] = led.reported[src[have]]
    intervals = np.zeros(n, np.int64)
    intervals[have] = led.intervals[src[have]]
    return _Ledger(members, {}, reported, intervals, pick(led.ra), pick(led.ra_exp),
                   pick(led.ora), pick(led.ora_exp), pick(led.ru), pick(led.ru_exp),
                   pick(led.oru), pick(led.oru_exp))


def estimated_completion(
    exploration_time: float,
    unexplored_current: float,
    unexplored_new: float,
    explored: float,
    predicted_rate: float,
    period: float,
) -> float:
    """ECT_k of eq 16, sim seconds.

    ``exploration_time`` t_ek (s), ``unexplored_current`` Ā_ck and ``unexplored_new`` Ā_n′k
    (m²), ``explored`` A_0 (m², total area explored by explorer k), ``predicted_rate`` E_0
    (m²/s), ``period`` T_m (s).  Uses the explorer's measured rate A_0 / t_ek once it has
    explored for longer than T_m, the predicted rate before.  Returns ``math.inf`` when the
    rate in use is 0 and area remains (the explorer will never finish).
    """
    for name, v in (("exploration_time", exploration_time), ("unexplored_current",
                    unexplored_current), ("unexplored_new", unexplored_new),
                    ("explored", explored), ("predicted_rate", predicted_rate)):
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be finite and ≥ 0, got {v!r}")
    remaining = unexplored_current + unexplored_new
    if remaining == 0:
        return 0.0
    if exploration_time > period:
        return exploration_time * remaining / explored if explored > 0 else math.inf
    return remaining / predicted_rate if predicted_rate > 0 else math.inf


def expected_achievement(
    robot: RobotConfig,
    task: str,
    dt: float,
    *,
    messages_sent: float = 0.0,
    plans_requested: float = 0.0,
    new_area_available: bool = True,
) -> dict[str, dict[str, float]]:
    """Best-case RA′ for one interval of ``dt`` sim seconds, from the robot's own VOM.

    * ``explorer``: ``sense.area`` = swath 2·laser range × nominal speed × dt (m²; 0 when
      ``new_area_available`` is False, e.g. while travelling through explored space),
      ``act.distance`` = nominal speed × dt (m), ``act.speed`` = nominal speed (m/s),
      ``comm.acked`` = messages sent.
    * ``planner``: ``plan.plans`` = plans requested, ``comm.acked`` = messages sent.
    * any other task: ``comm.acked`` only.
    """
    if not math.isfinite(dt) or dt < 0:
        raise ValueError(f"dt must be finite and ≥ 0, got {dt!r}")
    out: dict[str, dict[str, float]] = {"comm": {"acked": float(messages_sent)}}
    if task == "explorer":
        swath = 2.0 * robot.laser_range
        out["sense"] = {"area": swath * robot.speed * dt if new_area_available else 0.0}
        out["act"] = {"distance": robot.speed * dt, "speed": robot.speed}
    elif task == "planner":
        out["plan"] = {"plans": float(plans_requested)}
    return out
