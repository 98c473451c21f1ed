"""Tests of analysis.stats against published worked examples (see reference_values.py)."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis import stats
from analysis._stats.sphericity import mauchly_from_residuals
from analysis.exceptions import AnalysisError, SphericityUndefinedError, StatisticsInputError
from tests.analysis import reference_values as ref

pytestmark = pytest.mark.stored_data  # also run with numpy's SIMD dispatch limited

# ---------------------------------------------------------------- reliability


def test_cronbach_alpha_real_statistics_questionnaire():
    alpha = stats.cronbach_alpha(ref.REAL_STATISTICS_QUESTIONNAIRE)
    assert round(alpha, 4) == ref.REAL_STATISTICS_ALPHA


@pytest.mark.parametrize("columns", list(ref.MTCARS_ALPHA))
def test_cronbach_alpha_mtcars_matches_r(columns):
    frame = pd.DataFrame(ref.MTCARS)[list(columns)]
    assert stats.cronbach_alpha(frame) == pytest.approx(ref.MTCARS_ALPHA[columns], abs=5e-8)


def test_cronbach_alpha_is_invariant_to_item_order_and_equals_array_input():
    frame = pd.DataFrame(ref.MTCARS)[["mpg", "cyl", "disp", "hp"]]
    shuffled = frame[["hp", "mpg", "disp", "cyl"]]
    assert stats.cronbach_alpha(shuffled) == pytest.approx(stats.cronbach_alpha(frame.values))


def test_cronbach_alpha_of_parallel_items_is_one_and_of_independent_items_near_zero():
    rng = np.random.default_rng(3)
    signal = rng.normal(size=(500, 1))
    assert stats.cronbach_alpha(np.hstack([signal, signal, signal])) == pytest.approx(1.0)
    assert abs(stats.cronbach_alpha(rng.normal(size=(5000, 4)))) < 0.05


def test_mean_interitem_correlation_iris_matches_r_performance():
    iris, _ = ref.fisher_iris()
    r = stats.mean_interitem_correlation(iris)
    assert r == pytest.approx(ref.IRIS_MEAN_INTERITEM_R, abs=5e-8)


def test_reliability_missing_values_raise_or_are_dropped_listwise():
    items = ref.REAL_STATISTICS_QUESTIONNAIRE.copy()
    items[2, 4] = np.nan
    with pytest.raises(StatisticsInputError, match=r"cronbach_alpha: missing values .*sample 2"):
        stats.cronbach_alpha(items)
    complete = np.delete(ref.REAL_STATISTICS_QUESTIONNAIRE, 2, axis=0)
    assert stats.cronbach_alpha(items, nan_policy="omit") == pytest.approx(
        stats.cronbach_alpha(complete), rel=1e-14)


def test_reliability_bad_input_messages():
    with pytest.raises(StatisticsInputError, match="needs at least 2 items, found 1"):
        stats.cronbach_alpha(np.ones((5, 1)))
    with pytest.raises(StatisticsInputError, match=r"2-D table .* shape \(5,\)"):
        stats.cronbach_alpha(np.ones(5))
    with pytest.raises(StatisticsInputError, match="constant over all cases"):
        stats.cronbach_alpha(np.array([[1.0, 2.0], [2.0, 1.0], [0.0, 3.0]]))
    with pytest.raises(StatisticsInputError, match="B constant"):
        stats.mean_interitem_correlation(pd.DataFrame({"A": [1.0, 2, 3], "B": [1.0, 1, 1]}))


# ---------------------------------------------------------------- Mauchly / epsilon


def test_mauchly_matlab_fisheriris_example():
    iris, species = ref.fisher_iris()
    residuals = iris.copy()
    for name in np.unique(species):
        residuals[species == name] -= residuals[species == name].mean(axis=0)
    res = mauchly_from_residuals(residuals, dof=iris.shape[0] - 3)
    expected = ref.MATLAB_MAUCHLY_IRIS
    assert round(res.W, 5) == expected["W"]
    assert round(res.chi2, 3) == expected["chi2"]
    assert res.df == expected["df"]
    assert res.p == pytest.approx(expected["p"], rel=5e-5)


def test_mauchly_r_reacttime_example_second_order_p():
    res = stats.mauchly(ref.R_REACTTIME)
    assert round(res.W, 6) == ref.R_REACTTIME_MAUCHLY["W"]
    assert round(res.p_second_order, 5) == ref.R_REACTTIME_MAUCHLY["p_second_order"]
    # first-order p (MATLAB/SPSS) is the plain chi-square tail of the printed statistic
    assert res.p == pytest.approx(sps.chi2.sf(res.chi2, 14))
    assert res.p < res.p_second_order


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ((ref.RM_ANOVA2_PRE + ref.RM_ANOVA2_POST) / 2, ref.RM_ANOVA2_METRIC),
        (ref.RM_ANOVA2_POST - ref.RM_ANOVA2_PRE, ref.RM_ANOVA2_INTERACTION),
    ],
    ids=["metric", "time_x_metric"],
)
def test_mauchly_and_epsilon_match_ezanova_and_jamovi(data, expected):
    res = stats.mauchly(data)
    assert round(res.W, 5) == expected["W"]
    assert res.p == pytest.approx(expected["p_sphericity"], abs=5e-8)
    assert res.epsilon_gg == pytest.approx(expected["epsilon_gg"], abs=5e-8)
    assert res.epsilon_hf == pytest.approx(expected["epsilon_hf"], abs=5e-7)
    assert res.p_second_order == pytest.approx(res.p)  # the term vanishes for k = 3
    if "chi2" in expected:
        assert round(res.chi2, 3) == expected["chi2"]


def test_mauchly_four_levels_matches_ez_epsilon_and_pingouin_p():
    res = stats.mauchly(ref.pingouin_four_level_data())
    expected = ref.PINGOUIN_FOUR_LEVEL
    assert res.epsilon_gg == pytest.approx(expected["epsilon_gg"], abs=5e-8)
    assert res.epsilon_hf == expected["epsilon_hf"]
    assert round(res.W, 3) == expected["W"]
    assert round(res.p, 4) == expected["p"]
    assert res.epsilon_lb == pytest.approx(1 / 3)


def test_mauchly_is_invariant_to_condition_order_and_scale():
    data = ref.R_REACTTIME
    a = stats.mauchly(data)
    b = stats.mauchly(3.0 * data[:, ::-1] + 7.0)
    assert (a.W, a.p, a.epsilon_gg) == pytest.approx((b.W, b.p, b.epsilon_gg))


def test_mauchly_two_conditions_is_trivial_and_documented():
    res = stats.mauchly(ref.STATSMODELS_TWO_LEVEL)
    assert res.trivial
    assert (res.W, res.chi2, res.df, res.p, res.epsilon_gg) == (1.0, 0.0, 0, 1.0, 1.0)
    assert "trivially" in res.note


def test_mauchly_undefined_with_fewer_subjects_than_conditions():
    data = np.random.default_rng(4).normal(size=(3, 5))
    with pytest.raises(SphericityUndefinedError, match=r"3 subjects for 5 conditions.*n − 1 ≥"):
        stats.mauchly(data)
    assert issubclass(SphericityUndefinedError, AnalysisError)
    assert issubclass(SphericityUndefinedError, ValueError)


def test_mauchly_without_interaction_variance_is_an_error():
    offsets = np.arange(6.0)[:, None]
    with pytest.raises(StatisticsInputError, match="no subject × condition variance"):
        stats.mauchly(offsets + np.array([1.0, 2.0, 4.0]))


# ---------------------------------------------------------------- rm-ANOVA / Friedman


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ((ref.RM_ANOVA2_PRE + ref.RM_ANOVA2_POST) / 2, ref.RM_ANOVA2_METRIC),
        (ref.RM_ANOVA2_POST - ref.RM_ANOVA2_PRE, ref.RM_ANOVA2_INTERACTION),
    ],
    ids=["metric", "time_x_metric"],
)
def test_rm_anova_matches_jamovi(data, expected):
    res = stats.rm_anova(data)
    assert round(res.statistic, 5) == expected["F"]
    assert res.df == expected["df"]
    assert round(res.effect_size, 5) == expected["partial_eta2"]
    assert res.epsilon_gg == pytest.approx(expected["epsilon_gg"], abs=5e-8)
    # Greenhouse-Geisser p: F with both df scaled by the published epsilon
    df1, df2 = expected["df"]
    eps = expected["epsilon_gg"]
    assert res.p_gg == pytest.approx(sps.f.sf(expected["F"], eps * df1, eps * df2), rel=1e-4)
    assert res.p_gg > res.p


def test_rm_anova_two_levels_matches_statsmodels_ezanova_and_equals_t_squared():
    res = stats.rm_anova(ref.STATSMODELS_TWO_LEVEL)
    expected = ref.STATSMODELS_TWO_LEVEL_ANOVA
    assert res.statistic == pytest.approx(expected["F"], rel=1e-5)
    assert res.df == expected["df"]
    assert res.p == pytest.approx(expected["p"], rel=1e-5)
    t = stats.paired_t_test(ref.STATSMODELS_TWO_LEVEL[:, 0], ref.STATSMODELS_TWO_LEVEL[:, 1])
    assert res.statistic == pytest.approx(t.statistic**2)
    assert res.p_gg == pytest.approx(res.p)


def test_friedman_wine_matches_r_and_kendall_w():
    res = stats.friedman(ref.WINE)
    expected = ref.WINE_FRIEDMAN
    assert res.statistic == pytest.approx(expected["chi2"])
    assert res.df == expected["df"]
    assert res.p == pytest.approx(expected["p"], abs=5e-8)
    assert res.effect_size == pytest.approx(expected["kendall_w"], abs=5e-9)
    assert res.effect_size_name == "Kendall's W"


def test_friedman_nag_example_differs_only_by_the_tie_correction():
    res = stats.friedman(ref.NAG_G08AEF)
    n, k = ref.NAG_G08AEF.shape
    ties = 2**3 - 2  # one block with two tied ranks (2.5, 2.5)
    uncorrected = res.statistic * (1 - ties / (n * (k**3 - k)))
    assert round(uncorrected, 3) == ref.NAG_G08AEF_UNCORRECTED_CHI2


def test_friedman_needs_three_conditions():
    with pytest.raises(StatisticsInputError, match="at least 3 conditions, found 2"):
        stats.friedman(ref.STATSMODELS_TWO_LEVEL)


# ---------------------------------------------------------------- repeated_measures_test


def test_repeated_measures_test_spherical_data_gives_anova():
    data = np.random.default_rng(11).normal(size=(30, 3)) + np.array([0.0, 0.3, 0.6])
    res = stats.repeated_measures_test(data)
    assert res.sphericity_p > 0.05
    assert res.test == "repeated-measures ANOVA"
    assert res.statistic_name == "F"
    assert "sphericity not rejected" in res.reason
    assert res.reason.startswith(f"Mauchly W = {res.sphericity_w:.3f}")
    anova = stats.rm_anova(data)
    assert (res.statistic, res.p, res.p_gg) == (anova.statistic, anova.p, anova.p_gg)


def test_repeated_measures_test_non_spherical_data_gives_friedman():
    rng = np.random.default_rng(12)
    base = rng.normal(size=(30, 1))
    # the third condition's difference to the others has 25x the variance
    data = np.hstack([base, base + 0.2 * rng.normal(size=(30, 1)),
                      base + 5.0 * rng.normal(size=(30, 1))])
    res = stats.repeated_measures_test(data)
    assert res.sphericity_p < 0.05
    assert res.test == "Friedman test"
    assert res.statistic == pytest.approx(sps.friedmanchisquare(*data.T).statistic)
    assert "sphericity rejected" in res.reason
    # the parametric alternative is carried along
    assert res.p_gg == pytest.approx(stats.rm_anova(data).p_gg)
    assert 0.5 <= res.epsilon_gg < 1.0


def test_repeated_measures_test_two_conditions_states_trivial_sphericity():
    res = stats.repeated_measures_test(ref.STATSMODELS_TWO_LEVEL)
    assert res.test == "repeated-measures ANOVA"
    assert res.sphericity_w == 1.0 and res.sphericity_p == 1.0
    assert "k = 2 conditions" in res.reason and "trivially" in res.reason


def test_repeated_measures_test_undefined_sphericity_uses_friedman_and_says_why():
    data = np.random.default_rng(13).normal(size=(3, 5))
    res = stats.repeated_measures_test(data)
    assert res.test == "Friedman test"
    assert res.sphericity_p is None and res.sphericity_w is None
    assert "undefined" in res.reason and "n − 1 < k − 1" in res.reason


def test_repeated_measures_test_alpha_is_the_decision_threshold():
    data = (ref.RM_ANOVA2_POST - ref.RM_ANOVA2_PRE)  # Mauchly p = 0.152
    assert stats.repeated_measures_test(data).test == "repeated-measures ANOVA"
    assert stats.repeated_measures_test(data, alpha=0.2).test == "Friedman test"


# ---------------------------------------------------------------- paired tests


def test_paired_t_test_matches_r_and_dz_is_t_over_root_n():
    res = stats.paired_t_test(ref.R_PAIRED_A, ref.R_PAIRED_B)
    assert round(res.statistic, 5) == ref.R_PAIRED_T["t"]
    assert res.df == ref.R_PAIRED_T["df"]
    assert round(res.p, 5) == ref.R_PAIRED_T["p"]
    assert res.effect_size == pytest.approx(res.statistic / math.sqrt(6))
    assert stats.cohens_dz(ref.R_PAIRED_A, ref.R_PAIRED_B) == res.effect_size


def test_wilcoxon_hollander_wolfe_matches_r_exact_and_normal_p():
    res = stats.wilcoxon_signed_rank(ref.HW_DEPRESSION_X, ref.HW_DEPRESSION_Y)
    expected = ref.HW_DEPRESSION_WILCOXON
    assert res.signed_rank == expected["V"]
    assert res.p_method == "exact"
    assert round(res.p, 5) == expected["p_exact"]
    # MATLAB z = (W+ - n(n+1)/4)/sigma: |z| is the normal quantile of R's one-sided p
    assert res.statistic == pytest.approx(sps.norm.isf(expected["p_normal_one_sided"]), abs=3e-4)
    assert round(res.p_normal / 2, 5) == expected["p_normal_one_sided"]
    assert res.statistic > 0  # x tends to exceed y


def test_wilcoxon_with_ties_and_zero_matches_jasp():
    res = stats.wilcoxon_signed_rank(ref.PINGOUIN_X2, ref.PINGOUIN_Y2)
    expected = ref.PINGOUIN_WILCOXON
    w_minus = res.n_nonzero * (res.n_nonzero + 1) / 2 - res.signed_rank
    assert min(res.signed_rank, w_minus) == expected["W_min"]
    assert res.n_nonzero == 11 and res.n == 12  # the zero difference is dropped
    assert round(res.effect_size, 3) == expected["rank_biserial"]
    assert stats.rank_biserial_r(ref.PINGOUIN_X2, ref.PINGOUIN_Y2) == res.effect_size
    # tie-corrected z equals SciPy's (independent implementation), sign as MATLAB's
    d = np.subtract(ref.PINGOUIN_X2, ref.PINGOUIN_Y2)
    scipy_z = sps.wilcoxon(d, method="asymptotic", correction=False).zstatistic
    assert res.statistic == pytest.approx(scipy_z)  # negative: W+ < n(n+1)/4
    assert res.p_method == "exact (tied ranks)"
    permutation = sps.wilcoxon(d[d != 0], method=sps.PermutationMethod(n_resamples=np.inf))
    assert res.p == pytest.approx(permutation.pvalue)


def test_wilcoxon_z_sign_follows_the_direction_and_p_is_symmetric():
    a, b = ref.HW_DEPRESSION_X, ref.HW_DEPRESSION_Y
    forward, backward = stats.wilcoxon_signed_rank(a, b), stats.wilcoxon_signed_rank(b, a)
    assert backward.statistic == pytest.approx(-forward.statistic)
    assert backward.p == forward.p
    assert backward.effect_size == pytest.approx(-forward.effect_size)


def test_wilcoxon_decimal_ties_are_ties():
    # 3.2 - 2.9 and 1.2 - 0.9 differ in float64 but are equal on paper
    a = [3.2, 1.2, 5.5, 7.1, 2.0, 4.4, 6.3, 3.3]
    b = [2.9, 0.9, 4.1, 5.0, 2.9, 2.2, 3.0, 3.0]
    decimal = stats.wilcoxon_signed_rank(a, b)
    integer = stats.wilcoxon_signed_rank(np.multiply(a, 10).round(), np.multiply(b, 10).round())
    assert (decimal.signed_rank, decimal.statistic, decimal.p) == pytest.approx(
        (integer.signed_rank, integer.statistic, integer.p))


def test_wilcoxon_switches_from_exact_to_normal_p_above_15_pairs():
    rng = np.random.default_rng(5)
    for n, method in ((15, "exact"), (16, "normal approximation")):
        a = rng.normal(size=n)
        res = stats.wilcoxon_signed_rank(a + 0.5, a + rng.normal(size=n))
        assert res.p_method == method
        assert res.p == (res.p_exact if n <= 15 else res.p_normal)
        assert (res.p_exact is None) == (n > 15)


def test_lilliefors_p_is_statsmodels_table_method():
    from statsmodels.stats.diagnostic import lilliefors

    x = np.random.default_rng(6).normal(size=25)
    assert stats.lilliefors_p(x) == lilliefors(x, dist="norm", pvalmethod="table")[1]
    skewed = np.random.default_rng(6).exponential(size=60) ** 2
    assert stats.lilliefors_p(skewed) == pytest.approx(0.001)  # lower bound of the table


def test_paired_test_normal_differences_select_t_test():
    rng = np.random.default_rng(7)
    a = rng.normal(size=30)
    b = a - 0.5 + rng.normal(scale=0.5, size=30)
    res = stats.paired_test(pd.Series(a, name="BM"), pd.Series(b, name="OPT"))
    assert res.normality_p > 0.05
    assert res.test == "paired t-test" and res.statistic_name == "t" and res.df == 29
    assert res.effect_size_name == "Cohen's d_z"
    assert res.conditions == ("BM", "OPT")
    assert res.reason.startswith(f"Lilliefors p = {res.normality_p:.3f} > 0.05")


def test_paired_test_heavy_tailed_differences_select_wilcoxon():
    rng = np.random.default_rng(8)
    a = rng.normal(size=40)
    b = a - rng.standard_t(df=1, size=40)  # Cauchy differences
    res = stats.paired_test(a, b)
    assert res.normality_p <= 0.05
    assert res.test == "Wilcoxon signed-rank test" and res.statistic_name == "z"
    assert res.df is None and res.p_method == "normal approximation"
    assert res.effect_size_name == "matched-pairs rank-biserial r"
    assert "not normal" in res.reason


def test_paired_test_constant_differences_go_to_wilcoxon_with_reason():
    a = np.arange(8.0)
    res = stats.paired_test(a + 1.0, a)
    assert res.test == "Wilcoxon signed-rank test"
    assert res.p == pytest.approx(2 / 2**8) and res.effect_size == 1.0
    assert "normality undefined" in res.reason


def test_paired_test_input_errors():
    with pytest.raises(StatisticsInputError, match="at least 4 pairs, found 3"):
        stats.paired_test([1, 2, 3], [2, 3, 5])
    with pytest.raises(StatisticsInputError, match="same length"):
        stats.paired_test([1, 2, 3, 4], [1, 2, 3])
    with pytest.raises(StatisticsInputError, match=r"missing values \(NaN\) in pairs pair 1"):
        stats.paired_test([1, np.nan, 3, 4, 5], [2, 3, 5, 4, 7])


def test_paired_test_omit_lists_the_excluded_subjects():
    a = pd.Series([1.0, np.nan, 3, 4, 5, 7], index=[f"P{i}" for i in range(6)], name="A")
    b = pd.Series([2.0, 3, 5, 4, 7, 6], name="B")
    res = stats.paired_test(a, b, nan_policy="omit")
    assert res.excluded == ("P1",) and res.n == 5
    assert "1 incomplete pairs excluded" in res.reason
    assert res.to_row()["excluded"] == "P1"


# ---------------------------------------------------------------- post-hoc / comparison


def _holm(p):
    order = np.argsort(p)
    m = len(p)
    adjusted = np.maximum.accumulate([(m - i) * p[j] for i, j in enumerate(order)])
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def test_posthoc_pairwise_is_holm_over_paired_tests():
    rng = np.random.default_rng(9)
    shifts = np.array([0.0, 0.4, 0.8, 1.6])
    data = pd.DataFrame(rng.normal(size=(20, 4)) + shifts, columns=list("ABCD"))
    pairs = stats.posthoc_pairwise(data)
    assert [p.result.conditions for p in pairs] == [
        ("A", "B"), ("A", "C"), ("A", "D"), ("B", "C"), ("B", "D"), ("C", "D")]
    raw = np.array([p.result.p for p in pairs])
    np.testing.assert_allclose([p.p_holm for p in pairs], _holm(raw))
    for pair in pairs:
        assert pair.result == stats.paired_test(data[pair.result.conditions[0]],
                                                data[pair.result.conditions[1]])
        assert pair.reject == (pair.p_holm < 0.05)


def test_compare_conditions_runs_posthoc_only_after_a_significant_omnibus():
    rng = np.random.default_rng(10)
    noise = rng.normal(size=(24, 3))
    significant = stats.compare_conditions(noise + np.array([0.0, 1.0, 2.0]))
    assert significant.omnibus.p < 0.05 and len(significant.posthoc) == 3
    assert "Holm-corrected" in significant.posthoc_reason
    null = stats.compare_conditions(noise)
    assert null.omnibus.p >= 0.05 and null.posthoc == ()
    assert "no post-hoc" in null.posthoc_reason


def test_compare_conditions_two_conditions_is_the_paired_test():
    frame = pd.DataFrame({"FILT": ref.HW_DEPRESSION_X, "HYB": ref.HW_DEPRESSION_Y})
    comparison = stats.compare_conditions(frame)
    assert comparison.omnibus == stats.paired_test(frame["FILT"], frame["HYB"])
    assert comparison.posthoc == ()


def test_compare_conditions_omit_drops_subjects_from_every_test():
    data = pd.DataFrame(np.random.default_rng(14).normal(size=(12, 3)) + np.array([0, 1, 2]),
                        columns=["BM", "MPC", "OFF"], index=[f"P{i}" for i in range(12)])
    data.loc["P3", "MPC"] = np.nan
    comparison = stats.compare_conditions(data, nan_policy="omit")
    assert comparison.omnibus.excluded == ("P3",) and comparison.omnibus.n == 11
    assert all(pair.result.excluded == ("P3",) and pair.result.n == 11
               for pair in comparison.posthoc)
    with pytest.raises(StatisticsInputError, match="subjects P3"):
        stats.compare_conditions(data)


# ---------------------------------------------------------------- results


def test_results_unpack_and_flatten_to_rows():
    res = stats.repeated_measures_test(ref.WINE)
    statistic, p = res
    assert (statistic, p) == (res.statistic, res.p)
    row = res.to_row("PR")
    assert row["measure"] == "PR"
    assert row["conditions"] == "condition 1 vs condition 2 vs condition 3"
    assert res.test == "repeated-measures ANOVA"  # Mauchly p = 0.68 for these data
    assert (row["df"], row["df1"], row["df2"]) == ("2, 22", 2.0, 22.0)
    t_row = stats.paired_t_test(ref.R_PAIRED_A, ref.R_PAIRED_B).to_row()
    assert (t_row["df"], t_row["df1"], t_row["df2"]) == ("5", 5.0, None)
    assert all(not isinstance(v, (tuple, list, dict, np.ndarray)) for v in row.values())
    assert {"test", "statistic", "p", "effect_size", "normality_p", "sphericity_p",
            "reason"} <= set(row)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.p = 0.0  # type: ignore[misc]


def test_pairwise_row_has_holm_fields():
    data = np.random.default_rng(15).normal(size=(10, 3)) + np.array([0, 1, 2])
    rows = [pair.to_row("CR") for pair in stats.posthoc_pairwise(data)]
    assert [row["conditions"] for row in rows] == [
        "condition 1 vs condition 2", "condition 1 vs condition 3", "condition 2 vs condition 3"]
    # each row carries its own pair's test and the Holm correction over the three pairs
    for row, (a, b) in zip(rows, [(0, 1), (0, 2), (1, 2)], strict=True):
        direct = stats.paired_test(data[:, a], data[:, b])
        assert row["measure"] == "CR" and row["test"] == direct.test
        assert (row["statistic"], row["p"]) == (direct.statistic, direct.p)
    np.testing.assert_allclose([row["p_holm"] for row in rows],
                               _holm(np.array([row["p"] for row in rows])))
    assert [row["reject"] for row in rows] == [row["p_holm"] < 0.05 for row in rows]
    assert any(row["reject"] for row in rows)  # the shifts are large enough for one pair


# ---------------------------------------------------------------- correlation / descriptives


def test_pearson_matches_r_cor_test():
    res = stats.pearson(ref.HW_TUNA_X, ref.HW_TUNA_Y)
    expected = ref.HW_TUNA_PEARSON
    assert round(res.r, 7) == expected["r"]
    assert res.df == expected["df"]
    assert round(res.p, 4) == expected["p"]
    assert (round(res.ci_low, 7), round(res.ci_high, 7)) == expected["ci"]
    t = res.r * math.sqrt(res.df / (1 - res.r**2))
    assert round(t, 4) == expected["t"]


def test_zscore_differences_use_population_sd_and_leave_r_unchanged():
    rng = np.random.default_rng(16)
    cr_a, cr_b, pr_a, pr_b = rng.normal(size=(4, 20)) + np.array([[3], [2], [7], [5]])
    z = stats.zscore_differences(cr_a, cr_b)
    assert z.mean() == pytest.approx(0.0, abs=1e-12)
    assert z.std(ddof=0) == pytest.approx(1.0)
    np.testing.assert_allclose(z, sps.zscore(cr_a - cr_b, ddof=0))
    validity = stats.validity_correlation(cr_a, cr_b, pr_a, pr_b)
    raw = stats.pearson(cr_a - cr_b, pr_a - pr_b)
    assert (validity.r, validity.p) == pytest.approx((raw.r, raw.p))


def test_describe_follows_thesis_equations_6_4_to_6_6():
    res = stats.describe(ref.POPULATION_SD_EXAMPLE)
    assert (res.n, res.mean, res.sd) == (8, 5.0, 2.0)
    assert res.se == pytest.approx(2.0 / math.sqrt(8))
    assert res.sd_sample == pytest.approx(math.sqrt(32 / 7))
    assert res.se_sample == pytest.approx(math.sqrt(32 / 7) / math.sqrt(8))


def test_public_api_is_complete():
    for name in stats.__all__:
        assert hasattr(stats, name), name
    for name in ("cronbach_alpha", "mean_interitem_correlation", "paired_test", "mauchly",
                 "repeated_measures_test"):
        assert name in stats.__all__


# ---------------------------------------------------------------- degenerate but clear data
# (issue 19, cases 1 and 2: each reproduction with the numbers it gives)


def test_a_post_hoc_pair_without_differences_keeps_the_omnibus_result():
    r1 = np.array([7, 6, 8, 5, 7, 6, 9, 7, 6, 8.])
    data = np.c_[r1, r1, r1 - [1, 2, 1, 1, 2, 1, 1, 3, 1, 2]]
    omnibus = stats.repeated_measures_test(data)
    assert omnibus.test == "Friedman test"
    assert omnibus.statistic == pytest.approx(20.0) and omnibus.df == 2.0
    assert omnibus.p == pytest.approx(4.54e-05, rel=1e-3)
    comparison = stats.compare_conditions(data)
    assert comparison.omnibus == omnibus
    same, *others = comparison.posthoc
    assert same.result.p == 1.0 and same.result.statistic == 0.0
    assert "no difference" in same.result.p_method and not same.reject
    # every difference of the other pairs is positive: exact p = 2 / 2^10 (all sign flips);
    # Holm over the three pairs with the identical pair at p = 1 multiplies it by 3
    assert [o.result.p for o in others] == pytest.approx([2 / 2**10] * 2)
    assert [o.p_holm for o in others] == pytest.approx([3 * 2 / 2**10] * 2)
    assert all(o.reject for o in others)


def test_post_hoc_pairs_that_cannot_be_tested_are_reported_beside_the_omnibus_test():
    data = np.array([[1, 2, 3, 4], [2, 3, 4, 6], [0, 1, 3, 5.]])
    comparison = stats.compare_conditions(data)
    assert comparison.omnibus.test == "Friedman test"
    assert comparison.omnibus.p == pytest.approx(0.0293, abs=5e-5)
    assert comparison.omnibus.statistic == pytest.approx(9.0)
    assert len(comparison.posthoc) == 6
    for pair in comparison.posthoc:
        assert pair.result is None and np.isnan(pair.p_holm) and not pair.reject
        assert "needs at least 4 pairs, found 3" in pair.note
        row = pair.to_row("PR")
        assert row["test"] == "not run" and row["conditions"] == " vs ".join(pair.conditions)
    assert "6 of them not tested" in comparison.posthoc_reason


def test_no_subject_by_condition_variance_is_tested_by_friedman():
    data = np.random.default_rng(3).normal(5, 1, (8, 1)) + np.array([0, 1, 2])
    result = stats.repeated_measures_test(data)
    assert result.test == "Friedman test"
    assert result.statistic == pytest.approx(16.0) and result.effect_size == pytest.approx(1.0)
    assert result.p == pytest.approx(math.exp(-16 / 2))   # χ²(2) survival: e^(−χ²/2)
    assert "no subject × condition variance" in result.reason
    assert stats.compare_conditions(data).omnibus == result


def test_all_zero_differences_mean_no_difference_as_matlab_signrank():
    a = [1.0, 2.0, 3.0, 4.0, 5.0]
    for result in (stats.paired_test(a, a), stats.wilcoxon_signed_rank(a, a)):
        assert result.test == "Wilcoxon signed-rank test"
        assert (result.statistic, result.p, result.effect_size) == (0.0, 1.0, 0.0)
        assert result.n_nonzero == 0 and "no difference" in result.reason
    equal = stats.friedman(np.tile([[2.0], [3.0], [5.0], [1.0]], 3))
    assert (equal.statistic, equal.p, equal.effect_size) == (0.0, 1.0, 0.0)
    assert stats.repeated_measures_test(np.tile([[2.0], [3.0], [5.0]], 3)).p == 1.0


# ---------------------------------------------------------------- autocorrelated correlation
# (issue 19, case 4; the false-positive simulation is benchmarks/omi_pmi_autocorrelation.py)


def _ar1(rng, n: int, phi: float) -> np.ndarray:
    x = np.zeros(n + 500)
    e = rng.standard_normal(n + 500)
    for k in range(1, x.size):
        x[k] = phi * x[k - 1] + e[k]
    return x[500:]


def test_effective_sample_size_is_bartletts_sum_of_lag_products():
    rng = np.random.default_rng(5)
    x, y = _ar1(rng, 240, 0.8), _ar1(rng, 240, 0.6)

    def acf(v, j):  # the biased estimator, by its definition
        c = v - v.mean()
        return float(np.sum(c[:-j] * c[j:]) / np.sum(c * c))

    lags = range(1, 120 + 1)
    expected = 240 / (1 + 2 * sum(acf(x, j) * acf(y, j) for j in lags))
    assert stats.effective_sample_size(x, y) == pytest.approx(expected, rel=1e-10)


def test_effective_sample_size_of_long_ar1_series_is_the_analytic_one():
    rng = np.random.default_rng(6)
    n, phi = 20000, 0.9
    x, y = _ar1(rng, n, phi), _ar1(rng, n, phi)
    analytic = n * (1 - phi**2) / (1 + phi**2)         # Bartlett for two AR(1) series
    assert stats.effective_sample_size(x, y, max_lag=0.01) == pytest.approx(analytic, rel=0.1)


def test_autocorrelated_pearson_keeps_r_and_widens_p_and_interval():
    rng = np.random.default_rng(7)
    x = _ar1(rng, 300, 0.95)
    y = 0.3 * x + _ar1(rng, 300, 0.95)
    plain, adjusted = stats.pearson(x, y), stats.pearson_autocorrelated(x, y)
    assert adjusted.r == plain.r and adjusted.p_independent == plain.p
    assert adjusted.n_effective < 60 and adjusted.p > plain.p
    t = adjusted.r * np.sqrt((adjusted.n_effective - 2) / (1 - adjusted.r**2))
    assert adjusted.p == pytest.approx(2 * sps.t.sf(abs(t), adjusted.n_effective - 2))
    assert adjusted.ci_low < plain.ci_low and adjusted.ci_high > plain.ci_high
    assert "effective sample size" in adjusted.p_method
    white = stats.pearson_autocorrelated(rng.normal(size=50), rng.normal(size=50))
    assert white.n_effective <= 50


# ---------------------------------------------------------------- effect-size intervals, APA


def test_dz_interval_inverts_the_noncentral_t_distribution():
    rng = np.random.default_rng(21)
    a = rng.normal(5, 1, 12)
    b = a - 0.8 + rng.normal(0, 0.6, 12)
    result = stats.paired_test(a, b)
    low, high = result.effect_size_ci
    t, n = result.statistic, 12
    assert sps.nct.cdf(t, n - 1, low * np.sqrt(n)) == pytest.approx(0.975, abs=1e-8)
    assert sps.nct.cdf(t, n - 1, high * np.sqrt(n)) == pytest.approx(0.025, abs=1e-8)
    assert low < result.effect_size < high
    expected = (f"t(11) = {t:.2f}, p = {result.p:.3f}, d_z = {result.effect_size:.2f}, "
                f"95 % CI [{low:.2f}, {high:.2f}], n = 12")
    assert result.sentence() == expected.replace("p = 0.", "p = .")


def test_partial_eta_interval_inverts_the_noncentral_f_distribution():
    data = np.random.default_rng(22).normal(0, 1, (12, 3)) + np.array([0, 0.5, 1])
    result = stats.rm_anova(data)
    (df1, df2), (low, high) = result.df, result.effect_size_ci
    total = df1 + df2 + 1

    def lam(eta):
        return eta * total / (1 - eta)

    assert sps.ncf.cdf(result.statistic, df1, df2, lam(high)) == pytest.approx(0.025, abs=1e-7)
    assert low == 0.0 or sps.ncf.cdf(result.statistic, df1, df2, lam(low)) == pytest.approx(
        0.975, abs=1e-7)
    assert low <= result.effect_size <= high


def test_rank_biserial_interval_is_fisher_z_with_the_rank_se():
    result = stats.wilcoxon_signed_rank([3, 1, 4, 1, 5, 9, 2, 6.0], [2, 2, 2, 2, 2, 2, 2, 2.0])
    n = result.n_nonzero
    se = np.sqrt((2 * n**3 + 3 * n**2 + n) / 6) / (n * (n + 1) / 2)
    z = np.arctanh(result.effect_size)
    assert result.effect_size_ci == pytest.approx((np.tanh(z - 1.959964 * se),
                                                   np.tanh(z + 1.959964 * se)), abs=1e-6)


def test_kendall_w_bootstrap_replicates_are_friedman_on_resampled_subjects():
    from analysis._stats.effect_sizes import _friedman_w

    values = np.random.default_rng(23).normal(0, 1, (9, 4)) + np.array([0, 0.3, 0.6, 0.9])
    ranks = np.apply_along_axis(sps.rankdata, 1, values)
    ties = np.zeros(9)
    picked = np.array([0, 0, 3, 4, 4, 4, 7, 8, 2])
    weights = np.bincount(picked, minlength=9).astype(float)[np.newaxis]
    reference = sps.friedmanchisquare(*values[picked].T).statistic / (9 * 3)
    assert _friedman_w(ranks, ties, weights)[0] == pytest.approx(reference)
    result = stats.friedman(values)
    low, high = result.effect_size_ci
    assert 0 <= low <= result.effect_size <= high <= 1


def test_a_friedman_result_for_failed_sphericity_states_the_gg_corrected_anova():
    r1 = np.array([7, 6, 8, 5, 7, 6, 9, 7, 6, 8.])
    data = np.c_[r1, r1, r1 - [1, 2, 1, 1, 2, 1, 1, 3, 1, 2]]
    result = stats.repeated_measures_test(data)
    anova = stats.rm_anova(data)
    assert result.anova_f == pytest.approx(anova.statistic) and result.anova_df == anova.df
    assert result.p_gg == pytest.approx(anova.p_gg)
    assert "Greenhouse-Geisser rm-ANOVA F(1, 9)" in result.sentence()
    assert result.to_row()["result"] == result.sentence()
