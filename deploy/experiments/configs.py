"""The paper's Table 1 (with Table 2's column codes) as data, and its mapping to scenarios.

Columns (Table 2): A bog density (%), B number of planners, C number of explorers,
D TR feedback coordination enabled, E task-score feedback enabled, F poor-performance test,
G partial-failure test, H complete-failure test.

Decisions the paper leaves open, made here:

* **Failures.** A poor-performance test has one poor performer whose speed drops to
  ``PP_FACTOR`` = 0.3 of nominal; a partial-failure test has one partial failure (sensor or
  drive, drawn from the seed); a complete-failure test has one complete failure (a real
  SIGKILL).  All are drawn by the scenario machinery from the seed (``random_failures``), so
  configurations with the same team size get the same victim, time and mode for a seed.
* **Failure window.** Uniform in [10 %, 33 %] of the *expected* exploration time
  (``EXPECTED_OVER_LOWER_BOUND`` × the lower bound: explorable area ÷ Σ sweep width × nominal
  speed of the first explorers).  Early enough that most of the world is still unexplored,
  so the response to the failure (or its absence) decides the outcome, as in the paper's
  failure tests; late enough that monitoring has several periods T_m of history (OTES is an
  integral over N intervals) and the team has spread out.  The window never passes a third
  of the timeout.
* **Worlds.** 38.4 m square worlds generated from the seed at obstacle densities 5 % and
  10 %; bog 0 or 5 % (column A).  The world depends only on (size, density, bog, seed).
"""

from __future__ import annotations

import functools
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from deploy.scenario import (
    FeedbackSection,
    RandomFailures,
    RunSection,
    Scenario,
    TeamSection,
    WorldSection,
    resolve_team,
)

TestKind = Literal["PP", "PF", "CF"]
Policy = Literal["paper", "frontier-nearest", "frontier-coordinated"]
FailureClass = Literal["none", "PP", "PF", "CF"]

PP_FACTOR = 0.3
TIMEOUT_ONE_EXPLORER_S = 5_000.0
TIMEOUT_THREE_EXPLORERS_S = 15_000.0
PAPER_WORLD_SIZE_M = 38.4
PAPER_DENSITIES: tuple[float, ...] = (0.05, 0.10)
# Expected exploration time as a multiple of the lower bound (overlap, travel between local
# worlds, obstacles): a stated guess, used only to place the failure window.
EXPECTED_OVER_LOWER_BOUND = 3.0
FAILURE_WINDOW_FRACTION: tuple[float, float] = (0.10, 1.0 / 3.0)


@dataclass(frozen=True, slots=True)
class Table1Row:
    """One row of Table 1; the field comments name Table 2's column."""

    row: int
    bog_pct: int  # A
    planners: int  # B
    explorers: int  # C
    tr_feedback: bool  # D
    task_score_feedback: bool  # E
    poor_performance: bool  # F
    partial_failure: bool  # G
    complete_failure: bool  # H

    @property
    def test(self) -> TestKind:
        if self.poor_performance:
            return "PP"
        return "PF" if self.partial_failure else "CF"

    @property
    def label(self) -> str:
        """A short code for figures, e.g. ``1: bog 0 %, 1P 1E, TR+TS, PP``."""
        switches = (("TR", self.tr_feedback), ("TS", self.task_score_feedback))
        fb = "+".join(n for n, on in switches if on)
        return (
            f"{self.row}: bog {self.bog_pct} %, {self.planners}P {self.explorers}E, "
            f"{fb or 'no feedback'}, {self.test}"
        )

    def columns(self) -> tuple[int, int, int, str, str, str, str, str]:
        """The row as printed in the paper: A..H with Yes/No."""

        def yn(b: bool) -> str:
            return "Yes" if b else "No"

        return (
            self.bog_pct,
            self.planners,
            self.explorers,
            yn(self.tr_feedback),
            yn(self.task_score_feedback),
            yn(self.poor_performance),
            yn(self.partial_failure),
            yn(self.complete_failure),
        )


def _rows() -> tuple[Table1Row, ...]:
    # (explorers, TR, TS, test) for each pair of rows; the odd row has bog 0 %, the even 5 %.
    pairs: list[tuple[int, bool, bool, TestKind]] = [
        (1, True, True, "PP"),
        (1, False, True, "PP"),
        (1, False, False, "PP"),
        (3, True, True, "PP"),
        (3, False, True, "PP"),
        (3, False, False, "PP"),
        (3, True, True, "PF"),
        (3, False, False, "PF"),
        (3, True, True, "CF"),
        (3, False, False, "CF"),
    ]
    out: list[Table1Row] = []
    for i, (ne, tr, ts, test) in enumerate(pairs):
        for j, bog in enumerate((0, 5)):
            out.append(
                Table1Row(
                    row=2 * i + j + 1,
                    bog_pct=bog,
                    planners=1,
                    explorers=ne,
                    tr_feedback=tr,
                    task_score_feedback=ts,
                    poor_performance=test == "PP",
                    partial_failure=test == "PF",
                    complete_failure=test == "CF",
                )
            )
    return tuple(out)


TABLE1: tuple[Table1Row, ...] = _rows()


def table1_row(n: int) -> Table1Row:
    if not 1 <= n <= len(TABLE1):
        raise ValueError(f"Table 1 has rows 1..{len(TABLE1)}, got {n}")
    return TABLE1[n - 1]


@dataclass(frozen=True, slots=True)
class WorldSettings:
    """What a smoke run may shrink: world size and timeouts (the paper's by default)."""

    world_size_m: float = PAPER_WORLD_SIZE_M
    cell_size: float = 0.1
    timeout_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.world_size_m > 0:
            raise ValueError(f"world_size_m must be > 0 metres, got {self.world_size_m}")
        if not self.cell_size > 0:
            raise ValueError(f"cell_size must be > 0 metres, got {self.cell_size}")
        if not self.timeout_scale > 0:
            raise ValueError(f"timeout_scale must be > 0, got {self.timeout_scale}")


DEFAULT_SETTINGS = WorldSettings()


@functools.lru_cache(maxsize=16)
def sweep_rate_m2_per_s(planners: int, explorers: int, team_file: str = "") -> float:
    """Σ(sweep width × nominal speed) over the explorers devolution picks first (m²/s)."""
    from agents.coordination.devolution import devolve
    from agents.coordination.team import select_manager

    sc = Scenario(
        team=TeamSection(file=team_file, quantities={"planner": planners, "explorer": explorers})
    )
    with tempfile.TemporaryDirectory(prefix="fcoord-exp-team-") as tmp:
        _, team = resolve_team(sc, None, Path(tmp))
    alloc = devolve(team, exclude=[select_manager(team)])
    names = alloc.assignment.get("explorer", ())
    return float(sum(2 * team.robot(r).laser_range * team.robot(r).speed for r in names))


def expected_exploration_s(size_m: float, density: float, planners: int, explorers: int) -> float:
    """``EXPECTED_OVER_LOWER_BOUND`` × (free area ÷ sweep rate), sim seconds."""
    rate = sweep_rate_m2_per_s(planners, explorers)
    return EXPECTED_OVER_LOWER_BOUND * size_m * size_m * (1.0 - density) / rate


def failure_window(
    size_m: float, density: float, planners: int, explorers: int, timeout_s: float
) -> tuple[float, float]:
    """The window (sim seconds) random failures are drawn in; see the module docstring."""
    exp = expected_exploration_s(size_m, density, planners, explorers)
    lo_f, hi_f = FAILURE_WINDOW_FRACTION
    hi = min(hi_f * exp, timeout_s / 3.0)
    lo = min(lo_f * exp, hi)
    return (round(lo, 1), round(hi, 1))


def _scenario(
    *,
    name: str,
    seed: int,
    density: float,
    bog: float,
    planners: int,
    explorers: int,
    timeout_s: float,
    tr: bool,
    ts: bool,
    policy: Policy,
    test: FailureClass,
    settings: WorldSettings,
    task_scores: Literal["absolute", "relative"] = "absolute",
) -> Scenario:
    window = failure_window(settings.world_size_m, density, planners, explorers, timeout_s)
    return Scenario(
        name=name,
        seed=seed,
        world=WorldSection(
            size_m=settings.world_size_m,
            cell_size=settings.cell_size,
            obstacles=density,
            bog=bog,
        ),
        team=TeamSection(quantities={"planner": planners, "explorer": explorers}),
        run=RunSection(timeout_s=timeout_s, speed="max"),
        feedback=FeedbackSection(tr_feedback=tr, task_score_feedback=ts, policy=policy,
                                 task_scores=task_scores),
        failures=(),
        random_failures=RandomFailures(
            poor_performance=int(test == "PP"),
            partial_failure=int(test == "PF"),
            complete_failure=int(test == "CF"),
            window_s=window,
            factor=PP_FACTOR,
            mode="either",
        ),
    )


def density_code(density: float) -> str:
    """``0.05`` → ``"d05"`` (for run ids)."""
    return f"d{round(density * 100):02d}"


#: The task-score-feedback-only rows (Table 1 column E without D): run a second time with TS
#: relative to the team mean (configuration key ``"<row>r"``) to report beside eq 15's TS.
RELATIVE_TS_ROWS: tuple[int, ...] = (3, 4, 9, 10)


def table1_scenario(
    row: Table1Row, density: float, seed: int, settings: WorldSettings = DEFAULT_SETTINGS,
    *, relative_ts: bool = False,
) -> Scenario:
    """The scenario of Table 1 row ``row`` at obstacle ``density`` for ``seed`` (with
    ``relative_ts``, task scores relative to the team mean instead of eq 15's TS)."""
    base = TIMEOUT_ONE_EXPLORER_S if row.explorers == 1 else TIMEOUT_THREE_EXPLORERS_S
    return _scenario(
        name=f"table1-c{row.row:02d}{'r' if relative_ts else ''}-{density_code(density)}",
        seed=seed,
        density=density,
        bog=row.bog_pct / 100.0,
        planners=row.planners,
        explorers=row.explorers,
        timeout_s=base * settings.timeout_scale,
        tr=row.tr_feedback,
        ts=row.task_score_feedback,
        policy="paper",
        test=row.test,
        settings=settings,
        task_scores="relative" if relative_ts else "absolute",
    )


POLICIES: tuple[Policy, ...] = ("paper", "frontier-nearest", "frontier-coordinated")
FAILURE_CLASSES: tuple[FailureClass, ...] = ("none", "PP", "PF", "CF")


@dataclass(frozen=True, slots=True)
class BaselineConfig:
    """One cell of the baselines grid: a policy under a failure class, full feedback,
    the paper's single planner – three explorer team."""

    policy: Policy
    failure: FailureClass
    bog_pct: int = 5

    @property
    def key(self) -> str:
        return f"{self.policy}/{self.failure}"

    @property
    def label(self) -> str:
        return f"{self.policy}, {'no failure' if self.failure == 'none' else self.failure}"


def baseline_configs(
    policies: tuple[Policy, ...] = POLICIES,
    failures: tuple[FailureClass, ...] = FAILURE_CLASSES,
    bog_pct: int = 5,
) -> tuple[BaselineConfig, ...]:
    return tuple(BaselineConfig(p, f, bog_pct) for f in failures for p in policies)


def baseline_scenario(
    cfg: BaselineConfig, density: float, seed: int, settings: WorldSettings = DEFAULT_SETTINGS
) -> Scenario:
    return _scenario(
        name=f"baseline-{cfg.policy}-{cfg.failure.lower()}-{density_code(density)}",
        seed=seed,
        density=density,
        bog=cfg.bog_pct / 100.0,
        planners=1,
        explorers=3,
        timeout_s=TIMEOUT_THREE_EXPLORERS_S * settings.timeout_scale,
        tr=True,
        ts=True,
        policy=cfg.policy,
        test=cfg.failure,
        settings=settings,
    )
