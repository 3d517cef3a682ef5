"""Task reallocation TR (paper §6.2): re-rank by ``V · OTES_ind``, apply rules 1–6 in
priority order, then steps 6–9 of devolution.

Decisions on what the paper leaves open:

* **Updated value.**  ``V′_ij = V_ij · OTES_ij,ind`` where V is the devolution value (eq 4)
  and OTES_ind the robot's overall individual success for that task (in [0, 1]).  Pairs
  without a judged OTES (the robot never executed the task, or nothing was expected yet) keep
  ``V′ = V``.  V′ is always computed from the devolution V, never from a previous V′, so
  repeated reallocations do not compound and a reallocation with the same inputs is a no-op.
* **What persists.**  Removals from the capability matrix (rule 1 for CF robots, rule 2 for
  a PF robot's failed task) are permanent: a dead robot stays dead and faulty hardware does
  not heal.  A PF robot's demotion for its other tasks (rule 3) persists too (in
  ``Allocation.demoted``).  A PP robot's demotion (rule 4) holds for this reallocation only;
  afterwards its low OTES keeps it low through V′, and it can climb back if it improves.
* **Rule priority.**  Rules are applied in the paper's order and a higher-priority rule wins:
  a PF/PP robot moved to the bottom by rules 3–4 is not promoted by rule 5.  Within each
  group (promoted, normal, bottom) robots are ranked by V′ descending, then name.
* **Rule 5 input** is ``needs_drive``: task → the drive some of its work needs *now* (e.g.
  ``{"explorer": "tracked"}`` while bog local worlds remain); robots with that drive go to
  the top of the task's row.
* **Rule 6 input** is ``remaining``: task → how many robots the group task can still use
  (e.g. unexplored local worlds left for ``explorer``); the quantity becomes
  ``min(team quantity, remaining)``.  Tasks not named keep the team file's quantity.
* **Spares.**  Step 8 runs over the whole re-ranked matrix, so unassigned workers (spares)
  fill vacancies left by removed robots.
"""

from __future__ import annotations

import enum
from collections.abc import Collection, Mapping
from dataclasses import dataclass

import numpy as np

from agents.coordination.devolution import (
    Allocation,
    IntArray,
    assign,
    rank,
    task_order,
    utilisation,
)
from agents.coordination.monitoring import Assessment, Verdict
from agents.coordination.team import Drive

__all__ = ["Outcome", "Reallocation", "RobotChange", "reallocate"]

_PROMOTED, _NORMAL, _BOTTOM = 0, 1, 2


class Outcome(enum.Enum):
    """What happened to a robot in a reallocation.

    For CF/PF/PP robots (§6.2, last paragraph): ``ANOTHER_TASK``, ``KEPT_TASK`` (PP only) or
    ``NO_TASK``.  For the others, only when their tasks changed: ``JOINED`` (a spare brought
    in), ``LEFT`` (now a spare) or ``CHANGED``.
    """

    NO_TASK = "no task"
    ANOTHER_TASK = "another task"
    KEPT_TASK = "kept its task"
    JOINED = "joined"
    LEFT = "left"
    CHANGED = "changed"


@dataclass(frozen=True, slots=True)
class RobotChange:
    """One robot's change: tasks before and after, its failure verdict (if any), the
    outcome and one reason per rule or step that moved it."""

    robot: str
    before: tuple[str, ...]
    after: tuple[str, ...]
    verdict: Verdict | None
    failed_task: str | None
    outcome: Outcome
    reasons: tuple[str, ...]


@dataclass(frozen=True, slots=True, eq=False)
class Reallocation:
    """The result of :func:`reallocate`: the new allocation and every robot's change."""

    allocation: Allocation
    changes: tuple[RobotChange, ...]

    @property
    def changed(self) -> bool:
        """True if any robot's tasks changed."""
        return any(c.before != c.after for c in self.changes)

    def change(self, robot: str) -> RobotChange | None:
        """The change entry of ``robot`` (None if it was not affected)."""
        for c in self.changes:
            if c.robot == robot:
                return c
        return None

    def to_json(self) -> dict[str, object]:
        """JSON-ready summary: the new allocation plus the changes."""
        out = self.allocation.to_json()
        out["changes"] = [
            {
                "robot": c.robot,
                "before": list(c.before),
                "after": list(c.after),
                "verdict": c.verdict.name if c.verdict is not None else None,
                "failed_task": c.failed_task,
                "outcome": c.outcome.value,
                "reasons": list(c.reasons),
            }
            for c in self.changes
        ]
        return out


def reallocate(
    allocation: Allocation,
    assessment: Assessment,
    *,
    needs_drive: Mapping[str, Drive] | None = None,
    remaining: Mapping[str, int] | None = None,
    complete_failures: Collection[str] = (),
) -> Reallocation:
    """Task reallocation (§6.2).

    ``assessment`` supplies OTES_ind per robot–task pair and the CF/PF/PP verdicts of the
    robots holding tasks; ``complete_failures`` adds robots known dead that hold no task
    (spares with no pulse).  ``needs_drive`` feeds rule 5, ``remaining`` rule 6.
    """
    needs_drive = dict(needs_drive or {})
    remaining = dict(remaining or {})
    a = allocation.arrays
    team = allocation.team
    tasks, robots = a.tasks, a.robots
    t_index = {t: i for i, t in enumerate(tasks)}
    r_index = {r: j for j, r in enumerate(robots)}
    for name, mapping in (("needs_drive", needs_drive), ("remaining", remaining)):
        unknown = sorted(set(mapping) - set(tasks))
        if unknown:
            raise ValueError(f"{name} names unknown task(s) {unknown!r}")
    for task, n in remaining.items():
        if n < 0:
            raise ValueError(f"remaining[{task!r}] must be ≥ 0, got {n!r}")

    # Re-rank: V' = V · OTES_ind.
    factor = np.ones_like(allocation.base_value)
    hist = assessment
    n_hist = len(hist.history_robots)
    ti = np.fromiter((t_index.get(t, -1) for t in hist.history_tasks), np.intp, n_hist)
    rj = np.fromiter((r_index.get(r, -1) for r in hist.history_robots), np.intp, n_hist)
    keep = (ti >= 0) & (rj >= 0) & hist.history_judged
    factor[ti[keep], rj[keep]] = hist.history_otes_ind[keep]
    value = allocation.base_value * factor

    verdicts = {k: v for k, v in assessment.verdicts().items() if k[0] in r_index}
    cf = {r for (r, _), v in verdicts.items() if v is Verdict.COMPLETE_FAILURE}
    cf |= {r for r in complete_failures if r in r_index}
    pf = {(r, t) for (r, t), v in verdicts.items()
          if v is Verdict.PARTIAL_FAILURE and r not in cf}
    pp = {(r, t) for (r, t), v in verdicts.items()
          if v is Verdict.POOR_PERFORMANCE and r not in cf}

    capable = allocation.capable.copy()
    group = np.full(capable.shape, _NORMAL, dtype=np.intp)
    # Rule 1: CF robots leave every task.
    for r in cf:
        capable[:, r_index[r]] = False
    # Rule 2: PF robots lose the failed task's row.
    for r, t in pf:
        capable[t_index[t], r_index[r]] = False
    # Rule 3: PF robots go to the bottom of every other task (persistent).
    demoted = set(allocation.demoted) | {(t2, r) for r, t in pf for t2 in tasks if t2 != t}
    demoted = {(t, r) for t, r in demoted if r not in cf}
    for t, r in demoted:
        group[t_index[t], r_index[r]] = _BOTTOM
    # Rule 4: PP robots go to the bottom of their current task.
    for r, t in pp:
        group[t_index[t], r_index[r]] = _BOTTOM
    # Rule 5: promote robots with the drive a task needs now (below rules 1-4).
    for t, d in needs_drive.items():
        i = t_index[t]
        group[i] = np.where((a.drive == d) & (group[i] != _BOTTOM), _PROMOTED, group[i])
    # Rule 6: quantities follow the group task's progress.
    quantity = {t.name: t.quantity for t in team.tasks}
    for t, n in remaining.items():
        quantity[t] = min(quantity[t], n)

    ranking = rank(capable, value, group)  # re-ranked matrix
    order = task_order(tasks, capable)  # step 6
    assignment = assign(a, capable, ranking, order, quantity,
                        team.devolution.max_tasks_per_robot)  # step 8
    new = Allocation(
        team=team,
        arrays=a,
        capable=capable,
        suitability=allocation.suitability,
        load_handling=allocation.load_handling,
        task_diversity=allocation.task_diversity,
        base_value=allocation.base_value,
        value=value,
        ranking=ranking,
        task_order=order,
        quantity=quantity,
        assignment=assignment,
        utilisation=utilisation(a, assignment),  # step 9
        demoted=frozenset(demoted),
    )
    changes = _changes(allocation, new, verdicts, cf, pf, pp, group, needs_drive)
    return Reallocation(new, changes)


def _held(a: Allocation) -> dict[str, tuple[str, ...]]:
    """robot → tasks it holds, in task order."""
    out: dict[str, tuple[str, ...]] = {}
    for t in a.task_order:
        for r in a.assignment[t]:
            out[r] = (*out.get(r, ()), t)
    return out


def _changes(
    old: Allocation,
    new: Allocation,
    verdicts: Mapping[tuple[str, str], Verdict],
    cf: set[str],
    pf: set[tuple[str, str]],
    pp: set[tuple[str, str]],
    group: IntArray,
    needs_drive: Mapping[str, str],
) -> tuple[RobotChange, ...]:
    otes_thr = old.team.monitoring.otes_threshold
    failed_of: dict[str, tuple[Verdict, str | None]] = {r: (Verdict.COMPLETE_FAILURE, None)
                                                        for r in cf}
    for r, t in sorted(pf):
        failed_of.setdefault(r, (Verdict.PARTIAL_FAILURE, t))
    for r, t in sorted(pp):
        failed_of.setdefault(r, (Verdict.POOR_PERFORMANCE, t))
    out: list[RobotChange] = []
    t_index = {t: i for i, t in enumerate(new.tasks)}
    held_before = _held(old)
    held_after = _held(new)
    for j, robot in enumerate(new.robots):
        before, after = held_before.get(robot, ()), held_after.get(robot, ())
        failure = failed_of.get(robot)
        if before == after and failure is None:
            continue
        reasons: list[str] = []
        verdict, ftask = failure if failure is not None else (None, None)
        if verdict is Verdict.COMPLETE_FAILURE:
            reasons.append("complete failure: removed from every task (rule 1)")
        elif verdict is Verdict.PARTIAL_FAILURE:
            others = [t for t in new.tasks if t != ftask and new.capable[t_index[t], j]]
            reasons.append(
                f"partial failure in {ftask}: deleted from the {ftask} row (rule 2)"
                + (f", moved to the bottom for {', '.join(others)} (rule 3)" if others else "")
            )
        elif verdict is Verdict.POOR_PERFORMANCE:
            reasons.append(
                f"poor performance in {ftask} (OTES_ind below OTES_T = {otes_thr:g}): "
                f"moved to the bottom for {ftask} (rule 4)"
            )
        for t in after:
            if t in before:
                continue
            i = t_index[t]
            pos = int(np.flatnonzero(new.ranking[i] == j)[0]) + 1
            why = f"assigned {t} (rank {pos}, V′ = {new.value[i, j]:.3g})"
            if group[i, j] == _PROMOTED:
                why += f", promoted: {t} needs a {needs_drive[t]} drive now (rule 5)"
            reasons.append(why)
        for t in before:
            if t in after or verdict is Verdict.COMPLETE_FAILURE or t == ftask:
                continue
            i = t_index[t]
            if not new.capable[i, j]:
                reasons.append(f"no longer in the {t} row")
                continue
            pos = int(np.flatnonzero(new.ranking[i] == j)[0])
            if new.quantity[t] < old.quantity[t] and pos >= new.quantity[t]:
                reasons.append(
                    f"{t} quantity reduced from {old.quantity[t]} to {new.quantity[t]} "
                    "by group-task progress (rule 6)"
                )
            elif pos < new.quantity[t]:
                reasons.append(
                    f"left {t}: holds max_tasks_per_robot = "
                    f"{new.team.devolution.max_tasks_per_robot} tasks taken earlier in task order"
                )
            elif any(group[i, k] == _PROMOTED for k in new.ranking[i, : new.quantity[t]]):
                reasons.append(f"outranked for {t} by robots promoted for a "
                               f"{needs_drive.get(t, 'special')} drive (rule 5)")
            else:
                reasons.append(f"outranked for {t} after re-ranking by V·OTES_ind")
        if verdict is None:
            outcome = (Outcome.JOINED if not before else
                       Outcome.LEFT if not after else Outcome.CHANGED)
        elif verdict is Verdict.COMPLETE_FAILURE or not after:
            outcome = Outcome.NO_TASK
        elif ftask in after:
            outcome = Outcome.KEPT_TASK
        else:
            outcome = Outcome.ANOTHER_TASK
        if verdict is not None and verdict is not Verdict.COMPLETE_FAILURE:
            reasons.append(
                {Outcome.NO_TASK: "now holds no task",
                 Outcome.KEPT_TASK: f"kept {ftask}: still ranked within its quantity",
                 Outcome.ANOTHER_TASK: f"now holds {', '.join(after)}"}[outcome]
            )
        out.append(RobotChange(robot, before, after, verdict, ftask, outcome, tuple(reasons)))
    del verdicts
    return tuple(out)
