"""Known-answer tests of the paired statistics in jppd_core.stats."""

from __future__ import annotations

import math
from fractions import Fraction
from math import comb

import numpy as np
import pytest

from jppd_core import stats


def test_mcnemar_b10_c2_known_p():
    # 2 * P[Bin(12, 1/2) <= 2] = 2 * (1 + 12 + 66) / 4096 = 0.0385742...
    assert stats.mcnemar_exact(10, 2) == pytest.approx(0.03857421875, abs=1e-12)
    assert stats.mcnemar_exact(2, 10) == stats.mcnemar_exact(10, 2)


def test_mcnemar_edge_cases():
    assert stats.mcnemar_exact(0, 0) == 1.0
    assert stats.mcnemar_exact(5, 5) == 1.0  # capped at 1
    # b = 0, c = 6: 2 / 64
    assert stats.mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    with pytest.raises(ValueError):
        stats.mcnemar_exact(-1, 3)


def test_mcnemar_against_exact_fraction_enumeration():
    for b, c in [(3, 9), (7, 1), (13, 20)]:
        n = b + c
        tail = sum(Fraction(comb(n, k), 2 ** n) for k in range(min(b, c) + 1))
        assert stats.mcnemar_exact(b, c) == pytest.approx(float(min(1, 2 * tail)), rel=1e-12)


def test_wilson_known_values():
    # closed form for k = 0: (0, z^2 / (n + z^2))
    z = 1.959963984540054
    lo, hi = stats.wilson_interval(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(z * z / (10 + z * z), rel=1e-12)
    # Newcombe (1998, Stat Med 17:857, single-proportion paper) example 81/263: 0.2553 to 0.3662
    lo, hi = stats.wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    assert stats.wilson_interval(0, 0) == (0.0, 1.0)


def test_newcombe_paired_published_examples():
    # Newcombe (1998, Stat Med 17:2635) example (a): a=36, b=12, c=2, d=0 -> 0.0569 to 0.3404
    lo, hi = stats.newcombe_paired_interval(36, 12, 2, 0)
    assert (round(lo, 4), round(hi, 4)) == (0.0569, 0.3404)
    # Altman et al. (2000) "Statistics with confidence", Table 6.2 worked example
    # (14, 5, 0, 22) -> 0.011 to 0.226; this one exercises the phi adjustment (ad - bc > n/2)
    lo, hi = stats.newcombe_paired_interval(14, 5, 0, 22)
    assert (round(lo, 3), round(hi, 3)) == (0.011, 0.226)


def _newcombe_by_hand(a, b, c, d, z=1.959963984540054):
    """Independent route: Wilson limits as roots of the score quadratic, then square-and-add."""
    n = a + b + c + d

    def wilson_roots(k):
        # (p - p_hat)^2 = z^2 p (1 - p) / n  <=>  (1 + z^2/n) p^2 - (2 p_hat + z^2/n) p + p_hat^2 = 0
        ph = k / n
        qa, qb, qc = 1 + z * z / n, -(2 * ph + z * z / n), ph * ph
        r = np.sort(np.roots([qa, qb, qc]).real)
        return float(r[0]), float(r[1])

    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_roots(a + b)
    l2, u2 = wilson_roots(a + c)
    cross = a * d - b * c
    num = cross - n / 2 if cross > n / 2 else (0 if cross >= 0 else cross)
    den = math.sqrt((a + b) * (c + d) * (a + c) * (b + d))
    phi = num / den if den else 0.0
    lo = (p1 - p2) - math.sqrt((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2)
    hi = (p1 - p2) + math.sqrt((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2)
    return lo, hi


@pytest.mark.parametrize("table", [(10, 3, 7, 30), (40, 1, 0, 9), (5, 2, 9, 34), (20, 6, 6, 18)])
def test_newcombe_matches_independent_computation(table):
    assert stats.newcombe_paired_interval(*table) == pytest.approx(_newcombe_by_hand(*table), abs=1e-9)


def test_newcombe_properties():
    # symmetric under swapping the methods, contains the point estimate, inside [-1, 1]
    lo, hi = stats.newcombe_paired_interval(10, 3, 7, 30)
    lo2, hi2 = stats.newcombe_paired_interval(10, 7, 3, 30)
    assert (lo, hi) == pytest.approx((-hi2, -lo2))
    assert lo < (3 - 7) / 50 < hi
    # no discordant pairs: the interval still has width (unlike a bootstrap)
    lo, hi = stats.newcombe_paired_interval(0, 0, 0, 50)
    assert lo < 0 < hi and hi > 0.03
    assert stats.newcombe_paired_interval(0, 0, 0, 0) == (-1.0, 1.0)


def test_paired_table():
    x = [True, True, False, False, True]
    y = [True, False, True, False, False]
    assert stats.paired_table(x, y) == (1, 2, 1, 1)


def test_bootstrap_constant_difference_is_zero_width():
    rng = np.random.default_rng(3)
    y = rng.normal(size=40)
    x = y + 0.25
    m, lo, hi = stats.paired_bootstrap_interval(x, y, n_boot=500, seed=1)
    assert m == pytest.approx(0.25) and lo == pytest.approx(0.25) and hi == pytest.approx(0.25)
    m, lo, hi = stats.paired_bootstrap_interval(x, y, n_boot=500, seed=1, method="bca")
    assert lo == pytest.approx(0.25) and hi == pytest.approx(0.25)


def test_bootstrap_is_seeded_and_drops_nan_pairs():
    rng = np.random.default_rng(0)
    x = rng.normal(size=30)
    y = rng.normal(size=30)
    a = stats.paired_bootstrap_interval(x, y, n_boot=300, seed=7)
    b = stats.paired_bootstrap_interval(x, y, n_boot=300, seed=7)
    assert a == b
    x2 = np.append(x, np.nan)
    y2 = np.append(y, 100.0)
    assert stats.paired_bootstrap_interval(x2, y2, n_boot=300, seed=7) == a
    assert all(math.isnan(v) for v in stats.paired_bootstrap_interval([np.nan], [1.0]))


def test_bootstrap_pairing_removes_shared_variation():
    # a large shared per-episode effect cancels in the paired difference: the interval is narrow
    rng = np.random.default_rng(5)
    common = rng.normal(scale=10.0, size=60)
    x = common + 1.0 + rng.normal(scale=0.1, size=60)
    y = common + rng.normal(scale=0.1, size=60)
    m, lo, hi = stats.paired_bootstrap_interval(x, y, n_boot=1000, seed=0)
    assert lo < 1.0 < hi
    assert hi - lo < 0.2


@pytest.mark.parametrize("method", ["percentile", "bca"])
def test_bootstrap_coverage_near_95_percent(method):
    # 300 synthetic data sets of 40 pairs, true mean difference 0.5: about 95 % must cover it
    # (percentile bootstrap of a mean with n = 40 under-covers slightly; binomial sd ~1.3 %)
    hits = 0
    reps = 300
    for r in range(reps):
        rng = np.random.default_rng(1000 + r)
        y = rng.normal(size=40)
        x = y + 0.5 + rng.normal(size=40)
        _, lo, hi = stats.paired_bootstrap_interval(x, y, n_boot=400, seed=r, method=method)
        hits += lo <= 0.5 <= hi
    assert 0.90 <= hits / reps <= 0.985


def test_zero_count_upper_bound_and_mean_std():
    assert stats.zero_count_upper_bound(50) == pytest.approx(0.06)
    assert stats.zero_count_upper_bound(2) == 1.0
    with pytest.raises(ValueError):
        stats.zero_count_upper_bound(0)
    m, s = stats.mean_std([1.0, 2.0, 3.0])
    assert m == 2.0 and s == pytest.approx(1.0)
    m, s = stats.mean_std([4.0])
    assert m == 4.0 and math.isnan(s)
