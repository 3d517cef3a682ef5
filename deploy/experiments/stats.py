"""Statistics for the reports: means with Student-t 95 % intervals and the seeded paired
bootstrap of a relative difference of means.  numpy only (scipy is not a dependency)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Two-sided 95 % Student-t critical values t_{0.975, df}.
_T975: dict[int, float] = {
    1: 12.706,
    2: 4.303,
    3: 3.182,
    4: 2.776,
    5: 2.571,
    6: 2.447,
    7: 2.365,
    8: 2.306,
    9: 2.262,
    10: 2.228,
    11: 2.201,
    12: 2.179,
    13: 2.160,
    14: 2.145,
    15: 2.131,
    16: 2.120,
    17: 2.110,
    18: 2.101,
    19: 2.093,
    20: 2.086,
    21: 2.080,
    22: 2.074,
    23: 2.069,
    24: 2.064,
    25: 2.060,
    26: 2.056,
    27: 2.052,
    28: 2.048,
    29: 2.045,
    30: 2.042,
    40: 2.021,
    60: 2.000,
    120: 1.980,
}
_Z975 = 1.959964


def t975(df: int) -> float:
    """t_{0.975, df}; between tabulated values linear in 1/df (exact to ~0.001)."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df in _T975:
        return _T975[df]
    keys = sorted(_T975)
    if df > keys[-1]:
        lo_df, lo_t, hi_inv, hi_t = keys[-1], _T975[keys[-1]], 0.0, _Z975
    else:
        lo_df = max(k for k in keys if k < df)
        hi_df = min(k for k in keys if k > df)
        lo_t, hi_inv, hi_t = _T975[lo_df], 1.0 / hi_df, _T975[hi_df]
    lo_inv = 1.0 / lo_df
    w = (1.0 / df - hi_inv) / (lo_inv - hi_inv)
    return hi_t + w * (lo_t - hi_t)


@dataclass(frozen=True, slots=True)
class MeanCI:
    """Mean of ``n`` values with a 95 % t interval (``lo``/``hi`` are None when n < 2)."""

    n: int
    mean: float | None
    lo: float | None
    hi: float | None

    def as_dict(self) -> dict[str, object]:
        ci = None if self.lo is None else [self.lo, self.hi]
        return {"n": self.n, "mean": self.mean, "ci95": ci}


def mean_ci(values: Sequence[float]) -> MeanCI:
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = int(x.size)
    if n == 0:
        return MeanCI(0, None, None, None)
    m = float(x.mean())
    if n == 1:
        return MeanCI(1, m, None, None)
    half = t975(n - 1) * float(x.std(ddof=1)) / math.sqrt(n)
    return MeanCI(n, m, m - half, m + half)


@dataclass(frozen=True, slots=True)
class PairedEstimate:
    """Paired comparison of A with B over ``n`` pairs.

    ``rel`` is mean(A)/mean(B) − 1 (e.g. −0.195 = A takes 19.5 % less); ``rel_lo``/``rel_hi``
    its percentile bootstrap interval; ``diff`` the mean paired difference A − B in the
    metric's units with its own bootstrap interval.  Intervals are None when n < 2.
    """

    n: int
    mean_a: float | None
    mean_b: float | None
    rel: float | None
    rel_lo: float | None
    rel_hi: float | None
    diff: float | None
    diff_lo: float | None
    diff_hi: float | None
    # two-sided bootstrap p-value of rel = 0: twice the smaller share of resampled rel on
    # either side of 0 (at most 1; its resolution is 1 / n_boot)
    p_zero: float | None = None

    def as_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def paired_bootstrap(
    a: Sequence[float],
    b: Sequence[float],
    *,
    n_boot: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
) -> PairedEstimate:
    """Percentile bootstrap over pairs (A_k, B_k): resample the pair indices with
    replacement ``n_boot`` times (numpy ``default_rng(seed)``), and take the
    (1 ± level)/2 quantiles of mean(A*)/mean(B*) − 1 and of mean(A* − B*)."""
    xa = np.asarray(a, dtype=float)
    xb = np.asarray(b, dtype=float)
    if xa.shape != xb.shape or xa.ndim != 1:
        raise ValueError(f"a and b must be 1-D of equal length, got {xa.shape} and {xb.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    n = int(xa.size)
    if n == 0:
        return PairedEstimate(0, None, None, None, None, None, None, None, None)
    ma, mb = float(xa.mean()), float(xb.mean())
    rel = ma / mb - 1.0 if mb != 0 else None
    diff = float((xa - xb).mean())
    if n < 2:
        return PairedEstimate(n, ma, mb, rel, None, None, diff, None, None)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    boot_a = xa[idx].mean(axis=1)
    boot_b = xb[idx].mean(axis=1)
    q = [(1 - level) / 2, (1 + level) / 2]
    d_lo, d_hi = (float(v) for v in np.quantile(boot_a - boot_b, q))
    rel_lo = rel_hi = p = None
    if np.all(boot_b != 0):
        boot_rel = boot_a / boot_b - 1.0
        rel_lo, rel_hi = (float(v) for v in np.quantile(boot_rel, q))
        side = min(float(np.mean(boot_rel <= 0)), float(np.mean(boot_rel >= 0)))
        p = min(1.0, 2.0 * side)
    return PairedEstimate(n, ma, mb, rel, rel_lo, rel_hi, diff, d_lo, d_hi, p)


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (0–1) with linear interpolation; ``nan`` for no values."""
    s = sorted(values)
    if not s:
        return float("nan")
    k = (len(s) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Holm–Bonferroni adjusted p-values (step-down; ``None`` stays ``None`` and does not
    count among the m tests)."""
    idx = sorted((i for i, p in enumerate(p_values) if p is not None),
                 key=lambda i: p_values[i])  # type: ignore[arg-type,return-value]  # fmt: skip
    m = len(idx)
    out: list[float | None] = [None] * len(p_values)
    running = 0.0
    for rank, i in enumerate(idx):
        p = p_values[i]
        assert p is not None
        running = max(running, min(1.0, (m - rank) * p))
        out[i] = running
    return out
