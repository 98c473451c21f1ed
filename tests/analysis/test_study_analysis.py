import dataclasses

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.exceptions import StudyDataError
from analysis.planted import planted_checks, planted_pmi
from analysis.reliability import assess_reliability, parse_override
from analysis.study_analysis import AnalysisOptions, analyze_study
from mca_runtime.cue_scores import score_cues
from mca_runtime.manoeuvres.generator import GRAVITY
from mca_runtime.motion import CUE_CHANNELS, SAMPLE_TIME
from study.protocol.exclusion import ExclusionRules, Override
from tests.analysis.planted_study import (
    CUE_GAINS,
    INCONSISTENT,
    MISSING,
    SECONDS,
    simulator_cues,
    vehicle_motion,
)

OPEN = ["MCA_BM", "MCA_MPC", "MCA_OFF"]


def _alpha(items: np.ndarray) -> float:
    k = items.shape[1]
    return k / (k - 1) * (1 - items.var(axis=0, ddof=1).sum() / items.sum(axis=1).var(ddof=1))


def test_reliability_matches_a_direct_computation(planted_data, planted_analysis):
    table = planted_analysis.reliability.table.set_index("participant")
    cr = planted_data.cr[planted_data.cr["participant"] == "P01"]
    alphas, rs = [], []
    for condition in OPEN:
        items = cr[cr["condition"] == condition].pivot(index="sample", columns="repetition",
                                                       values="cr").to_numpy()
        alphas.append(_alpha(items))
        corr = np.corrcoef(items, rowvar=False)
        rs.append(corr[np.triu_indices(3, 1)].mean())
    assert table.loc["P01", "alpha"] == pytest.approx(np.mean(alphas), rel=1e-12)
    assert table.loc["P01", "mean_interitem_r"] == pytest.approx(np.mean(rs), rel=1e-12)


def test_the_inconsistent_rater_is_the_one_excluded(planted_analysis):
    table = planted_analysis.reliability.table.set_index("participant")
    assert list(table.index[~table["included"]]) == [INCONSISTENT]
    assert table.loc[INCONSISTENT, "category"] == "excluded"
    assert table.loc[INCONSISTENT, "reason"].startswith("mean inter-item r")
    assert "< 0.15" in table.loc[INCONSISTENT, "reason"]
    assert INCONSISTENT not in planted_analysis.included
    participant, _ = MISSING
    assert table.loc[participant, "trials"] == 8 and table.loc[participant, "included"]


def test_overrides_decide_and_are_recorded(planted_data):
    override = parse_override(f"{INCONSISTENT}:include:visual inspection, peaks consistent")
    result = assess_reliability(planted_data, [override])
    row = result.table.set_index("participant").loc[INCONSISTENT]
    assert row["included"] and row["category"] == "borderline"
    assert row["reason"] == "manual: included: visual inspection, peaks consistent"
    assert result.overrides.to_dict("records") == [
        {"participant": INCONSISTENT, "include": True,
         "reason": "visual inspection, peaks consistent", "source": "analysis"}]
    with pytest.raises(StudyDataError, match="given twice"):
        assess_reliability(planted_data, [override, override])
    # an override of the protocol is applied too, and recorded as the protocol's
    rules = dataclasses.replace(planted_data.protocol.exclusion,
                                overrides=(Override("P01", False, "fell asleep"),))
    data = dataclasses.replace(planted_data, protocol=dataclasses.replace(
        planted_data.protocol, exclusion=rules))
    both = assess_reliability(data, [override])
    assert both.overrides.to_dict("records") == [
        {"participant": "P01", "include": False, "reason": "fell asleep", "source": "protocol"},
        {"participant": INCONSISTENT, "include": True,
         "reason": "visual inspection, peaks consistent", "source": "analysis"}]
    table = both.table.set_index("participant")
    assert not table.loc["P01", "included"] and table.loc[INCONSISTENT, "included"]
    assert table.loc["P01", "reason"] == "manual: excluded: fell asleep"
    with pytest.raises(StudyDataError, match=r"P01: given twice \(protocol and analysis\)"):
        assess_reliability(data, [parse_override("P01:include:awake after all")])
    with pytest.raises(StudyDataError, match=r"expected PARTICIPANT:include\|exclude:REASON"):
        parse_override("P04:maybe:because")


def test_the_alpha_rule_of_chapter_6(planted_data):
    rules = ExclusionRules("alpha", alpha_min=0.7, alpha_borderline=(0.65, 0.7),
                           interitem_r_range=(0.15, 0.5))
    data = dataclasses.replace(planted_data,
                               protocol=dataclasses.replace(planted_data.protocol,
                                                            exclusion=rules))
    table = assess_reliability(data).table.set_index("participant")
    assert list(table.index[~table["included"]]) == [INCONSISTENT]
    assert table.loc["P01", "reason"].startswith("alpha 0.98")
    assert table.loc[INCONSISTENT, "reason"].endswith("< 0.65")


def test_the_condition_with_the_smallest_planted_pmi_ranks_best(planted_data, planted_analysis):
    truth = planted_pmi(planted_data, planted_analysis.included).set_index(
        ["block", "condition"])["planted_pmi"]
    assert list(truth.loc["main"].sort_values().index) == ["MCA_OFF", "MCA_MPC", "MCA_BM"]
    described = planted_analysis.tests.descriptives
    for measure in ("CR", "PR"):
        means = described[(described["block"] == "main") & (described["measure"] == measure)
                          & (described["repetition"] == "all")].set_index("condition")["mean"]
        assert list(means.sort_values().index) == ["MCA_OFF", "MCA_MPC", "MCA_BM"], measure
    overall = planted_analysis.tests.overall
    omnibus = overall[overall["kind"] == "omnibus"].set_index(["block", "measure"])
    assert (omnibus["p"] < 0.05).all()
    checks = planted_analysis.checks
    assert checks["passed"].all(), checks[~checks["passed"]].to_dict("records")
    assert set(checks["check"]) >= {"best condition by CR", "best condition by PR",
                                    "best condition by SPR", "inconsistent raters excluded",
                                    "pooled weights near planted"}


def test_the_planted_checks_report_a_wrong_conclusion(planted_data, planted_analysis):
    # an analysis that keeps the inconsistent rater and ranks CR upside down must fail the
    # corresponding checks (the checks of the planted study would otherwise pass vacuously)
    reliability = assess_reliability(planted_data, [parse_override(f"{INCONSISTENT}:include:x")])
    described = planted_analysis.tests.descriptives.copy()
    flip = (described["block"] == "main") & (described["measure"] == "CR")
    described.loc[flip, "mean"] = -described.loc[flip, "mean"]
    tests = dataclasses.replace(planted_analysis.tests, descriptives=described)
    checks = planted_checks(planted_data, reliability, tests, planted_analysis.fits,
                            planted_analysis.included).set_index(["check", "block"])
    raters = checks.loc[("inconsistent raters excluded", "")]
    assert not raters["passed"] and (raters["expected"], raters["found"]) == (INCONSISTENT,
                                                                             "none")
    cr = checks.loc[("best condition by CR", "main")]
    assert not cr["passed"] and (cr["expected"], cr["found"]) == ("MCA_OFF", "MCA_BM")
    assert checks.loc[("best condition by PR", "main"), "passed"]  # untouched


def _all_tests(analysis) -> pd.DataFrame:
    tests = analysis.tests
    return pd.concat([tests.overall, tests.sections, tests.consistency], ignore_index=True)


def test_test_selection_follows_the_assumption_checks(planted_analysis):
    rows = _all_tests(planted_analysis)
    rows = rows[rows["test"] != "not run"]
    k = rows["conditions"].str.count(" vs ") + 1
    two = rows[k == 2]
    assert set(two["test"]) == {"paired t-test", "Wilcoxon signed-rank test"}
    assert ((two["test"] == "paired t-test") == (two["normality_p"] > 0.05)).all()
    many = rows[k >= 3]
    assert set(many["test"]) == {"repeated-measures ANOVA", "Friedman test"}
    assert ((many["test"] == "repeated-measures ANOVA") == (many["sphericity_p"] > 0.05)).all()
    for _, row in rows.iterrows():
        check = "Lilliefors" if row["conditions"].count(" vs ") == 1 else "Mauchly"
        assert check in row["reason"], row["reason"]
    omnibus = rows[rows["kind"] == "omnibus"]
    significant = omnibus[(omnibus["p"] < 0.05) & (omnibus["conditions"].str.count(" vs ") > 1)]
    posthoc = rows[rows["kind"] == "post-hoc"]
    assert len(posthoc) == 3 * len(significant)
    assert posthoc["p_holm"].ge(posthoc["p"]).all()


def test_section_means_and_tests(planted_data, planted_analysis):
    means = planted_analysis.tests.section_means
    row = means[(means["block"] == "main") & (means["section"] == 3)
                & (means["condition"] == "MCA_BM")].iloc[0]
    cr = planted_data.cr
    own = cr[(cr["condition"] == "MCA_BM") & (cr["section"] == 3)
             & cr["participant"].isin(planted_analysis.included)]
    per_trial = own.groupby(["participant", "trial"])["cr"].mean()
    assert row["mean"] == pytest.approx(per_trial.groupby("participant").mean().mean())
    assert row["section_name"] == "Roundabout" and row["code"] == "K"
    sections = planted_analysis.tests.sections
    cr_sections = sections[(sections["block"] == "main") & (sections["kind"] == "omnibus")]
    assert list(cr_sections["section"]) == list(range(1, 11))
    spr_sections = sections[(sections["block"] == "drive") & (sections["kind"] == "omnibus")]
    assert list(spr_sections["measure"]) == [f"SPR section {s}" for s in range(1, 11)]
    spr = planted_analysis.tests.spr_summary
    assert (spr["q25"] <= spr["median"]).all() and (spr["median"] <= spr["q75"]).all()
    medians = spr.pivot(index="section", columns="condition", values="median")
    assert (medians["HYB-closed"] < medians["FILT-closed"]).all()


def test_missing_trial_is_left_out_of_its_tests_and_named(planted_analysis):
    participant, _ = MISSING
    consistency = planted_analysis.tests.consistency
    pr = consistency[(consistency["measure"] == "PR") & (consistency["condition"] == "MCA_OFF")]
    assert pr["excluded"].iloc[0] == participant
    overall = planted_analysis.tests.overall
    row = overall[(overall["measure"] == "PR") & (overall["block"] == "main")].iloc[0]
    assert row["n"] == len(planted_analysis.included) and row["excluded"] == ""


def test_omi_rms_and_tau_are_analytic(planted_data, planted_analysis):
    y_v = vehicle_motion(SECONDS)
    rms = planted_analysis.omi_rms.set_index(["condition", "channel"])
    for condition in OPEN:
        omi = y_v - simulator_cues(y_v, condition)
        expected = np.sqrt(np.mean(omi**2, axis=0))
        np.testing.assert_allclose([rms.loc[(condition, c), "rms"] for c in CUE_CHANNELS],
                                   expected, rtol=1e-9)
    assert set(rms.loc["MCA_BM", "reference"]) == {"MCA_OFF"}
    tau = [rms.loc[("MCA_BM", c), "tau_percent"] for c in CUE_CHANNELS]
    gains = np.array(CUE_GAINS["MCA_BM"]), np.array(CUE_GAINS["MCA_OFF"])
    np.testing.assert_allclose(tau, ((1 - gains[0]) / (1 - gains[1]) - 1) * 100, rtol=1e-9)


def test_omi_table_holds_the_six_channel_scores_of_the_drive(planted_analysis):
    """Rest, perceived OMI, false and missing cues: mca_runtime.cue_scores on the same drive."""
    y_v = vehicle_motion(SECONDS)
    rms = planted_analysis.omi_rms.set_index(["condition", "channel"])
    for condition in OPEN:
        expected = score_cues(y_v, simulator_cues(y_v, condition), SAMPLE_TIME, GRAVITY)
        for column, values in (("rms_rest", expected.physical_rest),
                               ("perceived_rms", expected.perceived),
                               ("perceived_rms_rest", expected.perceived_rest),
                               ("false_share", expected.false_share),
                               ("missing_share", expected.missing_share)):
            np.testing.assert_allclose([rms.loc[(condition, c), column] for c in CUE_CHANNELS],
                                       values, rtol=1e-9, atol=1e-12, err_msg=column)


def test_omi_pmi_correlation_finds_the_dominant_channels(planted_analysis):
    corr = planted_analysis.omi_pmi
    groups = corr[corr["scope"] == "group"]
    for condition in OPEN:
        table = groups[groups["condition"] == condition].set_index(["group", "channel"])
        assert table.loc["long_acc", "r"].idxmax() == "f_x"  # longitudinal manoeuvres
        assert table.loc["lat_yaw", "r"].idxmax() == "f_y"  # curves: the largest weighted OMI
        assert table.loc[("lat_yaw", "f_y"), "r"] > 0.6
        eps = table["max_abs_omi"]
        assert eps.loc[("lat_yaw", "f_y")] > eps.loc[("long_acc", "f_y")]
        assert eps.loc[("long_acc", "f_x")] > eps.loc[("lat_yaw", "f_x")]
    # the p of autocorrelated 5 Hz courses uses the effective sample size, never more than n
    tested = corr.dropna(subset=["r"])
    assert (tested["n_effective"] <= tested["n"]).all()
    assert (tested["p"] >= tested["p_independent"] - 1e-12).all()
    assert tested["p_method"].str.contains("effective sample size").all()


def test_fitted_rating_model_weights_are_near_the_planted_ones(planted_analysis):
    planted = planted_analysis.fits.planted
    errors = planted[planted["quantity"] == "contribution_error"].set_index("participant")
    assert errors.loc["pooled", "fitted"] < 0.03
    consistent = errors[errors["consistent"] & (errors.index != "pooled")]
    assert (consistent["fitted"] < 0.1).all()
    assert errors.loc[INCONSISTENT, "fitted"] > 1.0  # its model share is 5 %
    windows = planted[planted["quantity"] == "N"].set_index("participant")
    assert (windows.loc[consistent.index, "fitted"] == 5).all()
    table = planted_analysis.fits.table
    kinds = set(table["kind"])
    assert {"fit", "cross-check", "pooled", "baseline", "participant", "trials",
            "leave-one-out"} <= kinds
    fits = table[table["kind"] == "fit"]
    cross = table[table["kind"] == "cross-check"]
    assert (cross["r_rm_percent"] >= -1e-9).all()  # an own fit is never beaten on its data
    assert len(fits) == 3 and len(cross) == 6
    folds = table[table["kind"] == "leave-one-out"]
    assert sorted(folds["data"]) == sorted(planted_analysis.included)
    assert (folds["rms_left_out"] < 1.0).all()


@pytest.mark.slow
def test_zero_offset_option_reaches_the_fit(planted_data):
    analysis = analyze_study(planted_data, AnalysisOptions(offset="zero", n_max=6))
    table = analysis.fits.table
    own = table[table["kind"].isin(["fit", "participant", "trials"])]
    assert (own["C"] == 0).all() and (own["N"] <= 6).all()
    assert set(own["offset_mode"]) == {"zero"}


def test_validity_rows(planted_data, planted_analysis):
    validity = planted_analysis.validity
    # independent recomputation of "max CR vs PR" (Table 7.2 row 1) and "max SPR vs PR"
    included = planted_analysis.included
    cr = planted_data.cr[(planted_data.cr["block"] == "main")
                         & planted_data.cr["participant"].isin(included)]
    pr = planted_data.pr[planted_data.pr["participant"].isin(included)]
    spr = planted_data.spr[planted_data.spr["participant"].isin(included)]
    peak_cr = cr.groupby(["participant", "condition", "trial"])["cr"].max()
    peak_spr = spr.groupby(["participant", "condition", "trial"])["spr"].max()
    for kind, peaks in (("max CR vs PR", peak_cr), ("max SPR vs PR", peak_spr)):
        rows = validity[validity["kind"] == kind].set_index("condition")
        conditions = peaks.index.get_level_values("condition").unique()
        assert sorted(rows.index) == sorted(conditions)
        for condition in conditions:
            x = peaks.xs(condition, level="condition").groupby("participant").mean()
            y = pr[pr["condition"] == condition].groupby("participant")["pr"].mean()
            expected = sps.pearsonr(x, y.loc[x.index])
            assert rows.loc[condition, "n"] == len(x) == len(included)
            assert rows.loc[condition, "r"] == pytest.approx(expected.statistic, rel=1e-9)
            assert rows.loc[condition, "p"] == pytest.approx(expected.pvalue, rel=1e-6)
    kinds = validity["kind"].value_counts()
    assert kinds["max CR vs PR"] == 3
    assert kinds["max CR vs PR, differences"] == 3
    assert kinds["CR at max mean CR vs PR, differences"] == 3
    assert kinds["CR vs SPR"] == 20 and kinds["max SPR vs PR"] == 2
    assert kinds["PR open vs PR closed"] == 2
    assert validity["r"].between(-1, 1).all()
    gains = validity[validity["kind"] == "max CR vs PR"]
    assert (gains["n"] == len(planted_analysis.included)).all()


def test_a_study_without_included_participants_says_so_in_every_table(planted_data):
    """Issue 19 case 6: no "needs at least 2 conditions, found 0" for an empty study."""
    people = planted_data.participants.loc[planted_data.participants["analysed"], "participant"]
    overrides = tuple(parse_override(f"{p}:exclude:test of an empty study") for p in people)
    analysis = analyze_study(planted_data, AnalysisOptions(overrides=overrides))
    assert analysis.included == ()
    for table in (analysis.tests.overall, analysis.tests.sections, analysis.tests.consistency):
        assert len(table) and (table["test"] == "not run").all()
        assert (table["reason"] == "no participant to compare: none of the analysed "
                                   "participants is included").all()
    assert analysis.validity["note"].str.startswith("no participant").all()
    assert analysis.omi_pmi.empty and analysis.fits.table.empty


def test_the_subset_test_of_chapter_6_6_2_leaves_the_first_repetition_out(planted_data,
                                                                           planted_analysis):
    from analysis._measures import repetition_matrix
    from analysis.stats import compare_conditions

    consistency = planted_analysis.tests.consistency
    subset = consistency[(consistency["kind"] == "subset") & (consistency["measure"] == "PR")]
    assert set(subset["condition"]) == set(OPEN) and (subset["conditions"] == "r2 vs r3").all()
    pr = planted_data.pr[planted_data.pr["block"] == "main"]
    for row in subset.itertuples():
        reps = repetition_matrix(pr, "pr", row.condition, list(planted_analysis.included))
        expected = compare_conditions(reps[["r2", "r3"]], nan_policy="omit").omnibus
        assert row.p == pytest.approx(expected.p) and row.test == expected.test
        assert "without the first, ch. 6.6.2" in row.reason


def test_per_section_p_values_carry_a_holm_correction_over_the_sections(planted_analysis):
    from statsmodels.stats.multitest import multipletests

    sections = planted_analysis.tests.sections
    cr = sections[(sections["kind"] == "omnibus") & sections["measure"].str.startswith("CR ")]
    assert len(cr) == 10
    expected = multipletests(cr["p"].astype(float), method="holm")[1]
    np.testing.assert_allclose(cr["p_family"].astype(float), expected)
    assert (cr["family"] == "Holm over the 10 sections tested for CR in block main").all()
    assert (cr["p_family"].astype(float) >= cr["p"].astype(float)).all()
