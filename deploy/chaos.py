"""Chaos runs: faults that pile up, workers *and* managers, at sim times drawn from a seed.

:func:`draw` makes each run's fault schedule (pure: a seeded generator, no clock); the
faults go into the scenario's ``[[failures]]`` so the driver injects them at exact sim
times with real signals — a SIGKILL, or a SIGSTOP followed by a SIGCONT ``hang_s`` later —
or a real link cut: the robot alone on a host in a network namespace of its own, that
host's link taken down and brought up again ``hang_s`` later (:mod:`deploy.netns`), and the
run is as deterministic as any other.  :func:`judge` reads one run's results and
says whether it did what a fault-tolerant team must: complete, or end with the clear
``no_manager`` result exactly when no manager-capable robot was left (``stalled`` with
``ended_because`` "no planner-capable robot alive" exactly when no planner-capable one
was); lose no acknowledged
cell; accept no stale manager; detect no failure that was not injected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.coordination import devolve
from agents.coordination.team import TeamConfig
from deploy.scenario import FailureSpec, Scenario
from protocol.messages import NO_PLANNER


@dataclass(frozen=True, slots=True)
class ChaosPlan:
    run: int
    seed: int
    failures: tuple[FailureSpec, ...]

    @property
    def killed(self) -> tuple[str, ...]:
        return tuple(f.robot for f in self.failures if f.kind == "complete_failure")

    @property
    def hung(self) -> tuple[str, ...]:
        return tuple(f.robot for f in self.failures if f.kind == "hang")

    @property
    def cut(self) -> tuple[str, ...]:
        return tuple(f.robot for f in self.failures if f.kind == "cut")


def draw(
    robots: tuple[str, ...],
    *,
    runs: int,
    seed: int,
    kills: int,
    hangs: int,
    cuts: int = 0,
    window_s: tuple[float, float] = (20.0, 300.0),
    hang_s: float = 30.0,
    scripted: tuple[FailureSpec, ...] = (),
) -> list[ChaosPlan]:
    """``runs`` schedules: ``kills`` SIGKILLs, ``hangs`` SIGSTOP/SIGCONT pairs and ``cuts``
    link cut/heal pairs of distinct robots (workers and grandmothers alike), at times
    uniform in ``window_s`` rounded to 0.5 s, from ``numpy.random.default_rng([seed, run])``
    (with no cuts, the same schedules as before cuts existed).

    ``scripted``: failures every run keeps (a scenario's own: the paper's poor performance,
    partial and complete failures); the chaos is then drawn among the robots they do not
    name, so that no robot is, say, resumed after it was killed."""
    if kills < 0 or hangs < 0 or cuts < 0 or runs < 1:
        raise ValueError(f"runs must be >= 1, kills, hangs and cuts >= 0, got {runs}, "
                         f"{kills}, {hangs}, {cuts}")  # fmt: skip
    named = {f.robot for f in scripted}
    robots = tuple(r for r in robots if r not in named)
    if kills + hangs + cuts > len(robots):
        spare = f" not named in the scenario's failures ({', '.join(sorted(named))})"
        spare = spare if named else ""
        raise ValueError(f"{kills} kills, {hangs} hangs and {cuts} cuts but only "
                         f"{len(robots)} robots{spare}")  # fmt: skip
    lo, hi = window_s
    if not 0 <= lo < hi:
        raise ValueError(f"window_s must be 0 <= lo < hi, got {window_s}")
    out: list[ChaosPlan] = []
    for i in range(runs):
        rng = np.random.default_rng([seed, i])
        victims = [robots[j] for j in rng.permutation(len(robots))[: kills + hangs]]
        times = np.round(rng.uniform(lo, hi, size=kills + hangs) * 2) / 2
        failures: list[FailureSpec] = list(scripted)
        for k, (robot, t) in enumerate(zip(victims, times, strict=True)):
            if k < kills:
                failures.append(FailureSpec(kind="complete_failure", robot=robot, at_s=float(t)))
            else:
                failures.append(FailureSpec(kind="hang", robot=robot, at_s=float(t)))
                failures.append(FailureSpec(kind="resume", robot=robot, at_s=float(t) + hang_s))
        if cuts:  # drawn after, so that adding cuts leaves the kills and hangs as they were
            rest = [r for r in robots if r not in victims]
            cut = [rest[j] for j in rng.permutation(len(rest))[:cuts]]
            for robot, t in zip(cut, np.round(rng.uniform(lo, hi, size=cuts) * 2) / 2,
                                strict=True):  # fmt: skip
                failures.append(FailureSpec(kind="cut", robot=robot, at_s=float(t)))
                failures.append(FailureSpec(kind="heal", robot=robot, at_s=float(t) + hang_s))
        out.append(ChaosPlan(i, seed, tuple(sorted(failures, key=lambda f: f.at_s))))
    return out


def with_failures(scenario: Scenario, plan: ChaosPlan) -> Scenario:
    return scenario.model_copy(update={"failures": plan.failures})


def planner_capable(team: TeamConfig) -> tuple[str, ...]:
    """The workers able to hold the planner task (the capability test of devolution)."""
    a = devolve(team)
    return tuple(sorted(r.robot for r in a.ranked("planner"))) if "planner" in a.tasks else ()


def no_planner_reasons(ended_because: str) -> dict[str, str] | None:
    """``{robot: why it cannot plan}`` from an ``ended_because`` of a run that ended for
    want of a planner (:data:`~protocol.messages.NO_PLANNER`), else None."""
    if not ended_because.startswith(NO_PLANNER):
        return None
    out: dict[str, str] = {}
    for part in ended_because[len(NO_PLANNER):].lstrip(": ").split("; "):
        robot, sep, why = part.partition(": ")
        if sep:
            out[robot] = why
    return out


def judge(
    plan: ChaosPlan,
    results: dict[str, Any] | None,
    managers: tuple[str, ...],
    error: str = "",
    planners: tuple[str, ...] = (),
) -> dict[str, Any]:
    """One chaos run, as a row of ``chaos.csv``: what happened and whether it was right.

    ``planners``: the robots able to plan; a run whose every one of them was killed must
    end ``stalled`` with ``ended_because`` :data:`~protocol.messages.NO_PLANNER`, and only
    such a run may.  "Killed" counts the kills the driver did (``failures_injected``): a
    run that completed before a planned kill was never without that robot."""
    row: dict[str, Any] = {
        "run": plan.run,
        "kills": " ".join(f"{f.robot}@{f.at_s:g}" for f in plan.failures
                          if f.kind == "complete_failure"),
        "hangs": " ".join(f"{f.robot}@{f.at_s:g}" for f in plan.failures if f.kind == "hang"),
        "cuts": " ".join(f"{f.robot}@{f.at_s:g}" for f in plan.failures if f.kind == "cut"),
    }
    if results is None:
        return {**row, "outcome": "error", "ok": False, "why": error or "the run failed"}
    h = results.get("history", {})
    injected = set(plan.killed) | set(plan.hung) | set(plan.cut)
    detected = [f for f in results.get("failures_detected", []) if f.get("kind") == "CF"]
    false_cf = sum(1 for f in detected if f["robot"] not in injected)
    timed = [f for f in results.get("failures_injected", [])
             if f.get("kind") == "CF" and f.get("detect_ms") is not None]  # fmt: skip
    detect_ms = [f["detect_ms"] for f in timed
                 if f["robot"] not in managers and f.get("signal") != "cut"]  # fmt: skip
    takeover_ms = [f["detect_ms"] for f in timed if f["robot"] in managers]
    cut_ms = [f["detect_ms"] for f in timed
              if f["robot"] not in managers and f.get("signal") == "cut"]  # fmt: skip
    rejoin_ms = [f["rejoin_ms"] for f in results.get("failures_injected", [])
                 if f.get("kind") == "heal" and f.get("rejoin_ms") is not None]  # fmt: skip
    unhealed = [f["robot"] for f in results.get("failures_injected", [])
                if f.get("kind") == "heal" and f.get("rejoin_ms") is None]  # fmt: skip
    # A plan that kills every grandmother leaves the team without a manager: the run must
    # say so.  One that hangs or cuts the last of them only sends it away for a while: the
    # driver brings it back at once (a team with no manager holds sim time, so its planned
    # return would never come), and the team must come through.
    injected_kills = results.get("failures_injected")
    killed = set(plan.killed) if injected_kills is None else {
        f["robot"] for f in injected_kills if f.get("signal") == "SIGKILL"}
    all_killed = bool(managers) and set(managers) <= killed
    planners_killed = bool(planners) and set(planners) <= killed
    outcome = results.get("outcome", "complete" if not results.get("timed_out") else "timeout")
    reasons = no_planner_reasons(str(results.get("ended_because", "")))
    no_planner = outcome == "stalled" and reasons is not None
    why: list[str] = []
    # A robot the manager names as unable for another reason than a failure (rule 2 keeps
    # one judged partially failed as planner out of the task for good) is its judgement
    # to make; one it names as failed must have been killed, not merely hung or cut.
    unable = {r for r, w in (reasons or {}).items() if w != "failed"}
    if no_planner and not set(planners) <= killed | unable:
        left = ", ".join(sorted(set(planners) - killed - unable))
        why.append(f"ended without a planner although one was left ({left})")
    if planners_killed and not all_killed and outcome not in ("complete", "stalled"):
        why.append("every planner-capable robot was killed, yet the run did not say so")
    if outcome == "no_manager" and not all_killed:
        why.append("ended without a manager although one was left: "
                   + results.get("ended_because", ""))  # fmt: skip
    if outcome != "no_manager" and all_killed:
        why.append("every manager-capable robot was killed, yet the run did not say so")
    if outcome == "timeout":
        why.append("timed out")
    if outcome == "stalled" and not no_planner:
        why.append("stalled: open local worlds left that nobody explores (not repaired)")
    if h.get("acked_cells_lost") and not (outcome == "no_manager" and all_killed):
        # (with every manager gone, nobody holds the map: that loss is the fault's, not ours)
        why.append(f"{h['acked_cells_lost']} acknowledged cells lost")
    if h.get("split_brain"):
        why.append(f"split brain: {h['split_brain']}")
    if false_cf:
        why.append(f"{false_cf} false complete failure(s)")
    if unhealed:
        why.append(f"not back within 15 s of the heal: {', '.join(unhealed)}")
    return {
        **row,
        "outcome": outcome,
        "ok": not why,
        "why": "; ".join(why) or ("no manager-capable robot left: said so"
                                  if outcome == "no_manager" else
                                  "no planner-capable robot left: said so"
                                  if no_planner else "completed"),
        "exploration_time_s": results.get("exploration_time_s"),
        "explored_fraction": results.get("explored_fraction"),
        "acked_cells": h.get("acked_cells"),
        "acked_cells_lost": h.get("acked_cells_lost"),
        "split_brain": h.get("split_brain"),
        "false_cf": false_cf,
        "detect_ms": detect_ms,  # a worker's fault → the manager's CF (wall ms)
        "takeover_ms": takeover_ms,  # a grandmother's fault → its standby's takeover
        "partition_cf_ms": cut_ms,  # a worker's link cut → the manager's CF
        "rejoin_ms": rejoin_ms,  # a healed link → readmitted (or the old manager stepped down)
        "takeovers": len(results.get("takeovers", [])),
        "reallocations": results.get("reallocations"),
    }
