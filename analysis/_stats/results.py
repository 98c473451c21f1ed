"""Result records of :mod:`analysis.stats`: frozen, flat, unpackable, one CSV row each.

Every hypothesis-test result carries the assumption checks that selected it (Lilliefors
normality p, Mauchly sphericity p) and a short ``reason`` so that the report can show why
each test was used. ``to_row()`` gives the flat dict written to ``overall_tests.csv`` /
``section_tests.csv`` (DESIGN.md: measure, conditions, test, statistic, df, p, effect size,
assumption checks). Iterating a test result yields ``(statistic, p)`` like SciPy results, so
``stat, p = paired_test(a, b)`` works.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

__all__ = [
    "ConditionComparison",
    "CorrelationResult",
    "Descriptives",
    "HypothesisTestResult",
    "PairwiseComparison",
    "SphericityResult",
    "apa_p",
    "format_p",
]

TEST_PAIRED_T = "paired t-test"
TEST_WILCOXON = "Wilcoxon signed-rank test"
TEST_RM_ANOVA = "repeated-measures ANOVA"
TEST_FRIEDMAN = "Friedman test"
TEST_NOT_RUN = "not run"
ROW_KEYS = ("measure", "conditions", "test", "statistic_name", "statistic", "df", "df1", "df2",
            "p", "p_method", "effect_size_name", "effect_size", "n", "normality_p",
            "sphericity_w", "sphericity_p", "epsilon_gg", "epsilon_hf", "p_gg", "p_exact",
            "p_normal", "effect_size_ci_low", "effect_size_ci_high", "anova_F", "anova_df1",
            "anova_df2", "result", "excluded", "reason")
"""Keys of :meth:`HypothesisTestResult.to_row`, in order."""


def format_p(p: float) -> str:
    """Format a p-value for reasons and reports: ``"p = 0.032"`` or ``"p < 0.001"``."""
    if math.isnan(p):
        return "p = n/a"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def apa_p(p: float) -> str:
    """Format a p-value in APA style: ``p = .032``, ``p < .001``, ``p = 1``."""
    if math.isnan(p):
        return "p = n/a"
    if p < 0.001:
        return "p < .001"
    return "p = 1" if p >= 0.9995 else f"p = {p:.3f}".replace("0.", ".", 1)


def _number(value: float) -> str:
    return f"{value:.2f}" if abs(value) < 1000 else f"{value:.4g}"


def _format_df(df: float | tuple[float, float] | None) -> str:
    if df is None:
        return ""
    parts = df if isinstance(df, tuple) else (df,)
    return ", ".join(f"{d:.6g}" for d in parts)


@dataclass(frozen=True)
class SphericityResult:
    """Mauchly's test of sphericity with the Greenhouse-Geisser and Huynh-Feldt ε.

    ``p`` is the first-order χ² approximation that MATLAB (``mauchly``) and SPSS report;
    ``p_second_order`` adds Anderson's second-order term as R's ``mauchly.test`` does.
    """

    W: float
    """Mauchly's W in (0, 1]; 1 for a spherical sample covariance."""
    chi2: float
    """χ² statistic ``−(n − 1) ρ ln W`` with the correction factor ρ."""
    df: int
    """Degrees of freedom ``k(k − 1)/2 − 1``."""
    p: float
    """First-order p-value (MATLAB/SPSS)."""
    p_second_order: float
    """p-value with Anderson's second-order term, as R ``stats::mauchly.test``."""
    epsilon_gg: float
    """Greenhouse-Geisser ε in [1/(k − 1), 1]."""
    epsilon_hf: float
    """Huynh-Feldt ε, capped at 1 (as SPSS and ez report it)."""
    epsilon_lb: float
    """Lower-bound ε = 1/(k − 1)."""
    n: int
    """Subjects."""
    k: int
    """Conditions."""
    trivial: bool
    """True for k = 2: one contrast, sphericity holds by construction (W = 1, p = 1)."""
    note: str
    """One sentence saying what the numbers mean (e.g. why the test is trivial)."""


@dataclass(frozen=True)
class HypothesisTestResult:
    """Outcome of a paired or repeated-measures test, with the checks that selected it."""

    test: str
    """``"paired t-test"``, ``"Wilcoxon signed-rank test"``, ``"repeated-measures ANOVA"``
    or ``"Friedman test"``."""
    statistic_name: str
    """``"t"``, ``"z"``, ``"F"`` or ``"chi2"``."""
    statistic: float
    """Value of the test statistic."""
    df: float | tuple[float, float] | None
    """n − 1 for t, (k − 1, (n − 1)(k − 1)) for F, k − 1 for χ², None for z."""
    p: float
    """Two-sided p-value of the reported method (see ``p_method``)."""
    p_method: str
    """How ``p`` was obtained, e.g. ``"exact"`` or ``"normal approximation"``."""
    effect_size_name: str
    """``"Cohen's d_z"``, ``"matched-pairs rank-biserial r"``, ``"partial eta^2"`` or
    ``"Kendall's W"``."""
    effect_size: float
    """Value of the effect size."""
    n: int
    """Subjects (pairs) analysed."""
    conditions: tuple[str, ...]
    """Compared conditions, in column order."""
    reason: str
    """Why this test was chosen, with the assumption check that decided it."""
    normality_p: float | None = None
    """Lilliefors p of the paired differences (paired tests)."""
    sphericity_w: float | None = None
    """Mauchly's W (repeated-measures tests; None when undefined)."""
    sphericity_p: float | None = None
    """Mauchly's first-order p (repeated-measures tests; None when undefined)."""
    epsilon_gg: float | None = None
    """Greenhouse-Geisser ε of the data (repeated-measures tests)."""
    epsilon_hf: float | None = None
    """Huynh-Feldt ε, capped at 1 (None when its formula is undefined for tiny n)."""
    p_gg: float | None = None
    """Greenhouse-Geisser-corrected p of the rm-ANOVA F (reported also when Friedman was
    chosen, as the parametric alternative)."""
    p_exact: float | None = None
    """Exact Wilcoxon p (n ≤ 15 non-zero differences), None otherwise."""
    p_normal: float | None = None
    """Normal-approximation Wilcoxon p (always computed for the Wilcoxon test)."""
    signed_rank: float | None = None
    """Wilcoxon W⁺: sum of the ranks of the positive differences a − b."""
    n_nonzero: int | None = None
    """Wilcoxon: pairs with a non-zero difference (zeros are dropped)."""
    excluded: tuple[str, ...] = ()
    """Subjects dropped for missing values (``nan_policy="omit"``)."""
    effect_size_ci: tuple[float, float] | None = None
    """Two-sided 95 % interval of the effect size (:mod:`analysis._stats.effect_sizes`)."""
    anova_f: float | None = None
    """The rm-ANOVA F when the Friedman test was chosen (reported with ``p_gg``)."""
    anova_df: tuple[float, float] | None = None
    """Its uncorrected degrees of freedom (k − 1, (n − 1)(k − 1))."""

    def __iter__(self) -> Iterator[float]:
        """Unpack as ``statistic, p``."""
        return iter((self.statistic, self.p))

    def sentence(self) -> str:
        """Return the result in APA style with the effect size and its interval.

        E.g. ``t(10) = 3.21, p = .009, d_z = 0.97, 95 % CI [0.25, 1.66]``; a Friedman
        result chosen for failed sphericity adds the Greenhouse-Geisser-corrected rm-ANOVA.
        """
        symbol = {"t": "t", "z": "z", "F": "F", "chi2": "χ²"}[self.statistic_name]
        df = "" if self.df is None else f"({_format_df(self.df)})"
        if self.n_nonzero == 0:
            return f"no difference: all {self.n} differences are zero (z = 0, p = 1)"
        effect = {"Cohen's d_z": "d_z", "matched-pairs rank-biserial r": "r_rb",
                  "partial eta^2": "η²_p", "Kendall's W": "W"}.get(self.effect_size_name,
                                                                   self.effect_size_name)
        text = (f"{symbol}{df} = {_number(self.statistic)}, {apa_p(self.p)}"
                + (f" ({self.p_method})" if self.statistic_name == "z" else "")
                + f", {effect} = {_number(self.effect_size)}")
        if self.effect_size_ci is not None:
            low, high = self.effect_size_ci
            text += f", 95 % CI [{_number(low)}, {_number(high)}]"
        text += f", n = {self.n}"
        if (self.anova_f is not None and self.p_gg is not None and self.epsilon_gg is not None
                and self.anova_df is not None):
            d1, d2 = (self.epsilon_gg * d for d in self.anova_df)
            text += (f"; Greenhouse-Geisser rm-ANOVA F({d1:.3g}, {d2:.3g}) = "
                     f"{_number(self.anova_f)}, {apa_p(self.p_gg)} (ε = {self.epsilon_gg:.2f})")
        return text

    def to_row(self, measure: str | None = None) -> dict[str, object]:
        """Flat dict for the tidy test tables (one row per result).

        Parameters
        ----------
        measure : str, optional
            What was tested, e.g. ``"PR"`` or ``"CR section 3"``.
        """
        df1, df2 = (self.df if isinstance(self.df, tuple) else (self.df, None))
        return {
            "measure": measure,
            "conditions": " vs ".join(self.conditions),
            "test": self.test,
            "statistic_name": self.statistic_name,
            "statistic": self.statistic,
            "df": _format_df(self.df),
            "df1": df1,
            "df2": df2,
            "p": self.p,
            "p_method": self.p_method,
            "effect_size_name": self.effect_size_name,
            "effect_size": self.effect_size,
            "n": self.n,
            "normality_p": self.normality_p,
            "sphericity_w": self.sphericity_w,
            "sphericity_p": self.sphericity_p,
            "epsilon_gg": self.epsilon_gg,
            "epsilon_hf": self.epsilon_hf,
            "p_gg": self.p_gg,
            "p_exact": self.p_exact,
            "p_normal": self.p_normal,
            "effect_size_ci_low": None if self.effect_size_ci is None else self.effect_size_ci[0],
            "effect_size_ci_high": None if self.effect_size_ci is None else self.effect_size_ci[1],
            "anova_F": self.anova_f,
            "anova_df1": None if self.anova_df is None else self.anova_df[0],
            "anova_df2": None if self.anova_df is None else self.anova_df[1],
            "result": self.sentence(),
            "excluded": "; ".join(self.excluded),
            "reason": self.reason,
        }


@dataclass(frozen=True)
class PairwiseComparison:
    """One Holm-corrected pairwise post-hoc test, or a pair that could not be tested.

    A pair whose paired test cannot be computed (e.g. fewer than 4 subjects for the
    Lilliefors check) has ``result`` None, ``p_holm`` NaN, ``reject`` False and the reason
    in ``note``; the omnibus result beside it stands.
    """

    result: HypothesisTestResult | None
    """The paired test of the two conditions (selected by Lilliefors as in ``paired_test``),
    None when it could not be computed."""
    p_holm: float
    """Holm-adjusted p over all pairs of the family (NaN for a pair not tested)."""
    reject: bool
    """True if ``p_holm`` < alpha."""
    conditions: tuple[str, ...] = ()
    """The two conditions (taken from ``result`` when not given)."""
    note: str = ""
    """Why the pair was not tested (empty when it was)."""

    def __post_init__(self) -> None:
        if not self.conditions and self.result is not None:
            object.__setattr__(self, "conditions", self.result.conditions)

    def to_row(self, measure: str | None = None) -> dict[str, object]:
        """Flat dict: the paired test's row plus ``p_holm`` and ``reject``.

        A pair not tested gives test "not run" with the reason.
        """
        if self.result is None:
            row: dict[str, object] = dict.fromkeys(ROW_KEYS)
            row.update(measure=measure, conditions=" vs ".join(self.conditions),
                       test=TEST_NOT_RUN, excluded="", reason=self.note)
        else:
            row = self.result.to_row(measure)
        return {**row, "p_holm": self.p_holm, "reject": self.reject}


@dataclass(frozen=True)
class ConditionComparison:
    """Omnibus test of all conditions plus post-hoc pairs when it was significant."""

    omnibus: HypothesisTestResult
    """Paired test for 2 conditions, repeated-measures test for 3 or more."""
    posthoc: tuple[PairwiseComparison, ...]
    """Holm-corrected pairwise tests; empty when not run."""
    posthoc_reason: str
    """Why post-hoc tests were or were not run."""


@dataclass(frozen=True)
class CorrelationResult:
    """Pearson correlation with its two-sided p and 95 % confidence interval."""

    r: float
    """Pearson's r."""
    p: float
    """Two-sided p of H0: ρ = 0 (t distribution with n − 2 df)."""
    n: int
    """Pairs."""
    ci_low: float
    """Lower end of the 95 % confidence interval (Fisher z)."""
    ci_high: float
    """Upper end of the 95 % confidence interval (Fisher z)."""
    n_effective: float | None = None
    """Effective sample size of autocorrelated series (None: the n pairs are independent)."""
    p_independent: float | None = None
    """p as if the pairs were independent (given with ``n_effective``, for comparison)."""
    p_method: str = "t distribution, n − 2 df (independent pairs)"
    """How ``p`` and the interval were obtained."""

    @property
    def df(self) -> float:
        """Degrees of freedom of the t test of r: n − 2, or n_eff − 2."""
        return (self.n if self.n_effective is None else self.n_effective) - 2

    def __iter__(self) -> Iterator[float]:
        """Unpack as ``r, p``."""
        return iter((self.r, self.p))


@dataclass(frozen=True)
class Descriptives:
    """Mean, standard deviation and standard error of a sample (thesis eq. 6.4-6.6).

    ``sd`` and ``se`` follow the thesis: σ with divisor N (eq. 6.5) and σ* = σ/√N (eq. 6.6).
    The unbiased sample versions (divisor N − 1) are given next to them because most other
    software reports those.
    """

    n: int
    """Sample size N."""
    mean: float
    """μ (eq. 6.4)."""
    sd: float
    """σ with divisor N (eq. 6.5)."""
    se: float
    """σ* = σ / √N (eq. 6.6)."""
    sd_sample: float
    """Sample standard deviation with divisor N − 1 (NaN for N = 1)."""
    se_sample: float
    """``sd_sample / √N`` (NaN for N = 1)."""
