"""``paper_comparison.md`` (our measurements beside §7's headline statements) and the
baselines' ``comparison.md``.

Every comparison is paired: configuration A's run and configuration B's run with the same
seed, obstacle density and bog density (so the same world; with the same team size also
the same failure victim, time and mode).  The estimate is the relative difference of means
mean(A)/mean(B) − 1 over the pairs, with a 95 % percentile bootstrap interval over pairs
(:func:`deploy.experiments.stats.paired_bootstrap`, seeded).  Failed runs drop their pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

from deploy.experiments.configs import FAILURE_CLASSES, POLICIES, table1_row
from deploy.experiments.execute import RunRecord
from deploy.experiments.plan import Plan
from deploy.experiments.report import METRICS, metric, ok_results
from deploy.experiments.stats import PairedEstimate, holm, paired_bootstrap

Metric = Literal["time_s", "area_m2", "seen_area_m2"]
ClaimKind = Literal["direction", "no_change", "ratio", "extra_explorers"]
Verdict = Literal["agree", "disagree", "inconclusive"]

N_BOOT = 10_000


@dataclass(frozen=True, slots=True)
class Claim:
    """One headline statement of §7: A vs B on a metric.

    ``direction``: the paper reports a change of ``value`` (relative, e.g. −0.195) or, with
    ``value`` None, only its sign ``sign``; ``no_change``: no significant difference;
    ``ratio``: mean(A)/mean(B) = ``value``; ``extra_explorers``: Fig 4's count of additional
    explorers with TR (``a`` are the TR configurations).
    """

    number: int
    statement: str
    a: tuple[int | str, ...]
    b: tuple[int | str, ...]
    metric: Metric
    kind: ClaimKind
    value: float | None = None
    sign: int = 0


CLAIMS: tuple[Claim, ...] = (
    Claim(1, "One explorer: full feedback (1–2) takes on average 19.5 % less time than no "
          "feedback (5–6)", (1, 2), (5, 6), "time_s", "direction", -0.195),
    Claim(2, "One explorer: full feedback (1–2) explores on average 26.5 % more area than no "
          "feedback (5–6)", (1, 2), (5, 6), "area_m2", "direction", 0.265),
    Claim(3, "Three explorers, poor performance: full feedback (7–8) takes on average 10.4 % "
          "less time than no feedback (11–12)", (7, 8), (11, 12), "time_s", "direction", -0.104),
    Claim(4, "Three explorers, poor performance: no significant difference in area explored "
          "(7–8 vs 11–12)", (7, 8), (11, 12), "area_m2", "no_change"),
    Claim(5, "Partial failure: full feedback (13–14) takes on average 19.8 % less time than no "
          "feedback (15–16)", (13, 14), (15, 16), "time_s", "direction", -0.198),
    Claim(6, "Complete failure: full feedback (17–18) takes on average 19.3 % less time than no "
          "feedback (19–20)", (17, 18), (19, 20), "time_s", "direction", -0.193),
    Claim(7, "Partial and complete failure: full feedback (13–14, 17–18) explores on average "
          "12 % more area than no feedback (15–16, 19–20)", (13, 14, 17, 18), (15, 16, 19, 20),
          "area_m2", "direction", 0.12),
    Claim(8, "Full feedback: three explorers (7–8) take on average 35 % of the time of one "
          "explorer (1–2)", (7, 8), (1, 2), "time_s", "ratio", 0.35),
    Claim(9, "One explorer: task-score feedback alone (3–4) takes longer than no feedback "
          "(5–6)", (3, 4), (5, 6), "time_s", "direction", None, +1),
    Claim(10, "One explorer: task-score feedback alone (3–4) explores less area than no "
          "feedback (5–6)", (3, 4), (5, 6), "area_m2", "direction", None, -1),
    Claim(11, "Three explorers: task-score feedback alone (9–10) marginally reduces exploration "
          "time over no feedback (11–12)", (9, 10), (11, 12), "time_s", "direction", None, -1),
    Claim(12, "Fig 4: generally one to six additional explorers are employed when TR feedback "
          "is enabled", (1, 2, 7, 8, 13, 14, 17, 18), (), "time_s", "extra_explorers"),
)  # fmt: skip


def pairs(
    records: Sequence[RunRecord],
    a: Sequence[int | str],
    b: Sequence[int | str],
    metric_name: str,
    density: float | None = None,
) -> tuple[list[float], list[float]]:
    """Matched values (A_k, B_k): configuration a[i] against b[i], same density and seed."""
    if len(a) != len(b):
        raise ValueError(f"a and b must pair up one to one, got {list(a)} and {list(b)}")
    path = METRICS[metric_name][0]
    by_key = {
        (r.spec.config, r.spec.density, r.spec.seed): r.results
        for r in ok_results(records)
        if r.results is not None
    }
    xa: list[float] = []
    xb: list[float] = []
    for ca, cb in zip(a, b, strict=True):
        for (cfg, d, s), res in sorted(by_key.items(), key=lambda kv: (kv[0][1], kv[0][2])):
            if cfg != str(ca) or (density is not None and d != density):
                continue
            other = by_key.get((str(cb), d, s))
            if other is None:
                continue
            va, vb = metric(res, path), metric(other, path)
            if va is not None and vb is not None:
                xa.append(va)
                xb.append(vb)
    return xa, xb


def _pct(x: float | None, signed: bool = True) -> str:
    if x is None:
        return "–"
    return f"{100 * x:+.1f} %" if signed else f"{100 * x:.1f} %"


def _ci(lo: float | None, hi: float | None, ratio: bool = False) -> str:
    if lo is None or hi is None:
        return "[no CI: < 2 pairs]"
    if ratio:
        return f"[{1 + lo:.2f}, {1 + hi:.2f}]"
    return f"[{_pct(lo)}, {_pct(hi)}]"


ALPHA = 0.05  # the family-wise level of the Holm-corrected sign verdicts


def _paper_sign(claim: Claim) -> int:
    if claim.kind == "ratio":
        assert claim.value is not None
        return -1 if claim.value < 1 else 1
    if claim.value is None:
        return claim.sign
    return 1 if claim.value > 0 else -1


def sign_verdict(claim: Claim, est: PairedEstimate) -> tuple[Verdict, str]:
    """Does our 95 % CI exclude 0 on the paper's side?  (No change: does it include 0?)"""
    if est.n < 2 or est.rel_lo is None or est.rel_hi is None:
        return "inconclusive", f"only {est.n} complete pair(s); a CI needs at least 2"
    lo, hi = est.rel_lo, est.rel_hi
    if claim.kind == "no_change":
        if lo <= 0 <= hi:
            return "agree", f"the CI includes 0 (no significant change at 95 % over {est.n} pairs)"
        side = "more" if lo > 0 else "less"
        return "disagree", f"the CI excludes 0: significantly {side} with full feedback"
    sign = _paper_sign(claim)
    word = "more" if sign > 0 else "less"
    if (sign > 0 and lo > 0) or (sign < 0 and hi < 0):
        return "agree", f"the CI excludes 0 on the paper's side ({word})"
    if (sign > 0 and hi < 0) or (sign < 0 and lo > 0):
        return "disagree", f"the CI excludes 0 on the other side (not {word})"
    return "inconclusive", f"the CI includes 0: no significant difference over {est.n} pairs"


def size_verdict(claim: Claim, est: PairedEstimate) -> tuple[Verdict | None, str]:
    """Does the paper's value lie inside our 95 % CI?  ``None``: the paper gives no size."""
    if claim.kind == "no_change" or claim.value is None:
        return None, "the paper gives no size"
    if est.rel_lo is None or est.rel_hi is None:
        return "inconclusive", "no CI"
    if claim.kind == "ratio":
        r_lo, r_hi = 1 + est.rel_lo, 1 + est.rel_hi
        if r_lo <= claim.value <= r_hi:
            return "agree", f"the paper's ratio {claim.value:.2f} lies inside our CI"
        where = "below" if claim.value < r_lo else "above"
        return "disagree", f"the paper's ratio {claim.value:.2f} lies {where} our CI"
    if est.rel_lo <= claim.value <= est.rel_hi:
        return "agree", f"the paper's {_pct(claim.value)} lies inside our CI"
    where = "below" if claim.value < est.rel_lo else "above"
    return "disagree", f"the paper's {_pct(claim.value)} lies {where} our CI"


def holm_verdict(claim: Claim, est: PairedEstimate, p_adj: float | None) -> Verdict:
    """The sign verdict at family-wise level ALPHA over every claim with a p-value."""
    if p_adj is None or est.rel is None:
        return "inconclusive"
    if claim.kind == "no_change":
        return "agree" if p_adj >= ALPHA else "disagree"
    if p_adj >= ALPHA:
        return "inconclusive"
    return "agree" if (est.rel > 0) == (_paper_sign(claim) > 0) else "disagree"


@dataclass(frozen=True, slots=True)
class ClaimResult:
    """One claim's assessment: what ``claims.json`` holds, one object per claim."""

    claim: Claim
    est: PairedEstimate | None
    sign: Verdict
    size: Verdict | None
    holm: Verdict
    p_holm: float | None
    why: str
    ours: str
    timeouts_a: int
    timeouts_b: int
    per_density: tuple[tuple[float, PairedEstimate], ...] = ()

    def as_dict(self) -> dict[str, object]:
        c, e = self.claim, self.est
        return {
            "id": c.number,
            "statement": c.statement,
            "metric": c.metric,
            "kind": c.kind,
            "configs_a": list(c.a),
            "configs_b": list(c.b),
            "paper_value": c.value,
            "paper_sign": _paper_sign(c) if c.kind not in ("no_change", "extra_explorers")
            else 0,
            "ours": e.rel if e is not None else None,
            "ci_low": e.rel_lo if e is not None else None,
            "ci_high": e.rel_hi if e is not None else None,
            "p_zero": e.p_zero if e is not None else None,
            "p_holm": self.p_holm,
            "sign_verdict": self.sign,
            "size_verdict": self.size,
            "holm_sign_verdict": self.holm,
            "pairs": e.n if e is not None else 0,
            "timeouts_a": self.timeouts_a,
            "timeouts_b": self.timeouts_b,
            "why": self.why,
            "summary": self.ours,
        }


def second_measures() -> tuple[Claim, ...]:
    """The claims again, measured the other way where the paper's meaning is open: the area
    claims by ground truth (area any scan saw) instead of the team's map, and the
    task-score claims with TS relative to the team mean (configurations ``3r``, ``4r``,
    ``9r``, ``10r``) instead of eq 15's TS."""
    area = [replace(c, metric="seen_area_m2") for c in CLAIMS if c.metric == "area_m2"]
    ts = [replace(c, a=tuple(f"{x}r" for x in c.a)) for c in CLAIMS if c.number in (9, 10, 11)]
    return (*area, *ts)


def assess(
    plan: Plan, records: Sequence[RunRecord], claims: Sequence[Claim] = CLAIMS
) -> list[ClaimResult]:
    """Every claim of §7 judged by sign and by size, with Holm over the family."""
    rows: list[tuple[Claim, PairedEstimate | None, str, str, int, int,
                     tuple[tuple[float, PairedEstimate], ...]]] = []  # fmt: skip
    for i, claim in enumerate(claims):
        if claim.kind == "extra_explorers":
            if not any(str(c) in {k.key for k in plan.configs} for c in claim.a):
                rows.append((claim, None, "no TR configuration was run", "–", 0, 0, ()))
            else:
                v, why, ours = _extra_explorers(records, [int(c) for c in claim.a])
                rows.append((claim, None, f"{v}: {why}", ours, 0, 0, ()))
            continue
        a, b = _present(plan, claim)
        if not a:
            why = f"configurations {_cfgs(claim)} were not all part of this experiment"
            rows.append((claim, None, why, "not run", 0, 0, ()))
            continue
        xa, xb = pairs(records, a, b, claim.metric)
        found = paired_bootstrap(xa, xb, n_boot=N_BOOT, seed=1000 + i)
        why = "" if len(a) == len(claim.a) else f"only configurations {_cfgs_of(a, b)} were run"
        by_density: list[tuple[float, PairedEstimate]] = []
        for d in plan.densities:
            da, db = pairs(records, a, b, claim.metric, density=d)
            by_density.append((d, paired_bootstrap(da, db, n_boot=N_BOOT, seed=2000 + i)))
        rows.append((claim, found, why, _ours(claim, found), _timed_out(records, a),
                     _timed_out(records, b), tuple(by_density)))  # fmt: skip
    adjusted = holm([r[1].p_zero if r[1] is not None else None for r in rows])
    out: list[ClaimResult] = []
    for (claim, est, why, ours, ta, tb, dens), p_adj in zip(rows, adjusted, strict=True):
        if est is None:
            extra = claim.kind == "extra_explorers" and why.startswith("agree")
            verdict_: Verdict = "agree" if extra else (
                "disagree" if why.startswith("disagree") else "inconclusive")  # fmt: skip
            out.append(ClaimResult(claim, None, verdict_, None, verdict_, None, why, ours, 0, 0))
            continue
        sv, s_why = sign_verdict(claim, est)
        zv, z_why = size_verdict(claim, est)
        reasons = [s_why] + ([z_why] if zv is not None else []) + ([why] if why else [])
        if ta or tb:
            reasons.append(f"timed out: {ta} run(s) of A, {tb} of B (counted at the timeout)")
        out.append(ClaimResult(claim, est, sv, zv, holm_verdict(claim, est, p_adj), p_adj,
                               "; ".join(reasons), ours, ta, tb, dens))  # fmt: skip
    return out


def _extra_explorers(
    records: Sequence[RunRecord], configs: Sequence[int]
) -> tuple[Verdict, str, str]:
    extras: list[float] = []
    for r in ok_results(records):
        if r.results is None or not r.spec.config.isdigit() or int(r.spec.config) not in configs:
            continue
        emp = metric(r.results, "workers_employed.explorer")
        if emp is not None:
            extras.append(emp - table1_row(int(r.spec.config)).explorers)
    if not extras:
        return "inconclusive", "no run of a TR configuration", "–"
    mean = sum(extras) / len(extras)
    lo, hi = min(extras), max(extras)
    ours = f"mean {mean:.1f} extra explorers (range {lo:g}–{hi:g}) over {len(extras)} runs"
    if 1 <= mean <= 6:
        return "agree", "the mean number of additional explorers lies in the paper's 1–6", ours
    if mean < 1:
        return "disagree", "fewer than one additional explorer on average", ours
    return "disagree", "more than six additional explorers on average", ours


def _present(
    plan: Plan, claim: Claim
) -> tuple[tuple[int | str, ...], tuple[int | str, ...]]:
    """The claim's configuration pairs (a[i], b[i]) of which both were part of the plan."""
    keys = {c.key for c in plan.configs}
    both = [
        (a, b) for a, b in zip(claim.a, claim.b, strict=True) if str(a) in keys and str(b) in keys
    ]
    return tuple(a for a, _ in both), tuple(b for _, b in both)


def paper_comparison(
    plan: Plan, records: Sequence[RunRecord], wall_time_s: float,
    results: Sequence[ClaimResult] | None = None,
    second: Sequence[ClaimResult] | None = None,
) -> str:  # fmt: skip
    ok = ok_results(records)
    timed_out = sum(1 for r in ok if r.results and r.results.get("timed_out"))
    results = list(results) if results is not None else assess(plan, records)
    lines = [
        "# Our measurements beside the paper's headline statements (§7)",
        "",
        f"{len(records)} runs ({len(ok)} ok, {len(records) - len(ok)} failed, {timed_out} "
        f"timed out) of {len(plan.configs)} Table 1 configuration(s) × obstacle densities "
        f"{', '.join(f'{round(100 * d)} %' for d in plan.densities)} × {len(plan.seeds)} "
        f"seed(s) on {plan.settings.world_size_m:g} m worlds (timeouts × "
        f"{plan.settings.timeout_scale:g}); experiment wall time {wall_time_s:.0f} s.",
        "",
        "**How to read this.** Each line compares configurations A and B of Table 1 in pairs "
        "of runs with the same seed, obstacle density and bog density (the same world; with "
        "the same team size also the same failure victim, time and mode). *Ours* is "
        "mean(A) / mean(B) − 1 over the pairs (line 8: the ratio mean(A) / mean(B)); the "
        f"interval is a 95 % percentile bootstrap over pairs ({N_BOOT} resamples, seeded). "
        "A run that timed out counts at its timeout, which understates differences when the "
        "slower configuration times out.",
        "",
        "**Two verdicts per claim.** *Sign*: our CI excludes 0 on the paper's side (agree), "
        "on the other side (disagree), or includes 0 (inconclusive); for the no-change claim, "
        "agree when the CI includes 0. *Size*: the paper's value lies inside our CI (agree) "
        "or not (disagree); blank where the paper gives only a direction. *Sign (Holm)*: the "
        f"sign verdict from the bootstrap p-value of 0, Holm-corrected over the claims "
        f"(family-wise {ALPHA:g}). A sign that agrees with a size that does not means the "
        "mechanism acts the way the paper says, by another amount — our robots, worlds and "
        "simulator are not the paper's MATLAB ones. `claims.json` holds the same per claim.",
        "",
        "| # | the paper says | pairs | mean A / mean B | ours [95 % CI] | sign | size | "
        "sign (Holm) | why |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    per_density: list[str] = []
    for r in results:
        claim, est = r.claim, r.est
        size = f"**{r.size}**" if r.size is not None else ""
        if est is None:
            lines.append(f"| {claim.number} | {claim.statement} | – | – | {r.ours} | "
                         f"**{r.sign}** | {size} | **{r.holm}** | {r.why} |")  # fmt: skip
            continue
        unit = METRICS[claim.metric][1]
        means = "–" if est.mean_a is None else f"{est.mean_a:.0f} / {est.mean_b:.0f} {unit}"
        lines.append(
            f"| {claim.number} | {claim.statement} | {est.n} | {means} | {r.ours} | "
            f"**{r.sign}** | {size} | **{r.holm}** | {r.why} |"
        )
        for d, e in r.per_density:
            per_density.append(
                f"| {claim.number} | {round(100 * d)} % | {e.n} | {_ours(claim, e)} |"
            )
    second = list(second) if second is not None else assess(plan, records, second_measures())
    lines += [
        "",
        "## Second measures",
        "",
        "The area claims by ground truth (explorable area any robot's scans saw, reported or "
        "not) instead of the team's map; the task-score claims with TS relative to the team "
        "mean (configurations 3r, 4r, 9r, 10r) instead of eq 15's TS = OTES_tm.",
        "",
        "| # | measured as | pairs | mean A / mean B | ours [95 % CI] | sign | size | why |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in second:
        how = ("ground-truth area" if r.claim.metric == "seen_area_m2"
               else "TS relative to the team mean")
        if r.est is None:
            lines.append(f"| {r.claim.number} | {how} | – | – | {r.ours} | **{r.sign}** | | "
                         f"{r.why} |")  # fmt: skip
            continue
        unit = METRICS[r.claim.metric][1]
        means = ("–" if r.est.mean_a is None
                 else f"{r.est.mean_a:.0f} / {r.est.mean_b:.0f} {unit}")  # fmt: skip
        size = f"**{r.size}**" if r.size is not None else ""
        lines.append(f"| {r.claim.number} | {how} | {r.est.n} | {means} | {r.ours} | "
                     f"**{r.sign}** | {size} | {r.why} |")  # fmt: skip
    lines += [
        "",
        "## By obstacle density",
        "",
        "| # | obstacles | pairs | ours [95 % CI] |",
        "|---|---|---|---|",
        *per_density,
        "",
        "Where we disagree, the likely reasons are differences of model rather than of "
        "mechanism: our explorers' speeds and sensor ranges, the monitoring thresholds and "
        "period T_m, the failure window and the number of spare robots are our choices "
        "(the paper does not give them), and our simulator is not theirs. Per-run numbers are "
        "in runs.csv; the per-configuration means in summary.json and the figures.",
        "",
    ]
    return "\n".join(lines)


def _timed_out(records: Sequence[RunRecord], configs: Sequence[int | str]) -> int:
    keys = {str(c) for c in configs}
    return sum(
        1
        for r in ok_results(records)
        if r.spec.config in keys and r.results is not None and r.results.get("timed_out")
    )


def _cfgs(claim: Claim) -> str:
    return _cfgs_of(claim.a, claim.b)


def _cfgs_of(a: Sequence[int | str], b: Sequence[int | str]) -> str:
    return ", ".join(str(c) for c in (*a, *b))


def _ours(claim: Claim, est: PairedEstimate) -> str:
    if est.rel is None:
        return "–"
    if claim.kind == "ratio":
        return f"ratio {1 + est.rel:.2f} {_ci(est.rel_lo, est.rel_hi, ratio=True)}"
    return f"{_pct(est.rel)} {_ci(est.rel_lo, est.rel_hi)}"


def baselines_comparison(plan: Plan, records: Sequence[RunRecord], wall_time_s: float) -> str:
    """Each frontier policy against the paper's, per failure class, time and area."""
    ok = ok_results(records)
    keys = {c.key for c in plan.configs}
    lines = [
        "# Exploration policies compared on the same worlds",
        "",
        f"{len(records)} runs ({len(ok)} ok, {len(records) - len(ok)} failed); one planner and "
        f"three explorers, full feedback, {len(plan.seeds)} seed(s) × obstacle densities "
        f"{', '.join(f'{round(100 * d)} %' for d in plan.densities)}; wall time "
        f"{wall_time_s:.0f} s. Pairs: same seed, density and failure class (same world and "
        f"failure draw). Ours = mean(policy)/mean(paper) − 1 with a 95 % bootstrap CI over "
        f"pairs; *significant* when the CI excludes 0.",
        "",
        "| failure | policy | pairs | time vs paper [95 % CI] | area vs paper [95 % CI] "
        "| in words |",
        "|---|---|---|---|---|---|",
    ]
    n = 0
    for failure in FAILURE_CLASSES:
        ref = f"paper/{failure}"
        if ref not in keys:
            continue
        for policy in POLICIES[1:]:
            key = f"{policy}/{failure}"
            if key not in keys:
                continue
            n += 1
            et = paired_bootstrap(*pairs(records, [key], [ref], "time_s"), seed=3000 + n)
            ea = paired_bootstrap(*pairs(records, [key], [ref], "area_m2"), seed=4000 + n)
            words = f"{_word(et, 'faster', 'slower')}; {_word(ea, 'less area', 'more area')}"
            lines.append(
                f"| {failure} | {policy} | {et.n} | {_pct(et.rel)} {_ci(et.rel_lo, et.rel_hi)} | "
                f"{_pct(ea.rel)} {_ci(ea.rel_lo, ea.rel_hi)} | {words} |"
            )
    if n == 0:
        lines.append("| – | – | 0 | – | – | the paper's and a frontier policy were not both run |")
    lines.append("")
    return "\n".join(lines)


def _word(est: PairedEstimate, below: str, above: str) -> str:
    if est.rel_lo is None or est.rel_hi is None:
        return "too few pairs"
    if est.rel_hi < 0:
        return f"significantly {below}"
    if est.rel_lo > 0:
        return f"significantly {above}"
    return "no significant difference"
