"""Paired statistics for benchmark comparisons (numpy/scipy only).

Conventions: a paired yes/no comparison of method X against reference Y over n episodes is the
2x2 table ``a`` (both yes), ``b`` (X yes, Y no), ``c`` (X no, Y yes), ``d`` (both no). Differences
are always ``X - Y``.

- ``mcnemar_exact``: two-sided exact binomial test on the discordant pairs b, c.
- ``wilson_interval``: Wilson score interval for one proportion (no continuity correction).
- ``newcombe_paired_interval``: Newcombe (1998) method 10, the square-and-add interval for the
  difference of paired proportions built from the two Wilson intervals and the phi coefficient.
- ``paired_bootstrap_interval``: seeded bootstrap of the mean paired difference; percentile
  (default) or BCa.
- ``zero_count_upper_bound``: the "rule of three" 95 % upper bound 3/n for a zero count.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats as _st

__all__ = [
    "mcnemar_exact",
    "wilson_interval",
    "newcombe_paired_interval",
    "paired_table",
    "paired_bootstrap_interval",
    "zero_count_upper_bound",
    "mean_std",
]


def _z(alpha: float) -> float:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return float(_st.norm.ppf(1.0 - alpha / 2.0))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value: binomial(b + c, 1/2) test on the discordant counts.

    Args:
        b: pairs where the method says yes and the reference no.
        c: pairs where the method says no and the reference yes.
    Returns:
        p = min(1, 2 * P[X <= min(b, c)]), X ~ Bin(b + c, 0.5); 1.0 when b = c = 0.
    """
    b, c = int(b), int(c)
    if b < 0 or c < 0:
        raise ValueError(f"counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    return float(min(1.0, 2.0 * _st.binom.cdf(min(b, c), n, 0.5)))


def wilson_interval(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval for a proportion k / n.

    Args:
        k: successes, 0 <= k <= n.
        n: trials; n = 0 gives the uninformative (0, 1).
        alpha: 1 - confidence level.
    Returns:
        (lo, hi) in [0, 1].
    """
    k, n = int(k), int(n)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    z = _z(alpha)
    z2 = z * z
    p = k / n
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = (z / (1 + z2 / n)) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo, hi = centre - half, centre + half
    # exact endpoints at the boundaries (rounding would otherwise leave 1e-17 residues)
    if k == 0:
        lo = 0.0
    if k == n:
        hi = 1.0
    return max(0.0, lo), min(1.0, hi)


def newcombe_paired_interval(
    a: int, b: int, c: int, d: int, alpha: float = 0.05
) -> tuple[float, float]:
    """Newcombe (1998) method 10 interval for p1 - p2 of paired proportions.

    p1 = (a + b) / n (method yes), p2 = (a + c) / n (reference yes), n = a + b + c + d.
    With Wilson intervals (l1, u1) for p1 and (l2, u2) for p2 and
    phi = C / sqrt((a + b)(c + d)(a + c)(b + d)) (0 when a margin is empty), where
    C = a d - b c - n / 2 if a d - b c > n / 2, 0 if 0 <= a d - b c <= n / 2, else a d - b c
    (Newcombe's correction of the phi estimate):
        lo = D - sqrt((p1 - l1)^2 - 2 phi (p1 - l1)(u2 - p2) + (u2 - p2)^2)
        hi = D + sqrt((u1 - p1)^2 - 2 phi (u1 - p1)(p2 - l2) + (p2 - l2)^2)
    with D = p1 - p2 = (b - c) / n.

    Args:
        a, b, c, d: the paired 2x2 counts (see module docstring).
        alpha: 1 - confidence level.
    Returns:
        (lo, hi) within [-1, 1]; (-1, 1) when n = 0.
    """
    a, b, c, d = (int(v) for v in (a, b, c, d))
    if min(a, b, c, d) < 0:
        raise ValueError(f"counts must be >= 0, got {(a, b, c, d)}")
    n = a + b + c + d
    if n == 0:
        return -1.0, 1.0
    p1 = (a + b) / n
    p2 = (a + c) / n
    l1, u1 = wilson_interval(a + b, n, alpha)
    l2, u2 = wilson_interval(a + c, n, alpha)
    denom = float(a + b) * float(c + d) * float(a + c) * float(b + d)
    # Newcombe's adjustment of the phi numerator: ad - bc - n/2 when ad - bc > n/2, 0 when
    # 0 <= ad - bc <= n/2, ad - bc when negative; phi = 0 when a margin is empty
    cross = a * d - b * c
    if cross > n / 2:
        num = cross - n / 2
    elif cross >= 0:
        num = 0.0
    else:
        num = float(cross)
    phi = 0.0 if denom == 0.0 else num / math.sqrt(denom)
    diff = p1 - p2
    dl1, du1 = p1 - l1, u1 - p1
    dl2, du2 = p2 - l2, u2 - p2
    lo = diff - math.sqrt(max(0.0, dl1 * dl1 - 2 * phi * dl1 * du2 + du2 * du2))
    hi = diff + math.sqrt(max(0.0, du1 * du1 - 2 * phi * du1 * dl2 + dl2 * dl2))
    return max(-1.0, lo), min(1.0, hi)


def paired_table(x: Sequence[bool], y: Sequence[bool]) -> tuple[int, int, int, int]:
    """The 2x2 paired table (a, b, c, d) of method outcomes ``x`` against reference ``y``.

    Args:
        x, y: (n,) booleans, episode i of x paired with episode i of y.
    """
    xa = np.asarray(x, dtype=bool)
    ya = np.asarray(y, dtype=bool)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got {xa.shape} and {ya.shape}")
    a = int(np.sum(xa & ya))
    b = int(np.sum(xa & ~ya))
    c = int(np.sum(~xa & ya))
    d = int(np.sum(~xa & ~ya))
    return a, b, c, d


def paired_bootstrap_interval(
    x: Sequence[float],
    y: Sequence[float],
    n_boot: int = 10000,
    seed: int = 0,
    alpha: float = 0.05,
    method: str = "percentile",
) -> tuple[float, float, float]:
    """Bootstrap interval for the mean paired difference mean(x - y).

    Pairs in which either value is NaN (e.g. time to goal of a failed episode) are dropped.
    Episodes are resampled with replacement as pairs, ``n_boot`` times, from
    ``numpy.random.default_rng(seed)``: the same inputs and seed give the same interval.

    Args:
        x: (n,) method values.
        y: (n,) reference values, paired with x.
        n_boot: bootstrap resamples.
        seed: seed of the resampling generator.
        alpha: 1 - confidence level.
        method: "percentile" (the alpha/2 and 1 - alpha/2 quantiles of the resampled means) or
            "bca" (bias-corrected and accelerated, Efron 1987, acceleration from the jackknife).
    Returns:
        (mean_diff, lo, hi); all NaN when no complete pair remains.
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got {xa.shape} and {ya.shape}")
    if method not in ("percentile", "bca"):
        raise ValueError(f"method must be 'percentile' or 'bca', got {method!r}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    _z(alpha)
    keep = np.isfinite(xa) & np.isfinite(ya)
    diff = xa[keep] - ya[keep]
    n = diff.size
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = float(diff.mean())
    if np.all(diff == diff[0]):
        # every resample has the same mean: the interval is that point
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    # chunked so memory stays O(chunk * n) for large suites
    chunk = max(1, min(n_boot, 2_000_000 // max(n, 1)))
    for start in range(0, n_boot, chunk):
        m = min(chunk, n_boot - start)
        idx = rng.integers(0, n, size=(m, n))
        boot[start:start + m] = diff[idx].mean(axis=1)
    q_lo, q_hi = alpha / 2.0, 1.0 - alpha / 2.0
    if method == "bca":
        frac = float(np.mean(boot < mean))
        frac = min(max(frac, 0.5 / n_boot), 1.0 - 0.5 / n_boot)
        z0 = float(_st.norm.ppf(frac))
        jack = (diff.sum() - diff) / (n - 1) if n > 1 else diff.copy()
        dj = jack.mean() - jack
        den = 6.0 * float(np.sum(dj * dj)) ** 1.5
        acc = float(np.sum(dj ** 3)) / den if den > 0 else 0.0
        za, zb = _st.norm.ppf(q_lo), _st.norm.ppf(q_hi)
        q_lo = float(_st.norm.cdf(z0 + (z0 + za) / (1 - acc * (z0 + za))))
        q_hi = float(_st.norm.cdf(z0 + (z0 + zb) / (1 - acc * (z0 + zb))))
    lo, hi = np.quantile(boot, [q_lo, q_hi])
    return mean, float(lo), float(hi)


def zero_count_upper_bound(n: int) -> float:
    """Approximate 95 % upper bound on a rate when 0 events occurred in n trials: 3 / n.

    Args:
        n: trials (> 0).
    """
    n = int(n)
    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    return min(1.0, 3.0 / n)


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1) of finite values; std NaN with fewer than 2.

    Args:
        values: (k,) per-seed values; NaNs are dropped.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    mean = float(v.mean())
    std = float(v.std(ddof=1)) if v.size > 1 else math.nan
    return mean, std
