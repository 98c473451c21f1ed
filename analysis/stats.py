"""Statistics of cuelab studies: the stable ``analysis.stats`` API of DESIGN.md.

The thesis' analysis (ch. 6.6, 6.6.1, 7.5, 8.7) as functions of plain tables — rows = cases
(subjects, or time samples for reliability), columns = conditions (or repeated trials):

* reliability: :func:`cronbach_alpha`, :func:`mean_interitem_correlation`;
* two conditions: :func:`paired_test` — Lilliefors on the differences selects the paired
  t-test (p > 0.05) or the Wilcoxon signed-rank test;
* k conditions: :func:`mauchly`, :func:`repeated_measures_test` — rm-ANOVA if Mauchly
  p > 0.05, else Friedman; :func:`compare_conditions` adds the 2-vs-k split and
  Holm-corrected :func:`posthoc_pairwise` tests after a significant omnibus test;
* validity and descriptives: :func:`pearson`, :func:`zscore_differences`,
  :func:`validity_correlation`, :func:`describe` (eq. 6.4-6.6);
* correlations of time series: :func:`pearson_autocorrelated` with
  :func:`effective_sample_size` (Pyper & Peterman 1998) for the OMI–PMI table.

SciPy/statsmodels compute what they can (t-test, Wilcoxon ranks and exact p, Lilliefors,
Friedman, AnovaRM F, Holm, Pearson); written here are what they lack: Mauchly's test, the
Greenhouse-Geisser/Huynh-Feldt ε and corrected p, Cronbach's α, the MATLAB-style Wilcoxon z
and the effect sizes. Each is tested against a published worked example
(``tests/analysis/reference_values.py`` cites the sources).

Conventions (implementations differ; these are fixed):

* σ: :func:`describe` reports σ with divisor N (eq. 6.5) and σ* = σ/√N (eq. 6.6), as the
  thesis defines them, next to the N − 1 versions; :func:`zscore` uses σ of eq. 6.5.
  Test statistics use the usual unbiased estimates (N − 1): t, d_z, F, α (a ratio, so
  unaffected), Pearson r (unaffected).
* Lilliefors p: statsmodels ``pvalmethod="table"`` (simulated table, range [0.001, 0.99]);
  at least 4 pairs.
* Wilcoxon: z = (W⁺ − n(n+1)/4)/σ as MATLAB ``signrank`` ``zval`` (tie-corrected, no
  continuity correction, zeros dropped; positive when a > b); ``p`` is exact for ≤ 15
  non-zero differences (MATLAB's default), else the normal approximation; both are in the
  result.
* Mauchly: ``p`` first-order as MATLAB/SPSS (it makes the decision); ``p_second_order`` as
  R ``mauchly.test``; k = 2 is trivially spherical (W = 1); n − 1 < k − 1 raises
  :class:`~analysis.exceptions.SphericityUndefinedError` and
  :func:`repeated_measures_test` then uses Friedman and says so.
* Effect sizes: Cohen's d_z (t-test), matched-pairs rank-biserial r (Wilcoxon), partial η²
  (rm-ANOVA), Kendall's W (Friedman).
* Every test result is a frozen :class:`HypothesisTestResult` with the assumption checks
  that selected it (``normality_p``, ``sphericity_p``), a ``reason`` and ``to_row()`` for
  the tidy CSV tables; ``stat, p = result`` unpacks it.
* Missing values are never dropped silently: ``nan_policy="raise"`` (default) stops with the
  incomplete subjects, ``"omit"`` drops them and lists them in ``excluded``.
"""

from __future__ import annotations

from analysis._stats.correlation import (
    EFFECTIVE_N_MAX_LAG,
    describe,
    effective_sample_size,
    pearson,
    pearson_autocorrelated,
    validity_correlation,
    zscore,
    zscore_differences,
)
from analysis._stats.paired import (
    EXACT_WILCOXON_MAX_N,
    cohens_dz,
    lilliefors_p,
    paired_t_test,
    paired_test,
    rank_biserial_r,
    wilcoxon_signed_rank,
)
from analysis._stats.reliability import cronbach_alpha, mean_interitem_correlation
from analysis._stats.repeated import (
    compare_conditions,
    friedman,
    posthoc_pairwise,
    repeated_measures_test,
    rm_anova,
)
from analysis._stats.results import (
    ConditionComparison,
    CorrelationResult,
    Descriptives,
    HypothesisTestResult,
    PairwiseComparison,
    SphericityResult,
    format_p,
)
from analysis._stats.sphericity import mauchly

__all__ = [
    "EFFECTIVE_N_MAX_LAG",
    "EXACT_WILCOXON_MAX_N",
    "ConditionComparison",
    "CorrelationResult",
    "Descriptives",
    "HypothesisTestResult",
    "PairwiseComparison",
    "SphericityResult",
    "cohens_dz",
    "compare_conditions",
    "cronbach_alpha",
    "describe",
    "effective_sample_size",
    "format_p",
    "friedman",
    "lilliefors_p",
    "mauchly",
    "mean_interitem_correlation",
    "paired_t_test",
    "paired_test",
    "pearson",
    "pearson_autocorrelated",
    "posthoc_pairwise",
    "rank_biserial_r",
    "repeated_measures_test",
    "rm_anova",
    "validity_correlation",
    "wilcoxon_signed_rank",
    "zscore",
    "zscore_differences",
]
