"""Paired tests for two groups of runs over the same seeds (numpy and math only, no scipy).

Two p-values are given, because with the handful of seeds a run costs they disagree:

- the paired t-test (assumes the seed-to-seed differences are roughly normal);
- the exact sign-flip (permutation) test of the mean difference, which assumes only that the
  differences are symmetric under the null. With n pairs its smallest possible two-sided p-value is
  2 / 2^n: with 3 seeds, 0.25, so 3 seeds can never show a difference at the 5 % level this way.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

EXACT_MAX_PAIRS = 16  # 2^16 sign patterns; above, a seeded Monte Carlo estimate
MONTE_CARLO_SAMPLES = 20000


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularized incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        for num in (
            m * (b - m) * x / ((a + m2 - 1) * (a + m2)),
            -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta I_x(a, b) for 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(ln)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, dof: int) -> float:
    """Two-sided p-value of Student's t with ``dof`` degrees of freedom."""
    if not math.isfinite(t):
        return 0.0
    return betainc(dof / 2.0, 0.5, dof / (dof + t * t))


def paired_t(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(t statistic, two-sided p) of the mean of b - a; (nan, nan) with fewer than 2 pairs."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = d.size
    if n < 2:
        return float("nan"), float("nan")
    sd = float(d.std(ddof=1))
    mean = float(d.mean())
    if sd == 0.0:
        return (0.0, 1.0) if mean == 0.0 else (math.copysign(math.inf, mean), 0.0)
    t = mean / (sd / math.sqrt(n))
    return t, t_two_sided_p(t, n - 1)


def sign_flip_p(a: np.ndarray, b: np.ndarray, seed: int = 0) -> float:
    """Two-sided p of the mean of b - a under random sign flips (exact up to EXACT_MAX_PAIRS pairs)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = d.size
    if n == 0:
        return float("nan")
    observed = abs(d.mean())
    if n <= EXACT_MAX_PAIRS:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
    else:
        signs = np.random.default_rng(seed).choice((1.0, -1.0), size=(MONTE_CARLO_SAMPLES, n))
    means = np.abs(signs @ d) / n
    return float(np.mean(means >= observed - 1e-12 * max(observed, 1.0)))
