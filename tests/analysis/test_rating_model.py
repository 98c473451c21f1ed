import dataclasses
import itertools

import numpy as np
import pandas as pd
import pytest
from scipy import optimize, signal

from analysis.exceptions import AnalysisInputError
from analysis.rating_model import (
    RM_C,
    CrossCheck,
    RatedSeries,
    RatingModel,
    bootstrap_weights,
    cross_check,
    fit_rating_model,
    fit_weights,
    leave_one_participant_out,
    load_fit_settings,
    moving_average,
    relative_deviation_rm,
)
from mca_runtime.motion import CUE_CHANNELS

W_TRUE = np.array([0.8, 1.7, 0.0, 4.0, 0.0, 2.5])  # f_z and ω_y truly irrelevant
N_TRUE = 7
SCALE = np.array([0.5, 0.7, 0.2, 0.03, 0.03, 0.08])  # typical OMI size [m/s², rad/s]


def synthetic_omi(rng, m=500):
    """Smooth signed OMI at 5 Hz: low-pass filtered noise per channel."""
    return signal.lfilter([0.15], [1.0, -0.85], rng.normal(size=(m, 6)), axis=0) * SCALE * 3


def ma_reference(x, n):
    """Independent moving average: full convolution with N ones / N, truncated (causal)."""
    return np.convolve(x, np.ones(n) / n)[: x.size]


def planted(rng, participant, condition="A", w=W_TRUE, n=N_TRUE, c=0.0, noise=0.0, m=500):
    omi = synthetic_omi(rng, m)
    rating = ma_reference(np.abs(omi) @ w, n) + c + noise * rng.normal(size=m)
    return RatedSeries(omi, rating, participant=participant, condition=condition)


def test_moving_average_matches_convolution():
    x = np.random.default_rng(0).normal(size=(50, 3))
    for n in (1, 3, 10):
        got = moving_average(x, n)
        for k in range(3):
            np.testing.assert_allclose(got[:, k], ma_reference(x[:, k], n), atol=1e-14)


def test_recovers_planted_weights_and_window_exactly_without_noise():
    rng = np.random.default_rng(1)
    data = [planted(rng, f"P{i}") for i in range(3)]
    fit = fit_rating_model(data)
    assert fit.model.window == N_TRUE
    np.testing.assert_allclose(fit.model.weights, W_TRUE, atol=1e-9)
    assert fit.rms < 1e-10 and fit.model.offset == 0.0
    assert len(fit.rms_by_window) == 10 and min(fit.rms_by_window) == fit.rms
    assert all(r > 1e-3 for n, r in enumerate(fit.rms_by_window, 1) if n != N_TRUE)
    assert fit.n_samples == 1500 and fit.n_series == 3


def test_recovers_planted_weights_within_tolerance_with_noise():
    rng = np.random.default_rng(2)
    noise = 0.05
    data = [planted(rng, f"P{i}", noise=noise, m=1500) for i in range(4)]
    fit = fit_rating_model(data)
    assert fit.model.window == N_TRUE
    w = np.array(fit.model.weights)
    # weights as fractions of the planted contribution of each channel to the rating
    contribution_error = np.abs(w - W_TRUE) * SCALE / np.max(W_TRUE * SCALE)
    assert np.all(contribution_error < 0.01), contribution_error
    assert fit.rms == pytest.approx(noise, rel=0.05)
    assert w[2] * SCALE[2] < 0.01 and w[4] * SCALE[4] < 0.01  # the truly zero weights


def _objective(X, y, w):
    return float(np.sum((y - X @ w) ** 2))


def test_nnls_is_the_global_optimum_of_eq_6_2():
    rng = np.random.default_rng(3)
    # several weights pushed to the bound: ratings that would want negative weights
    data = planted(rng, "P", w=np.array([0.8, -0.3, 0.5, 6.0, -4.0, 0.0]), noise=0.1, m=200)
    window = 4
    fit = fit_weights(data, window)
    X = moving_average(np.abs(data.omi), window)
    y = data.rating
    w_fit = np.array(fit.model.weights)
    best = _objective(X, y, w_fit)
    assert fit.rms == pytest.approx(np.sqrt(best / y.size))
    # brute force over active sets: LS on each support, keep the feasible ones
    candidates = []
    for k in range(7):
        for support in itertools.combinations(range(6), k):
            w = np.zeros(6)
            if support:
                w[list(support)] = np.linalg.lstsq(X[:, support], y, rcond=None)[0]
            if np.all(w >= 0):
                candidates.append((_objective(X, y, w), w))
    brute_obj, brute_w = min(candidates, key=lambda c: c[0])
    assert best == pytest.approx(brute_obj, rel=1e-12)
    np.testing.assert_allclose(w_fit, brute_w, atol=1e-9)
    assert np.sum(w_fit == 0) >= 2 and np.sum(w_fit > 0.1) >= 2  # some bounds active, not all
    # bounded quasi-Newton from random feasible starts (the thesis' multi-start) never wins
    for _ in range(20):
        start = rng.uniform(0, 5, size=6)
        assert _objective(X, y, start) >= best
        local = optimize.minimize(lambda w: _objective(X, y, w), start,
                                  jac=lambda w: -2 * X.T @ (y - X @ w),
                                  bounds=[(0, None)] * 6, method="L-BFGS-B")
        assert local.fun >= best * (1 - 1e-9)


@pytest.mark.parametrize(("c_true", "mode", "c_expected"), [
    (0.3, "free", 0.3), (0.3, "nonnegative", 0.3), (-0.2, "free", -0.2),
    (-0.2, "nonnegative", 0.0), (0.0, "zero", 0.0),
])
def test_offset_modes(c_true, mode, c_expected):
    rng = np.random.default_rng(4)
    data = [planted(rng, f"P{i}", c=c_true) for i in range(2)]
    fit = fit_rating_model(data, offset=mode)
    assert fit.model.offset == pytest.approx(c_expected, abs=1e-8)
    assert fit.offset_mode == mode
    if c_expected == c_true:
        assert fit.model.window == N_TRUE
        np.testing.assert_allclose(fit.model.weights, W_TRUE, atol=1e-8)


def test_leave_one_participant_out_on_planted_data():
    rng = np.random.default_rng(5)
    noise = 0.05
    data = [planted(rng, f"P{i}", condition=c, noise=noise)
            for i in range(4) for c in ("BM", "OPT")]
    result = leave_one_participant_out(data, n_max=9)
    frame = result.to_frame()
    assert list(frame["left_out"]) == ["P0", "P1", "P2", "P3"]
    assert set(frame["N"]) == {N_TRUE}
    assert frame["n_left_out"].tolist() == [1000] * 4
    np.testing.assert_allclose(frame["rms_left_out"], noise, rtol=0.15)
    summary = result.summary()
    assert summary["folds"] == 4
    assert summary["rms_left_out_pooled"] == pytest.approx(noise, rel=0.1)
    assert summary["rms_left_out_max"] >= summary["rms_left_out_mean"]
    with pytest.raises(AnalysisInputError, match="needs ≥ 2 participants"):
        leave_one_participant_out(data[:2])


def test_cross_check_and_r_rm():
    # Table 6.6: r_RM = (cross-check - fit) / fit
    assert relative_deviation_rm(0.1071, 0.1568) == pytest.approx(46.41, abs=0.01)
    assert relative_deviation_rm(0.0598, 0.0798) == pytest.approx(33.44, abs=0.01)
    table = pd.DataFrame([[0.1071, 0.0798], [0.1568, 0.0598]], index=["BM", "OPT"],
                         columns=["BM", "OPT"])
    rel = CrossCheck({}, table).relative()
    assert np.isnan(rel.loc["BM", "BM"]) and np.isnan(rel.loc["OPT", "OPT"])
    np.testing.assert_allclose([rel.loc["OPT", "BM"], rel.loc["BM", "OPT"]], [46.41, 33.44],
                               atol=0.01)
    # planted: the two conditions weigh the channels differently
    rng = np.random.default_rng(6)
    w_opt = np.array([0.2, 3.0, 0.5, 0.0, 1.0, 6.0])
    data = {"BM": [planted(rng, "P0", "BM", noise=0.02)],
            "OPT": [planted(rng, "P0", "OPT", w=w_opt, n=4, noise=0.02)]}
    fits = {c: fit_rating_model(data[c], name=f"RM_M,{c}").model for c in data}
    check = cross_check({**fits, "RM_C": RM_C}, data)
    assert list(check.rms.index) == ["BM", "OPT", "RM_C"]
    for c in data:
        assert check.rms.loc[c, c] == pytest.approx(fits[c].rms(data[c]))
        assert check.rms.loc[c, c] < 0.025
    assert check.rms.loc["OPT", "BM"] > 2 * check.rms.loc["BM", "BM"]
    tidy = check.to_frame()
    assert len(tidy) == 6 and set(tidy["kind"]) == {"fit", "cross-check"}
    assert list(tidy.columns) == ["model", "name", "N", "C", *[f"w_{c}" for c in CUE_CHANNELS],
                                  "data", "kind", "rms", "r_rm_percent"]
    own = tidy[(tidy.model == "OPT") & (tidy.data == "OPT")].iloc[0]
    assert own["kind"] == "fit" and own["N"] == 4 and own["name"] == "RM_M,OPT"
    assert own["rms"] == pytest.approx(check.rms.loc["OPT", "OPT"])
    assert tidy.loc[(tidy.model == "OPT") & (tidy.data == "BM"), "r_rm_percent"].item() > 100


def test_rm_c_has_the_published_weights_in_channel_order():
    weights = dict(zip(CUE_CHANNELS, RM_C.weights, strict=True))
    assert weights == {"f_x": 0.0, "f_y": 0.227, "f_z": 0.389,
                       "omega_x": 0.047, "omega_y": 0.003, "omega_z": 0.012}
    assert (RM_C.window, RM_C.offset) == (3, 0.087)
    omi = np.zeros((5, 6))
    omi[:, 1] = -1.0  # |f_y| = 1 m/s² from t = 0
    np.testing.assert_allclose(RM_C.predict(omi),
                               0.087 + 0.227 * np.array([1 / 3, 2 / 3, 1, 1, 1]))


def test_to_row_for_rating_model_csv():
    rng = np.random.default_rng(8)
    fit = fit_weights(planted(rng, "P0"), N_TRUE, name="RM_M,BM")
    row = fit.to_row()
    assert list(row)[:9] == ["model", "N", "C"] + [f"w_{c}" for c in CUE_CHANNELS]
    assert row["model"] == "RM_M,BM" and row["N"] == N_TRUE and row["rms_fit"] == fit.rms
    assert row["n_samples"] == 500


def test_bad_inputs_give_clear_errors():
    with pytest.raises(AnalysisInputError, match=r"series P1/BM: omi must have shape \(M, 6\)"):
        RatedSeries(np.zeros((5, 3)), np.zeros(5), participant="P1", condition="BM")
    with pytest.raises(AnalysisInputError, match=r"rating must have shape \(5,\) like omi"):
        RatedSeries(np.zeros((5, 6)), np.zeros(4))
    with pytest.raises(AnalysisInputError, match="non-finite rating at sample 2"):
        RatedSeries(np.zeros((3, 6)), [0.0, 1.0, np.nan])
    with pytest.raises(AnalysisInputError, match="weights must be 6 finite values ≥ 0"):
        RatingModel((1.0, -0.1, 0, 0, 0, 0), 3)
    with pytest.raises(AnalysisInputError, match="window must be an integer N ≥ 1"):
        RatingModel((1.0,) * 6, 0)
    data = RatedSeries(np.ones((4, 6)), np.ones(4))
    with pytest.raises(AnalysisInputError, match="offset: expected one of"):
        fit_weights(data, 2, offset="positive")
    with pytest.raises(AnalysisInputError, match="n_max: expected an integer ≥ 1"):
        fit_rating_model(data, n_max=0)
    with pytest.raises(AnalysisInputError, match="expected one RatedSeries or a non-empty"):
        fit_rating_model([])


# ---------------------------------------------------------------- diagnostics (issue 19, case 5)


def test_collinear_channels_are_flagged_and_named():
    rng = np.random.default_rng(11)
    omi = synthetic_omi(rng)
    omi[:, 1] = 2.0 * omi[:, 0]                                      # f_y = 2 f_x
    rating = ma_reference(np.abs(omi) @ W_TRUE, N_TRUE) + 0.05 * rng.normal(size=omi.shape[0])
    fit = fit_rating_model(RatedSeries(omi, rating), offset="free")
    assert fit.diagnostics.confounded == (("f_x", "f_y"),)
    assert fit.diagnostics.condition_number > 1e6
    assert "collinear: f_x ~ f_y confounded" in fit.diagnostics.notes
    clean = fit_rating_model(planted(np.random.default_rng(12), "P0"))
    assert clean.diagnostics.confounded == () and clean.diagnostics.notes == ""
    assert 1.0 <= clean.diagnostics.condition_number < 30


def test_a_channel_without_omi_is_named_silent():
    rng = np.random.default_rng(13)
    omi = synthetic_omi(rng)
    omi[:, 4] = 0.0
    fit = fit_rating_model(RatedSeries(omi, ma_reference(np.abs(omi) @ W_TRUE, N_TRUE)))
    assert fit.diagnostics.silent == ("omega_y",)
    assert "no OMI in omega_y" in fit.diagnostics.notes


def test_n_at_the_edge_of_the_grid_is_flagged():
    rng = np.random.default_rng(14)
    data = [planted(rng, f"P{i}", n=14) for i in range(2)]
    fit = fit_rating_model(data, n_max=10)
    assert fit.model.window == 10 and fit.rms_by_window[-1] < fit.rms_by_window[-2]
    assert fit.diagnostics.n_at_edge and "N at the edge of the grid" in fit.diagnostics.notes
    inside = fit_rating_model(data, n_max=20)
    assert inside.model.window == 14 and not inside.diagnostics.n_at_edge


def test_too_few_samples_are_refused():
    omi = synthetic_omi(np.random.default_rng(15), m=3)
    with pytest.raises(AnalysisInputError, match=r"3 samples for 8 parameters .*at least 80"):
        fit_rating_model(RatedSeries(omi, np.array([1.0, 2.0, 1.5])), offset="free")
    with pytest.raises(AnalysisInputError, match=r"3 samples for 6 parameters"):
        fit_weights(RatedSeries(omi, np.array([1.0, 2.0, 1.5])), 2)


def test_a_constant_rating_takes_the_smallest_n_and_says_n_is_not_identifiable():
    omi = synthetic_omi(np.random.default_rng(16))
    fit = fit_rating_model(RatedSeries(omi, np.full(omi.shape[0], 3.0)), offset="free")
    assert fit.model.window == 1 and fit.model.offset == pytest.approx(3.0)
    assert np.allclose(fit.model.weights, 0.0, atol=1e-9)
    assert not fit.diagnostics.n_identifiable
    assert "N not identifiable" in fit.diagnostics.notes


def test_participant_bootstrap_is_refitting_resampled_participants():
    rng = np.random.default_rng(17)
    data = [planted(rng, f"P{i}", condition=c, noise=0.3, c=0.2)
            for i in range(8) for c in ("A", "B")]
    settings = dataclasses.replace(load_fit_settings(), replicates=30)
    ci = bootstrap_weights(data, offset="free", settings=settings)
    # independent reference: draw the participants the same way, refit each sample whole
    draws = np.random.default_rng(settings.seed)
    people = [f"P{i}" for i in range(8)]
    refits = []
    for _ in range(settings.replicates):
        picked = [people[k] for k in draws.choice(8, 8)]
        refits.append(fit_rating_model([s for p in picked for s in data if s.participant == p],
                                       offset="free").model)
    weights = np.array([m.weights for m in refits])
    np.testing.assert_allclose(ci.low, np.quantile(weights, 0.025, axis=0), atol=1e-9)
    np.testing.assert_allclose(ci.high, np.quantile(weights, 0.975, axis=0), atol=1e-9)
    assert ci.participants == 8 and ci.replicates == 30
    fit = fit_rating_model(data, offset="free")
    assert np.all(np.array(ci.low) <= np.array(fit.model.weights) + 1e-9)
    assert np.all(np.array(fit.model.weights) <= np.array(ci.high) + 1e-9)
    assert ci.window_low <= N_TRUE <= ci.window_high
    assert bootstrap_weights(data, offset="free", settings=settings) == ci     # seeded
    with pytest.raises(AnalysisInputError, match="needs ≥ 2 participants"):
        bootstrap_weights(data[:2], settings=settings)
