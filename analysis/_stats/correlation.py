"""Descriptives (thesis eq. 6.4-6.6), Pearson correlation and the validity z-transform.

Validity (thesis ch. 6.6.1, 7.5.1, Table 7.2): for each participant the difference between
two conditions is taken for the maximum continuous rating and for the post-hoc rating; both
differences are z-transformed "because of the different scales" and correlated (Pearson).
The z-transform uses μ and σ of eq. 6.4-6.5 (σ with divisor N). Pearson's r is invariant to
any linear transform, so the z-scores change the plots, not r or its p.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from analysis._stats.results import CorrelationResult, Descriptives
from analysis.exceptions import StatisticsInputError

__all__ = ["describe", "pearson", "validity_correlation", "zscore", "zscore_differences"]


def _sample(x: ArrayLike, what: str, name: str, min_n: int) -> np.ndarray:
    try:
        values = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise StatisticsInputError(f"{what}: {name} must be numeric") from None
    if values.ndim != 1:
        raise StatisticsInputError(f"{what}: {name} must be 1-D, found shape {values.shape}")
    if not np.isfinite(values).all():
        bad = np.flatnonzero(~np.isfinite(values)).tolist()[:5]
        raise StatisticsInputError(f"{what}: {name} has NaN or infinite values at {bad}")
    if values.size < min_n:
        raise StatisticsInputError(
            f"{what}: {name} needs at least {min_n} values, found {values.size}"
        )
    return values


def describe(x: ArrayLike) -> Descriptives:
    """Mean μ (eq. 6.4), σ with divisor N (eq. 6.5), σ* = σ/√N (eq. 6.6), plus N − 1 versions.

    The report uses ``sd``/``se`` (the thesis' definitions) for means with standard-error
    bands; ``sd_sample``/``se_sample`` are the unbiased versions most software prints.
    """
    values = _sample(x, "describe", "x", 1)
    n = values.size
    sd = float(values.std(ddof=0))
    sd_sample = float(values.std(ddof=1)) if n > 1 else float("nan")
    return Descriptives(
        n=n, mean=float(values.mean()), sd=sd, se=sd / np.sqrt(n),
        sd_sample=sd_sample, se_sample=sd_sample / np.sqrt(n),
    )


def zscore(x: ArrayLike) -> np.ndarray:
    """Return z = (x − μ)/σ with μ, σ of eq. 6.4-6.5 (divisor N, as SciPy ``zscore`` ddof=0)."""
    values = _sample(x, "zscore", "x", 2)
    sd = values.std(ddof=0)
    if sd == 0.0:
        raise StatisticsInputError(f"zscore: all {values.size} values are equal; σ = 0")
    return (values - values.mean()) / sd


def zscore_differences(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """z-scores of the paired between-condition differences a − b (thesis ch. 6.6.1).

    Parameters
    ----------
    a, b : array_like
        One value per participant for the two conditions (same order).
    """
    first = _sample(a, "zscore_differences", "a", 2)
    second = _sample(b, "zscore_differences", "b", 2)
    if first.shape != second.shape:
        raise StatisticsInputError(
            f"zscore_differences: a and b must be paired, found {first.size} and "
            f"{second.size} values"
        )
    return zscore(first - second)


def pearson(x: ArrayLike, y: ArrayLike) -> CorrelationResult:
    """Pearson's r with two-sided p and 95 % CI (SciPy ``pearsonr``; equals R ``cor.test``).

    Parameters
    ----------
    x, y : array_like
        Paired samples, at least 3 pairs, neither constant.
    """
    first = _sample(x, "pearson", "x", 3)
    second = _sample(y, "pearson", "y", 3)
    if first.shape != second.shape:
        raise StatisticsInputError(
            f"pearson: x and y must be paired, found {first.size} and {second.size} values"
        )
    for name, values in (("x", first), ("y", second)):
        if np.ptp(values) == 0.0:
            raise StatisticsInputError(f"pearson: {name} is constant; r is undefined")
    res = stats.pearsonr(first, second)
    ci = res.confidence_interval(confidence_level=0.95)
    return CorrelationResult(
        r=float(res.statistic), p=float(res.pvalue), n=first.size,
        ci_low=float(ci.low), ci_high=float(ci.high),
    )


def validity_correlation(
    cr_a: ArrayLike, cr_b: ArrayLike, pr_a: ArrayLike, pr_b: ArrayLike
) -> CorrelationResult:
    """Pearson correlation of the z-transformed CR and PR differences between two conditions.

    Thesis ch. 6.6.1 / Table 7.2: ``cr_*`` is the per-participant maximum continuous rating
    (or, ch. 8.7.1, the CR at the time of the overall maximum mean CR), ``pr_*`` the post-hoc
    rating, each for conditions a and b.
    """
    return pearson(zscore_differences(cr_a, cr_b), zscore_differences(pr_a, pr_b))
