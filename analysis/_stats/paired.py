"""Tests of two dependent samples: Lilliefors-selected paired t-test or Wilcoxon signed-rank.

Thesis ch. 6.6 and 8.7: the paired t-test (statistic t) is used for normally distributed
samples, the Wilcoxon signed-rank test (statistic z) otherwise; the Lilliefors test decides.
Here the Lilliefors test is applied to the paired differences a − b (the quantity the
t-test assumes normal), and "normal" means Lilliefors p > 0.05.

Conventions (they differ between packages; these are fixed and tested):

* **Lilliefors p**: statsmodels ``lilliefors(d, dist="norm", pvalmethod="table")`` — a table
  from 10⁷ simulations, linearly interpolated, bounded to [0.001, 0.99]. Chosen over
  ``"approx"`` (Dallal-Wilkinson, only valid for p < 0.1) because it is accurate across
  the whole range around the 0.05 decision; MATLAB ``lillietest`` also uses a simulated
  table. Needs n ≥ 4.
* **Wilcoxon z** as MATLAB ``signrank`` reports it (``stats.zval``, tail ``"both"``):
  z = (W⁺ − n(n+1)/4) / σ, σ² = [n(n+1)(2n+1) − Σ(t³ − t)/2] / 24 — normal approximation
  with tie correction, *no* continuity correction, zero differences dropped first, W⁺ the
  rank sum of the positive differences. So z = sign(W⁺ − n(n+1)/4)·|z|: positive when a
  tends to exceed b. (SciPy reports −|z| for two-sided tests; some old MATLAB releases did
  too.)
* **Wilcoxon p**: like MATLAB's default method choice, the *exact* p is reported when there
  are n ≤ 15 non-zero differences (SciPy ``method="exact"``; with tied |differences| the
  exact conditional distribution over all 2ⁿ sign flips of the mid-ranks, computed by
  convolution as MATLAB does, because SciPy only offers a slow explicit enumeration),
  otherwise the normal-approximation p of the z above. Both are carried in the result
  (``p_exact``, ``p_normal``) and ``p_method`` says which one is ``p``.
* Differences within 64 ulp of the data magnitude are treated as equal (zero or tied), so
  that decimal ratings such as 3.2 − 2.9 and 1.2 − 0.9 tie as they do on paper (MATLAB's
  ``signrank`` uses a tolerance eps(x) + eps(y) likewise).
* **Effect sizes**: Cohen's d_z = mean(d) / s_d with the sample SD (N − 1) of the
  differences, so d_z = t/√n; matched-pairs rank-biserial r = (W⁺ − W⁻)/(W⁺ + W⁻)
  (Kerby 2014), zeros dropped. Both are positive when a > b.
* **No difference**: when every difference a − b is zero (perfectly consistent repetitions)
  the result is the Wilcoxon test's "no difference": W⁺ = 0, z = 0, p = 1 and r = 0, as
  MATLAB's ``signrank`` returns p = 1 for it — a clear result, not an error.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import stats

from analysis._stats.effect_sizes import dz_interval, rank_biserial_interval
from analysis._stats.inputs import Table, as_pair
from analysis._stats.results import (
    TEST_PAIRED_T,
    TEST_WILCOXON,
    HypothesisTestResult,
    format_p,
)
from analysis.exceptions import StatisticsInputError

__all__ = [
    "EXACT_WILCOXON_MAX_N",
    "cohens_dz",
    "lilliefors_p",
    "paired_t_test",
    "paired_test",
    "rank_biserial_r",
    "wilcoxon_signed_rank",
]

EXACT_WILCOXON_MAX_N = 15
"""Largest number of non-zero differences for which the exact Wilcoxon p is reported
(MATLAB ``signrank``'s default switch between exact and approximate)."""

_TIE_ULPS = 64
_LILLIEFORS_MIN_N = 4


def lilliefors_p(x: ArrayLike) -> float:
    """Lilliefors normality p of a sample (statsmodels, ``pvalmethod="table"``).

    Parameters
    ----------
    x : array_like
        1-D sample, at least 4 finite, not all equal values.

    Returns
    -------
    float
        p in [0.001, 0.99]; small p rejects normality.
    """
    values = np.asarray(x, dtype=float)
    if values.ndim != 1 or values.size < _LILLIEFORS_MIN_N:
        raise StatisticsInputError(
            f"lilliefors_p: needs a 1-D sample of at least {_LILLIEFORS_MIN_N} values, "
            f"found shape {values.shape}"
        )
    if not np.isfinite(values).all():
        raise StatisticsInputError("lilliefors_p: the sample contains NaN or infinite values")
    if np.ptp(values) == 0.0:
        raise StatisticsInputError(
            f"lilliefors_p: all {values.size} values are equal; normality is undefined"
        )
    from statsmodels.stats.diagnostic import lilliefors

    return float(lilliefors(values, dist="norm", pvalmethod="table")[1])


def _differences(table: Table) -> np.ndarray:
    """Return a − b without representation noise: near-zeros set to 0, near-ties made equal."""
    values = table.values
    d = values[:, 0] - values[:, 1]
    tol = _TIE_ULPS * np.finfo(float).eps * float(np.abs(values).max())
    d[np.abs(d) <= tol] = 0.0
    magnitude = np.abs(d)
    order = np.argsort(magnitude, kind="stable")
    sorted_magnitude = magnitude[order]
    new_group = np.concatenate(([True], np.diff(sorted_magnitude) > tol))
    group_value = sorted_magnitude[new_group][np.cumsum(new_group) - 1]
    magnitude[order] = group_value
    return np.sign(d) * magnitude


def _cohens_dz(d: np.ndarray) -> float:
    return float(d.mean() / d.std(ddof=1))


def _signed_ranks(d: np.ndarray) -> tuple[float, float, int]:
    nonzero = d[d != 0.0]
    ranks = stats.rankdata(np.abs(nonzero))
    w_plus = float(ranks[nonzero > 0].sum())
    total = nonzero.size * (nonzero.size + 1) / 2.0
    return w_plus, total - w_plus, nonzero.size


def _exact_p_tied(nonzero: np.ndarray, w_plus: float) -> float:
    """Exact two-sided p of W⁺ over all 2ⁿ sign flips of the tied (mid-)ranks.

    SciPy's exact distribution assumes untied ranks and its permutation test enumerates
    the 2ⁿ flips explicitly (≈ 2 s for n = 15 against ≈ 2 ms here, see
    ``benchmarks/bench_wilcoxon_exact_ties.py``), so the null distribution is built here by
    convolution: mid-ranks are multiples of 1/2, hence integer weights 2·rank, and the
    count of sign patterns giving each W⁺ follows from one pass per observation (the
    method of MATLAB ``signrank``'s exact branch). p = 2·min(P(W⁺ ≤ w), P(W⁺ ≥ w)) ≤ 1.
    """
    weights = np.rint(2.0 * stats.rankdata(np.abs(nonzero))).astype(int)
    counts = np.zeros(weights.sum() + 1)
    counts[0] = 1.0
    for weight in weights:
        shifted = np.zeros_like(counts)
        shifted[weight:] = counts[:-weight]
        counts += shifted
    target = round(2.0 * w_plus)
    total = counts.sum()
    tail = min(counts[: target + 1].sum(), counts[target:].sum()) / total
    return float(min(1.0, 2.0 * tail))


def cohens_dz(a: ArrayLike, b: ArrayLike) -> float:
    """Cohen's d_z of paired samples: mean(a − b) / SD(a − b), SD with divisor N − 1.

    Equals t/√n of the paired t-test (Lakens 2013).
    """
    d = _differences(as_pair(a, b, what="cohens_dz", min_rows=2))
    if d.std() == 0.0:
        raise StatisticsInputError("cohens_dz: all differences a − b are equal; d_z undefined")
    return _cohens_dz(d)


def rank_biserial_r(a: ArrayLike, b: ArrayLike) -> float:
    """Matched-pairs rank-biserial r = (W⁺ − W⁻)/(W⁺ + W⁻) of a − b, zeros dropped.

    Kerby (2014), "The simple difference formula"; the value JASP reports as "rank-biserial
    correlation" for the Wilcoxon signed-rank test. Range [−1, 1], positive when a > b.
    """
    d = _differences(as_pair(a, b, what="rank_biserial_r", min_rows=1))
    w_plus, w_minus, n_nonzero = _signed_ranks(d)
    if n_nonzero == 0:
        raise StatisticsInputError("rank_biserial_r: all differences a − b are zero")
    return (w_plus - w_minus) / (w_plus + w_minus)


def _t_result(table: Table, d: np.ndarray, reason: str, normality_p: float | None):
    if d.std() == 0.0:
        raise StatisticsInputError(
            f"paired_t_test: all {d.size} differences a − b are equal ({d[0]:g}); t is undefined"
        )
    res = stats.ttest_rel(table.values[:, 0], table.values[:, 1])
    return HypothesisTestResult(
        test=TEST_PAIRED_T, statistic_name="t", statistic=float(res.statistic),
        df=float(res.df), p=float(res.pvalue), p_method="t distribution",
        effect_size_name="Cohen's d_z", effect_size=_cohens_dz(d), n=d.size,
        conditions=table.columns, reason=reason, normality_p=normality_p,
        excluded=table.excluded, effect_size_ci=dz_interval(_cohens_dz(d), d.size),
    )


def _no_difference(table: Table, d: np.ndarray, reason: str) -> HypothesisTestResult:
    """Return the Wilcoxon result when every difference is zero: z = 0, p = 1, r = 0."""
    return HypothesisTestResult(
        test=TEST_WILCOXON, statistic_name="z", statistic=0.0, df=None, p=1.0,
        p_method="no difference (all differences zero; p = 1 as MATLAB signrank)",
        effect_size_name="matched-pairs rank-biserial r", effect_size=0.0, n=d.size,
        conditions=table.columns, reason=reason, p_exact=1.0, p_normal=1.0, signed_rank=0.0,
        n_nonzero=0, excluded=table.excluded,
    )


def _wilcoxon_result(table: Table, d: np.ndarray, reason: str, normality_p: float | None):
    w_plus, w_minus, n_nonzero = _signed_ranks(d)
    if n_nonzero == 0:
        return _no_difference(table, d, f"{reason}; all {d.size} differences a − b are zero: "
                                        "no difference")
    nonzero = d[d != 0.0]
    approx = stats.wilcoxon(
        nonzero, alternative="greater", method="asymptotic", correction=False
    )
    z = float(approx.zstatistic)
    p_normal = float(2.0 * stats.norm.sf(abs(z)))
    p_exact = None
    if n_nonzero <= EXACT_WILCOXON_MAX_N:
        if np.unique(np.abs(nonzero)).size < n_nonzero:
            p_exact, p_method = _exact_p_tied(nonzero, w_plus), "exact (tied ranks)"
        else:
            p_exact, p_method = float(stats.wilcoxon(nonzero, method="exact").pvalue), "exact"
        p = p_exact
        which = f"exact p (n = {n_nonzero} ≤ {EXACT_WILCOXON_MAX_N} non-zero differences)"
    else:
        p, p_method = p_normal, "normal approximation"
        which = f"normal-approximation p (n = {n_nonzero} > {EXACT_WILCOXON_MAX_N})"
    return HypothesisTestResult(
        test=TEST_WILCOXON, statistic_name="z", statistic=z, df=None, p=p,
        p_method=p_method, effect_size_name="matched-pairs rank-biserial r",
        effect_size=(w_plus - w_minus) / (w_plus + w_minus), n=d.size,
        conditions=table.columns, reason=f"{reason}; {which}", normality_p=normality_p,
        p_exact=p_exact, p_normal=p_normal, signed_rank=w_plus, n_nonzero=n_nonzero,
        excluded=table.excluded,
        effect_size_ci=rank_biserial_interval((w_plus - w_minus) / (w_plus + w_minus),
                                              n_nonzero),
    )


def paired_t_test(
    a: ArrayLike | pd.Series, b: ArrayLike | pd.Series, *, nan_policy: str = "raise"
) -> HypothesisTestResult:
    """Paired t-test of a − b (SciPy ``ttest_rel``) with Cohen's d_z, without a normality check.

    Parameters
    ----------
    a, b : array_like or pandas.Series
        Paired samples (same length, matched by position), at least 2 pairs.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops pairs with a missing value and lists them in ``excluded``.
    """
    table = as_pair(a, b, what="paired_t_test", min_rows=2, nan_policy=nan_policy)
    return _t_result(table, _differences(table), "paired t-test requested directly", None)


def wilcoxon_signed_rank(
    a: ArrayLike | pd.Series, b: ArrayLike | pd.Series, *, nan_policy: str = "raise"
) -> HypothesisTestResult:
    """Wilcoxon signed-rank test of a − b with MATLAB-style z (see module conventions).

    ``statistic`` is z = (W⁺ − n(n+1)/4)/σ (tie-corrected, no continuity correction);
    ``p`` is exact for n ≤ 15 non-zero differences, else the normal approximation.

    Parameters
    ----------
    a, b : array_like or pandas.Series
        Paired samples (same length, matched by position).
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops pairs with a missing value and lists them in ``excluded``.
    """
    table = as_pair(a, b, what="wilcoxon_signed_rank", min_rows=1, nan_policy=nan_policy)
    return _wilcoxon_result(table, _differences(table), "Wilcoxon test requested directly", None)


def paired_test(
    a: ArrayLike | pd.Series,
    b: ArrayLike | pd.Series,
    *,
    alpha: float = 0.05,
    nan_policy: str = "raise",
) -> HypothesisTestResult:
    """Compare two dependent samples as in thesis ch. 6.6 / 8.7.

    The Lilliefors test of the differences a − b selects the test: p > ``alpha`` → paired
    t-test (t, df = n − 1, Cohen's d_z); otherwise the Wilcoxon signed-rank test (MATLAB z,
    matched-pairs rank-biserial r). The result carries ``normality_p`` and a ``reason``.

    Parameters
    ----------
    a, b : array_like or pandas.Series
        Paired samples (same length, matched by position), at least 4 pairs (Lilliefors).
        Series names become the condition names.
    alpha : float
        Level of the normality check (thesis: 0.05).
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops pairs with a missing value and lists them in ``excluded``.

    Returns
    -------
    HypothesisTestResult
        ``test``, ``statistic``, ``df``, ``p``, ``normality_p``, ``effect_size`` (+ name),
        ``n`` and ``reason``.

    All differences zero gives the Wilcoxon "no difference" result (z = 0, p = 1, r = 0;
    module docstring).

    Raises
    ------
    StatisticsInputError
        Fewer than 4 pairs, unpaired lengths or missing values (with ``nan_policy="raise"``).
    """
    table = as_pair(a, b, what="paired_test", min_rows=_LILLIEFORS_MIN_N, nan_policy=nan_policy)
    d = _differences(table)
    excluded = f" ({len(table.excluded)} incomplete pairs excluded)" if table.excluded else ""
    if not np.any(d):
        return _no_difference(table, d, f"all {d.size} differences a − b are zero: normality "
                                        f"and t undefined → Wilcoxon signed-rank test, no "
                                        f"difference (p = 1){excluded}")
    if np.ptp(d) == 0.0:
        reason = (f"all {d.size} differences equal ({d[0]:g}): normality undefined, "
                  f"t undefined → Wilcoxon signed-rank test{excluded}")
        return _wilcoxon_result(table, d, reason, None)
    normality_p = lilliefors_p(d)
    if normality_p > alpha:
        reason = (f"Lilliefors {format_p(normality_p)} > {alpha:g}: differences compatible "
                  f"with normality → paired t-test{excluded}")
        return _t_result(table, d, reason, normality_p)
    reason = (f"Lilliefors {format_p(normality_p)} ≤ {alpha:g}: differences not normal "
              f"→ Wilcoxon signed-rank test{excluded}")
    return _wilcoxon_result(table, d, reason, normality_p)
