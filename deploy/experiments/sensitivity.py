"""Sensitivity of the headline time claims to the model's free choices, one at a time.

The paper does not give T_m, the thresholds TES_T / OTES_T or when its failures struck, so
those are our choices (:mod:`deploy.experiments.configs`, the team file).  Here each is
moved to a lower and a higher value while everything else stays at the Table 1 default,
and claims 3 (poor performance), 5 (partial failure) and 6 (complete failure) — full
feedback against none, three explorers, bog 0 % — are measured again in pairs of runs with
the same world, victim and failure time.  A claim whose size moves a lot with a parameter
is one whose size says more about that choice than about the mechanism.

Configuration keys are ``"<setting>|<row>"`` (``"T_m=5|13"``, ``"default|15"``); run ids
``t_m-5-c13-d05-s1``.  Written: ``runs.csv``, ``summary.json``, ``sensitivity.md`` and
``sensitivity.json`` (per setting and claim: estimate, CI, pairs, timeouts).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from deploy.experiments.compare import pairs
from deploy.experiments.configs import (
    DEFAULT_SETTINGS,
    WorldSettings,
    density_code,
    expected_exploration_s,
    table1_row,
    table1_scenario,
)
from deploy.experiments.execute import RunRecord
from deploy.experiments.plan import ConfigInfo, Plan, RunSpec
from deploy.experiments.report import ok_results
from deploy.experiments.stats import PairedEstimate, paired_bootstrap
from deploy.scenario import Scenario

#: (claim number, full-feedback row A, no-feedback row B): three explorers, bog 0 %.
CLAIM_PAIRS: tuple[tuple[int, int, int], ...] = ((3, 7, 11), (5, 13, 15), (6, 17, 19))
PAPER_VALUE = {3: -0.104, 5: -0.198, 6: -0.193}


@dataclass(frozen=True, slots=True)
class Setting:
    """One parameter moved away from its default (``name`` ``"default"``: none)."""

    name: str  # "default", "T_m", "TES_T", "OTES_T", "window"
    value: float | tuple[float, float] | None = None

    @property
    def key(self) -> str:
        if self.value is None:
            return self.name
        if isinstance(self.value, tuple):
            return f"{self.name}={self.value[0]:g}-{self.value[1]:g}"
        return f"{self.name}={self.value:g}"

    @property
    def slug(self) -> str:
        return re.sub(r"[^a-z0-9]+", "-", self.key.lower()).strip("-")

    def describe(self) -> str:
        if self.name == "default":
            return "Table 1 defaults (T_m 10 s, TES_T 0.15, OTES_T 0.4, window 10–33 %)"
        if self.name == "window":
            assert isinstance(self.value, tuple)
            lo, hi = self.value
            return f"failure window {100 * lo:g}–{100 * hi:g} % of the expected time"
        unit = " s" if self.name == "T_m" else ""
        return f"{self.name} = {self.value:g}{unit}"


SETTINGS: tuple[Setting, ...] = (
    Setting("default"),
    Setting("T_m", 5.0), Setting("T_m", 20.0),
    Setting("TES_T", 0.05), Setting("TES_T", 0.25),
    Setting("OTES_T", 0.3), Setting("OTES_T", 0.5),
    Setting("window", (0.05, 0.15)), Setting("window", (0.33, 0.6)),
)  # fmt: skip


def varied_scenario(
    row: int, density: float, seed: int, setting: Setting,
    settings: WorldSettings = DEFAULT_SETTINGS,
) -> Scenario:  # fmt: skip
    """Table 1 row ``row`` with ``setting`` applied."""
    sc = table1_scenario(table1_row(row), density, seed, settings)
    fb, rf = sc.feedback, sc.random_failures
    if setting.name == "T_m":
        fb = fb.model_copy(update={"period_s": setting.value})
    elif setting.name == "TES_T":
        fb = fb.model_copy(update={"tes_threshold": setting.value})
    elif setting.name == "OTES_T":
        fb = fb.model_copy(update={"otes_threshold": setting.value})
    elif setting.name == "window":
        assert isinstance(setting.value, tuple)
        r = table1_row(row)
        exp = expected_exploration_s(settings.world_size_m, density, r.planners, r.explorers)
        hi = min(setting.value[1] * exp, sc.run.timeout_s / 3.0)
        lo = min(setting.value[0] * exp, hi)
        rf = rf.model_copy(update={"window_s": (round(lo, 1), round(hi, 1))})
    elif setting.name != "default":
        raise ValueError(f"unknown setting {setting.name!r}")
    return sc.model_copy(update={"feedback": fb, "random_failures": rf,
                                 "name": f"{sc.name}-{setting.slug}"})


def sensitivity_plan(
    seeds: Sequence[int],
    densities: Sequence[float] = (0.05,),
    settings: WorldSettings = DEFAULT_SETTINGS,
    chosen: Sequence[Setting] = SETTINGS,
) -> Plan:
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and not empty, got {list(seeds)}")
    if not densities:
        raise ValueError("densities must not be empty")
    infos: list[ConfigInfo] = []
    runs: list[RunSpec] = []
    rows = sorted({r for _, a, b in CLAIM_PAIRS for r in (a, b)})
    for st in chosen:
        for row in rows:
            key = f"{st.key}|{row}"
            sc0 = varied_scenario(row, densities[0], seeds[0], st, settings)
            infos.append(ConfigInfo(key=key, label=f"{row}: {st.describe()}", planners=1,
                                    explorers=3, timeout_s=sc0.run.timeout_s,
                                    group=st.key))  # fmt: skip
            for d in densities:
                for s in seeds:
                    runs.append(RunSpec(
                        run_id=f"{st.slug}-c{row:02d}-{density_code(d)}-s{s}",
                        config=key, density=d, seed=s,
                        scenario=varied_scenario(row, d, s, st, settings),
                    ))  # fmt: skip
    return Plan("sensitivity", tuple(infos), tuple(densities), tuple(seeds), tuple(runs),
                settings)  # fmt: skip


def assess_sensitivity(plan: Plan, records: Sequence[RunRecord]) -> list[dict[str, object]]:
    keys = {c.key for c in plan.configs}
    settings = [c.group for c in plan.configs]
    out: list[dict[str, object]] = []
    for i, st in enumerate(dict.fromkeys(settings)):
        for claim, a, b in CLAIM_PAIRS:
            ka, kb = f"{st}|{a}", f"{st}|{b}"
            if ka not in keys or kb not in keys:
                continue
            xa, xb = pairs(records, [ka], [kb], "time_s")
            est: PairedEstimate = paired_bootstrap(xa, xb, seed=5000 + 10 * i + claim)
            timeouts = sum(1 for r in ok_results(records) if r.spec.config in (ka, kb)
                           and r.results is not None and r.results.get("timed_out"))
            stalled = sum(1 for r in ok_results(records) if r.spec.config in (ka, kb)
                          and r.results is not None and r.results.get("outcome") == "stalled")
            out.append({"setting": st, "claim": claim, "configs": [ka, kb],
                        "paper_value": PAPER_VALUE[claim], "ours": est.rel,
                        "ci_low": est.rel_lo, "ci_high": est.rel_hi, "pairs": est.n,
                        "timeouts": timeouts, "stalled": stalled})  # fmt: skip
    return out


def _cell(e: dict[str, object]) -> str:
    rel, lo, hi = e["ours"], e["ci_low"], e["ci_high"]
    if not isinstance(rel, float):
        return "–"
    ci = (f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
          if isinstance(lo, float) and isinstance(hi, float) else "")  # fmt: skip
    return f"{100 * rel:+.1f} %{ci} ({e['pairs']})"


def sensitivity_report(plan: Plan, rows: Sequence[dict[str, object]], wall_time_s: float) -> str:
    by = {(str(e["setting"]), int(str(e["claim"]))): e for e in rows}
    lines = [
        "# Sensitivity of the time claims to our free choices (one parameter at a time)",
        "",
        f"{len(plan.runs)} runs: Table 1 rows 7/11, 13/15, 17/19 (three explorers, bog 0 %, "
        f"full feedback vs none) × obstacle densities "
        f"{', '.join(f'{round(100 * d)} %' for d in plan.densities)} × {len(plan.seeds)} "
        f"seed(s), every setting on the same worlds, victims and failure times (except the "
        f"window rows, which move the failure times); wall time {wall_time_s:.0f} s.",
        "",
        "Each cell: mean(full feedback) / mean(no feedback) − 1 of the exploration time, "
        "[95 % paired-bootstrap CI] (pairs). The paper: claim 3 −10.4 %, claim 5 −19.8 %, "
        "claim 6 −19.3 %.",
        "",
        "| setting | claim 3 (PP) | claim 5 (PF) | claim 6 (CF) |",
        "|---|---|---|---|",
    ]
    for st in dict.fromkeys(c.group for c in plan.configs):
        label = next(c.label.split(": ", 1)[1] for c in plan.configs if c.group == st)
        cells = [_cell(by[(st, n)]) if (st, n) in by else "–" for n, _, _ in CLAIM_PAIRS]
        lines.append(f"| {label} | {' | '.join(cells)} |")
    lines.append("")
    return "\n".join(lines)
