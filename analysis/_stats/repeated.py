"""Repeated-measures comparisons: rm-ANOVA or Friedman chosen by Mauchly, with post-hoc pairs.

Thesis ch. 6.6 / 7.5: three or more dependent samples are compared with a repeated-measures
ANOVA (statistic F) if Mauchly's test is "positive" (p > 0.05), otherwise with the Friedman
test (statistic χ²). Two conditions are compared with :func:`analysis.stats.paired_test`;
:func:`compare_conditions` applies that split and runs Holm-corrected pairwise post-hoc
tests after a significant omnibus test.

* F, its degrees of freedom and p come from statsmodels ``AnovaRM``; partial η² =
  SS_cond / (SS_cond + SS_error) = F·df₁ / (F·df₁ + df₂). statsmodels has no sphericity
  correction, so ε_GG (see :mod:`analysis._stats.sphericity`) and the Greenhouse-Geisser p =
  P(F_{ε·df₁, ε·df₂} > F) are computed here.
* Friedman χ² and p come from SciPy ``friedmanchisquare`` (tie-corrected, χ² with k − 1 df,
  equal to R ``friedman.test`` and MATLAB ``friedman`` with reps = 1); Kendall's W =
  χ² / (n (k − 1)).
* Post-hoc: every pair of conditions with :func:`paired_test` (Lilliefors selects t or
  Wilcoxon per pair), p adjusted with Holm's step-down method (statsmodels
  ``multipletests``) over the family of all k(k − 1)/2 pairs. A pair that cannot be tested
  (e.g. fewer than 4 subjects) is reported as not tested, with the reason, beside the
  omnibus result, and counts in the family as p = 1 (it never rejects and the family keeps
  its size, so the correction of the others is not weakened).

Degenerate but clear data give a defined result, not an error:

* no subject × condition variance (every subject has the same profile up to an offset,
  e.g. ``x_i + [0, 1, 2]``): Mauchly's W and the F ratio are undefined (0/0, the residual
  variance is zero) → Friedman test, which ranks within subjects (there: χ² = n(k − 1),
  W = 1 when all profiles agree);
* every subject rates all conditions equally: "no difference", χ² = 0, p = 1, W = 0, as
  the Wilcoxon test's all-zero case (:mod:`analysis._stats.paired`).
"""

from __future__ import annotations

import dataclasses
from itertools import combinations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import stats

from analysis._stats.effect_sizes import kendall_w_interval, partial_eta_interval
from analysis._stats.inputs import Table, as_table
from analysis._stats.paired import paired_test
from analysis._stats.results import (
    TEST_FRIEDMAN,
    TEST_NOT_RUN,
    TEST_RM_ANOVA,
    ConditionComparison,
    HypothesisTestResult,
    PairwiseComparison,
    SphericityResult,
    format_p,
)
from analysis._stats.sphericity import contrast_eigenvalues, epsilons, mauchly_from_residuals
from analysis.exceptions import SphericityUndefinedError, StatisticsInputError

__all__ = [
    "compare_conditions",
    "friedman",
    "posthoc_pairwise",
    "repeated_measures_test",
    "rm_anova",
]


def _table(data, what: str, nan_policy: str, min_columns: int = 2) -> Table:
    return as_table(
        data, what=what, min_rows=2, min_columns=min_columns, nan_policy=nan_policy,
        row_name="subject", column_name="condition",
    )


def _frame(table: Table) -> pd.DataFrame:
    return pd.DataFrame(table.values, index=list(table.rows), columns=list(table.columns))


def _sphericity(table: Table) -> SphericityResult | None:
    values = table.values
    try:
        return mauchly_from_residuals(values - values.mean(axis=0), values.shape[0] - 1)
    except SphericityUndefinedError:
        return None


def _without_interaction(table: Table) -> bool:
    """Tell whether every subject has the same profile up to an offset (no residual)."""
    values = table.values
    return bool(contrast_eigenvalues(values - values.mean(axis=0), values.shape[0] - 1).max()
                <= 0.0)


def _rm_anova(table: Table, sphericity: SphericityResult | None, reason: str):
    from statsmodels.stats.anova import AnovaRM

    values = table.values
    n, k = values.shape
    eigenvalues = contrast_eigenvalues(values - values.mean(axis=0), n - 1)
    if eigenvalues.max() <= 0.0:
        raise StatisticsInputError(
            "rm_anova: no subject × condition variance (every subject has the same profile "
            "up to an offset); F is undefined"
        )
    long = pd.DataFrame({
        "subject": np.repeat(np.arange(n), k),
        "condition": np.tile(np.arange(k), n),
        "value": values.ravel(),
    })
    row = AnovaRM(long, depvar="value", subject="subject", within=["condition"]).fit()
    row = row.anova_table.iloc[0]
    f, df1, df2, p = (float(row[c]) for c in ("F Value", "Num DF", "Den DF", "Pr > F"))
    gg, hf = epsilons(eigenvalues, n - 1)
    return HypothesisTestResult(
        test=TEST_RM_ANOVA, statistic_name="F", statistic=f, df=(df1, df2), p=p,
        p_method="F distribution (uncorrected)", effect_size_name="partial eta^2",
        effect_size=f * df1 / (f * df1 + df2), n=n, conditions=table.columns, reason=reason,
        sphericity_w=None if sphericity is None else sphericity.W,
        sphericity_p=None if sphericity is None else sphericity.p,
        epsilon_gg=gg, epsilon_hf=hf, p_gg=float(stats.f.sf(f, gg * df1, gg * df2)),
        excluded=table.excluded, effect_size_ci=partial_eta_interval(f, df1, df2),
    )


def _friedman(table: Table, reason: str) -> HypothesisTestResult:
    values = table.values
    n, k = values.shape
    if k < 3:
        raise StatisticsInputError(
            f"friedman: needs at least 3 conditions, found {k}; compare two conditions "
            f"with paired_test"
        )
    if np.all(np.ptp(values, axis=1) == 0.0):
        return HypothesisTestResult(
            test=TEST_FRIEDMAN, statistic_name="chi2", statistic=0.0, df=float(k - 1), p=1.0,
            p_method="no difference (every subject rates all conditions equally)",
            effect_size_name="Kendall's W", effect_size=0.0, n=n, conditions=table.columns,
            reason=f"{reason}; every subject rates all {k} conditions equally: no difference",
            excluded=table.excluded,
        )
    res = stats.friedmanchisquare(*values.T)
    chi2 = float(res.statistic)
    return HypothesisTestResult(
        test=TEST_FRIEDMAN, statistic_name="chi2", statistic=chi2, df=float(k - 1),
        p=float(res.pvalue), p_method="chi-square approximation (tie-corrected)",
        effect_size_name="Kendall's W", effect_size=chi2 / (n * (k - 1)), n=n,
        conditions=table.columns, reason=reason, excluded=table.excluded,
        effect_size_ci=kendall_w_interval(values),
    )


def rm_anova(data: ArrayLike | pd.DataFrame, *, nan_policy: str = "raise") -> HypothesisTestResult:
    """One-way repeated-measures ANOVA (statsmodels ``AnovaRM``) with ε and GG-corrected p.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), n ≥ 2, k ≥ 2.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops subjects with a missing value and lists them in ``excluded``.

    Returns
    -------
    HypothesisTestResult
        F with df (k − 1, (n − 1)(k − 1)), uncorrected p, ``p_gg``, partial η², Mauchly's
        W and p (None if n − 1 < k − 1), ε_GG and ε_HF.
    """
    table = _table(data, "rm_anova", nan_policy)
    return _rm_anova(table, _sphericity(table), "repeated-measures ANOVA requested directly")


def friedman(data: ArrayLike | pd.DataFrame, *, nan_policy: str = "raise") -> HypothesisTestResult:
    """Friedman test (SciPy ``friedmanchisquare``) with Kendall's W.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), k ≥ 3 (for two use :func:`paired_test`).
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops subjects with a missing value and lists them in ``excluded``.
    """
    table = _table(data, "friedman", nan_policy, min_columns=3)
    return _friedman(table, "Friedman test requested directly")


def _omnibus(table: Table, alpha: float) -> HypothesisTestResult:
    n, k = table.values.shape
    excluded = f" ({len(table.excluded)} incomplete subjects excluded)" if table.excluded else ""
    if k >= 3 and _without_interaction(table):
        return _friedman(table, f"no subject × condition variance (every subject has the same "
                                f"profile up to an offset): Mauchly's W and F undefined → "
                                f"Friedman test{excluded}")
    sphericity = _sphericity(table)
    if sphericity is None:
        reason = (f"Mauchly's test undefined ({n} subjects for {k} conditions, n − 1 < k − 1): "
                  f"sphericity cannot be checked → Friedman test, which does not assume "
                  f"it{excluded}")
        anova = _rm_anova(table, None, reason)
    elif sphericity.trivial:
        reason = (f"k = 2 conditions: a single contrast, so sphericity holds trivially "
                  f"(W = 1) → repeated-measures ANOVA{excluded}")
        return _rm_anova(table, sphericity, reason)
    else:
        check = (f"Mauchly W = {sphericity.W:.3f}, χ²({sphericity.df}) = {sphericity.chi2:.2f}, "
                 f"{format_p(sphericity.p)}")
        if sphericity.p > alpha:
            reason = (f"{check} > {alpha:g}: sphericity not rejected → repeated-measures "
                      f"ANOVA{excluded}")
            return _rm_anova(table, sphericity, reason)
        reason = f"{check} ≤ {alpha:g}: sphericity rejected → Friedman test{excluded}"
        anova = _rm_anova(table, sphericity, reason)
    return dataclasses.replace(
        _friedman(table, reason), sphericity_w=anova.sphericity_w,
        sphericity_p=anova.sphericity_p, epsilon_gg=anova.epsilon_gg,
        epsilon_hf=anova.epsilon_hf, p_gg=anova.p_gg, anova_f=anova.statistic,
        anova_df=anova.df,
    )


def repeated_measures_test(
    data: ArrayLike | pd.DataFrame, *, alpha: float = 0.05, nan_policy: str = "raise"
) -> HypothesisTestResult:
    """Compare k ≥ 2 dependent samples: rm-ANOVA if Mauchly p > ``alpha``, else Friedman.

    Decision (stated in ``reason``):

    * Mauchly p > alpha → repeated-measures ANOVA (F, partial η²);
    * Mauchly p ≤ alpha → Friedman test (χ², Kendall's W);
    * k = 2 → rm-ANOVA, sphericity holds trivially (W = 1);
    * n − 1 < k − 1 → Mauchly undefined → Friedman, which does not assume sphericity;
    * k ≥ 3 without subject × condition variance → Friedman (module docstring).

    Both outcomes carry Mauchly's W and p, ε_GG, ε_HF and the Greenhouse-Geisser-corrected
    rm-ANOVA p (``p_gg``), so the report can show the parametric alternative too.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), n ≥ 2. DataFrame columns name the conditions.
    alpha : float
        Level of Mauchly's test (thesis: 0.05).
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops subjects with a missing value and lists them in ``excluded``.
    """
    return _omnibus(_table(data, "repeated_measures_test", nan_policy), alpha)


def _pairs(table: Table, alpha: float) -> tuple[PairwiseComparison, ...]:
    from statsmodels.stats.multitest import multipletests

    frame = _frame(table)
    tested: list[tuple[tuple[str, str], HypothesisTestResult | None, str]] = []
    for a, b in combinations(table.columns, 2):
        try:
            result = dataclasses.replace(paired_test(frame[a], frame[b], alpha=alpha),
                                         excluded=table.excluded)
            tested.append(((a, b), result, ""))
        except StatisticsInputError as error:
            tested.append(((a, b), None, f"{TEST_NOT_RUN}: {error}"))
    # the family is every pair; a pair not tested counts as p = 1 (module docstring)
    raw = [1.0 if result is None else result.p for _, result, _ in tested]
    reject, p_holm, _, _ = multipletests(raw, alpha=alpha, method="holm")
    return tuple(
        PairwiseComparison(result=result, p_holm=float(p) if result else float("nan"),
                           reject=bool(rej) and result is not None, conditions=pair, note=note)
        for (pair, result, note), p, rej in zip(tested, p_holm, reject, strict=True)
    )


def posthoc_pairwise(
    data: ArrayLike | pd.DataFrame, *, alpha: float = 0.05, nan_policy: str = "raise"
) -> tuple[PairwiseComparison, ...]:
    """Holm-corrected pairwise :func:`paired_test` of all condition pairs.

    Meant to follow a significant omnibus test (:func:`compare_conditions` does that).
    Subjects with a missing value are dropped from *all* pairs with ``nan_policy="omit"``
    so that every pair uses the omnibus sample.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), n ≥ 4 (Lilliefors), k ≥ 2.
    alpha : float
        Family-wise level of the Holm procedure and of each Lilliefors check.
    nan_policy : {"raise", "omit"}
        Listwise deletion with ``"omit"``.

    Returns
    -------
    tuple of PairwiseComparison
        In the order (1, 2), (1, 3), …, (k − 1, k) of the columns.
    """
    return _pairs(_table(data, "posthoc_pairwise", nan_policy), alpha)


def compare_conditions(
    data: ArrayLike | pd.DataFrame, *, alpha: float = 0.05, nan_policy: str = "raise"
) -> ConditionComparison:
    """Overall comparison of the conditions as in the thesis, with post-hoc pairs.

    Two conditions: :func:`paired_test`. Three or more: :func:`repeated_measures_test`,
    then, if its p < ``alpha``, Holm-corrected :func:`posthoc_pairwise` tests.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), n ≥ 4, k ≥ 2.
    alpha : float
        Level of the assumption checks, of the omnibus decision and of Holm's procedure.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops subjects with a missing value (from every test) and lists them.
    """
    table = _table(data, "compare_conditions", nan_policy)
    frame = _frame(table)
    if len(table.columns) == 2:
        a, b = table.columns
        omnibus = dataclasses.replace(
            paired_test(frame[a], frame[b], alpha=alpha), excluded=table.excluded
        )
        return ConditionComparison(
            omnibus=omnibus, posthoc=(),
            posthoc_reason="2 conditions: the paired test is the comparison, no post-hoc tests",
        )
    omnibus = _omnibus(table, alpha)
    if omnibus.p >= alpha:
        return ConditionComparison(
            omnibus=omnibus, posthoc=(),
            posthoc_reason=f"omnibus {format_p(omnibus.p)} ≥ {alpha:g}: no post-hoc tests",
        )
    pairs = _pairs(table, alpha)
    untested = [p for p in pairs if p.result is None]
    note = ""
    if untested:
        why = untested[0].note.removeprefix(f"{TEST_NOT_RUN}: ")
        note = f"; {len(untested)} of them not tested ({why}), counted as p = 1"
    return ConditionComparison(
        omnibus=omnibus, posthoc=pairs,
        posthoc_reason=(f"omnibus {format_p(omnibus.p)} < {alpha:g}: Holm-corrected paired "
                        f"tests of all {len(pairs)} pairs{note}"),
    )
