"""Descriptives (thesis eq. 6.4-6.6), Pearson correlation and the validity z-transform.

Validity (thesis ch. 6.6.1, 7.5.1, Table 7.2): for each participant the difference between
two conditions is taken for the maximum continuous rating and for the post-hoc rating; both
differences are z-transformed "because of the different scales" and correlated (Pearson).
The z-transform uses μ and σ of eq. 6.4-6.5 (σ with divisor N). Pearson's r is invariant to
any linear transform, so the z-scores change the plots, not r or its p.

Correlations of time series (OMI against the mean CR at 5 Hz, Table 7.5) are not tests of
independent pairs: neighbouring samples of smooth series are alike, and the t test of r then
rejects far too often (two independent AR(1) series, φ = 0.95, 300 samples: p < 0.05 in
about 64 % of draws, ``benchmarks/omi_pmi_autocorrelation.py``).
:func:`pearson_autocorrelated` tests r with the **effective sample size** of Bartlett (1946)
in the form of Pyper & Peterman (1998, eq. 1)::

    1 / n_eff = 1 / n + (2 / n) Σ_{j=1}^{J} ρ̂_x(j) ρ̂_y(j),     J = ⌊f · n⌋

with the usual (biased, divisor n) autocorrelation estimates ρ̂, lags up to f = 1/2 of the
series; n_eff is kept within [3, n]. The t test and the Fisher-z interval of r then use
n_eff instead of n. Pyper & Peterman truncate at n/5; for very persistent series that is
liberal, because the estimated autocorrelations are biased towards 0 (φ = 0.95: 6.4 %
false positives at the 5 % level), while n/2 gives 5.3 % there and 5.1 %, 5.3 %, 4.6 % for
φ = 0, 0.5, 0.8 (2,000 draws each, binomial standard error 0.5 %; the benchmark) — so n/2
is used (chosen; the thesis tests no autocorrelated correlation).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from analysis._stats.results import CorrelationResult, Descriptives
from analysis.exceptions import StatisticsInputError

__all__ = ["EFFECTIVE_N_MAX_LAG", "describe", "effective_sample_size", "pearson",
           "pearson_autocorrelated", "validity_correlation", "zscore", "zscore_differences"]

EFFECTIVE_N_MAX_LAG = 0.5
"""Largest lag of the effective-sample-size sum as a share of n (module docstring)."""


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


def _autocorrelations(x: np.ndarray, lags: int) -> np.ndarray:
    centred = x - x.mean()
    spectrum = np.fft.rfft(centred, 2 * x.size)
    covariance = np.fft.irfft(spectrum * np.conj(spectrum))[: lags + 1]
    return covariance[1:] / covariance[0]


def effective_sample_size(x: ArrayLike, y: ArrayLike,
                          max_lag: float = EFFECTIVE_N_MAX_LAG) -> float:
    """Effective number of independent pairs of two autocorrelated series (module docstring).

    Parameters
    ----------
    x, y : array_like
        Paired series in time order, at least 3 samples, neither constant.
    max_lag : float
        Lag limit J as a share of n (1/2; Pyper & Peterman used 1/5).

    Returns
    -------
    float
        n_eff in [3, n].
    """
    first = _sample(x, "effective_sample_size", "x", 3)
    second = _sample(y, "effective_sample_size", "y", 3)
    if first.shape != second.shape:
        raise StatisticsInputError(f"effective_sample_size: x and y must be paired, found "
                                   f"{first.size} and {second.size} values")
    if not 0.0 < max_lag < 1.0:
        raise StatisticsInputError(f"effective_sample_size: max_lag must be a share in (0, 1), "
                                   f"got {max_lag!r}")
    for name, values in (("x", first), ("y", second)):
        if np.ptp(values) == 0.0:
            raise StatisticsInputError(f"effective_sample_size: {name} is constant")
    n = first.size
    lags = int(max_lag * n)
    if lags < 1:
        return float(n)
    products = _autocorrelations(first, lags) * _autocorrelations(second, lags)
    inverse = 1.0 / n + 2.0 / n * float(products.sum())
    return float(min(max(1.0 / inverse if inverse > 0 else n, 3.0), n))


def pearson_autocorrelated(x: ArrayLike, y: ArrayLike,
                           max_lag: float = EFFECTIVE_N_MAX_LAG) -> CorrelationResult:
    """Pearson's r of two time series, tested with the effective sample size.

    r is the ordinary Pearson r; its p (t with n_eff − 2 df) and 95 % interval (Fisher z
    with n_eff − 3) use :func:`effective_sample_size`. ``p_independent`` is the p of
    :func:`pearson` for comparison.
    """
    plain = pearson(x, y)
    n_eff = effective_sample_size(x, y, max_lag)
    r = plain.r
    if abs(r) < 1.0:
        t = r * np.sqrt((n_eff - 2.0) / (1.0 - r * r))
        p = float(2.0 * stats.t.sf(abs(t), n_eff - 2.0))
    else:
        p = 0.0
    if n_eff > 3.0 and abs(r) < 1.0:
        half = stats.norm.ppf(0.975) / np.sqrt(n_eff - 3.0)
        low, high = float(np.tanh(np.arctanh(r) - half)), float(np.tanh(np.arctanh(r) + half))
    else:
        low, high = -1.0, 1.0
    return CorrelationResult(
        r=r, p=p, n=plain.n, ci_low=low, ci_high=high, n_effective=n_eff,
        p_independent=plain.p,
        p_method=(f"t distribution, n_eff − 2 df (effective sample size, Pyper & Peterman "
                  f"1998, lags ≤ {max_lag:g} n)"))


def validity_correlation(
    cr_a: ArrayLike, cr_b: ArrayLike, pr_a: ArrayLike, pr_b: ArrayLike
) -> CorrelationResult:
    """Pearson correlation of the z-transformed CR and PR differences between two conditions.

    Thesis ch. 6.6.1 / Table 7.2: ``cr_*`` is the per-participant maximum continuous rating
    (or, ch. 8.7.1, the CR at the time of the overall maximum mean CR), ``pr_*`` the post-hoc
    rating, each for conditions a and b.
    """
    return pearson(zscore_differences(cr_a, cr_b), zscore_differences(pr_a, pr_b))
