"""Means with t intervals and the seeded paired bootstrap, on hand-made data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.experiments.stats import mean_ci, paired_bootstrap, t975


def test_t_quantiles() -> None:
    assert t975(1) == 12.706
    assert t975(4) == 2.776
    assert t975(35) == pytest.approx(2.030, abs=0.002)
    assert t975(100) == pytest.approx(1.984, abs=0.002)
    assert t975(10_000) == pytest.approx(1.960, abs=0.002)
    with pytest.raises(ValueError, match="df"):
        t975(0)


def test_mean_ci_by_hand() -> None:
    # 1, 2, 3: mean 2, s = 1, half-width t(2) * 1 / sqrt(3) = 4.303 / 1.732 = 2.4843
    ci = mean_ci([1.0, 2.0, 3.0])
    assert ci.n == 3 and ci.mean == 2.0
    assert ci.lo == pytest.approx(2 - 4.303 / math.sqrt(3))
    assert ci.hi == pytest.approx(2 + 4.303 / math.sqrt(3))
    assert mean_ci([5.0]).as_dict() == {"n": 1, "mean": 5.0, "ci95": None}
    assert mean_ci([]).mean is None


def test_bootstrap_constant_ratio_collapses_to_the_ratio() -> None:
    b = np.array([100.0, 250.0, 80.0, 1000.0, 42.0])
    est = paired_bootstrap(0.8 * b, b, seed=3)
    assert est.n == 5
    assert est.rel == pytest.approx(-0.2)
    assert est.rel_lo == pytest.approx(-0.2) and est.rel_hi == pytest.approx(-0.2)


def test_bootstrap_two_pairs_known_quantiles() -> None:
    """With 2 pairs a resample is (1,1), (1,2)/(2,1) or (2,2) with probability ¼, ½, ¼, so
    the 2.5 % and 97.5 % quantiles are the two single-pair values exactly."""
    a, b = [1.0, 4.0], [2.0, 2.0]
    est = paired_bootstrap(a, b, n_boot=4000, seed=11)
    assert est.rel == pytest.approx(0.25)  # 2.5 / 2 - 1
    assert est.rel_lo == pytest.approx(1 / 2 - 1)  # pair 1 twice: 1/2 - 1
    assert est.rel_hi == pytest.approx(4 / 2 - 1)  # pair 2 twice
    assert est.diff == pytest.approx(0.5)
    assert (est.diff_lo, est.diff_hi) == (pytest.approx(-1.0), pytest.approx(2.0))


def test_bootstrap_is_seeded_and_brackets_the_estimate() -> None:
    rng = np.random.default_rng(5)
    b = rng.uniform(900, 1100, size=20)
    a = b * 0.9 + rng.normal(0, 20, size=20)
    e1 = paired_bootstrap(a, b, seed=7)
    e2 = paired_bootstrap(a, b, seed=7)
    assert e1 == e2
    assert e1.rel_lo is not None and e1.rel_hi is not None
    assert e1.rel_lo < e1.rel < e1.rel_hi  # type: ignore[operator]
    assert e1.rel_hi < 0  # a clear 10 % reduction is significant over 20 pairs
    assert e1.rel_lo < -0.1 + 0.02 and e1.rel_hi > -0.1 - 0.02


def test_bootstrap_small_and_bad_input() -> None:
    one = paired_bootstrap([1.0], [2.0])
    assert one.n == 1 and one.rel == pytest.approx(-0.5) and one.rel_lo is None
    assert paired_bootstrap([], []).n == 0
    with pytest.raises(ValueError, match="equal length"):
        paired_bootstrap([1.0, 2.0], [1.0])
