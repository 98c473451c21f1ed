import math
from decimal import Decimal

import numpy as np
import pandas as pd
import pytest

from analysis.exceptions import AnalysisInputError
from analysis.omi import (
    THESIS_SECTION_GROUPS,
    cue_channels,
    max_omi_by_group,
    max_omi_table,
    omi,
    perceived_cues,
    perceived_omi,
    relative_deviation,
    rms,
    rms_table,
    scale_sign_errors,
    section_rms,
    section_rms_table,
    signed_error,
    to_tidy,
)
from mca_runtime.motion import CUE_CHANNELS
from mca_runtime.vestibular.dynamics import perceive
from mca_runtime.vestibular.models import OTO_2, SEMI_2, PerceptionThresholds

RNG = np.random.default_rng(11)


def test_constant_offsets_and_sinusoids_have_analytic_rms():
    n = 1000
    y_v = np.tile([1.0, -2.0, 9.81, 0.1, 0.0, -0.3], (n, 1))
    y_s = np.tile([0.5, -2.0, 9.71, 0.0, 0.2, 0.3], (n, 1))
    np.testing.assert_allclose(omi(y_v, y_s)[0], [0.5, 0.0, 0.1, 0.1, -0.2, -0.6], atol=1e-12)
    np.testing.assert_allclose(rms(omi(y_v, y_s)), [0.5, 0.0, 0.1, 0.1, 0.2, 0.6], atol=1e-12)
    np.testing.assert_array_equal(cue_channels(y_v[:, :3], y_v[:, 3:]), y_v)
    t = np.arange(n) * 0.01  # 10 s: whole periods of 0.5 Hz and 2 Hz
    amplitude = np.array([2.0, 1.0, 0.3, 0.05, 0.02, 0.1])
    sines = amplitude * np.sin(2 * np.pi * np.array([0.5, 2.0, 0.5, 2.0, 0.5, 2.0]) * t[:, None])
    np.testing.assert_allclose(rms(sines), amplitude / math.sqrt(2), rtol=1e-12)


def test_section_rms_equals_rms_of_each_slice():
    x = RNG.normal(size=(900, 6))
    sections = np.repeat([0, 1, 2, 3, 5], [100, 250, 200, 150, 200])
    table = section_rms(x, sections)
    assert list(table.index) == [0, 1, 2, 3, 5] and list(table.columns) == list(CUE_CHANNELS)
    for sid in table.index:
        np.testing.assert_allclose(table.loc[sid], rms(x[sections == sid]), rtol=1e-12)
    both = section_rms_table({"A": x, "B": 2 * x}, {"A": sections, "B": sections})
    np.testing.assert_allclose(both.loc[("B", 2)], 2 * rms(x[sections == 2]), rtol=1e-12)
    assert both.index.names == ["condition", "section"]


def test_rms_table_has_the_layout_of_table_4_1():
    table = rms_table({"MCA_FILT": np.ones((10, 6)), "MCA_OFF": np.full((10, 6), -0.5)})
    assert list(table.index) == ["MCA_FILT", "MCA_OFF"] and table.index.name == "condition"
    np.testing.assert_allclose(table.to_numpy(), [[1.0] * 6, [0.5] * 6])


def _printed(rows):
    """Printed thesis values → (value table, half rounding unit table)."""
    values = pd.DataFrame({k: [float(v) for v in row] for k, row in rows.items()},
                          index=list(CUE_CHANNELS)).T
    half = pd.DataFrame({k: [0.5 * 10.0 ** Decimal(v).as_tuple().exponent for v in row]
                         for k, row in rows.items()}, index=list(CUE_CHANNELS)).T
    return values, half


def _tau_interval(values, half, reference):
    """Range of τ compatible with the rounding of the printed rms values (τ ↑ in rms_k)."""
    lowest = relative_deviation(pd.concat([values.drop(index=reference) - half.drop(
        index=reference), (values + half).loc[[reference]]]), reference)
    highest = relative_deviation(pd.concat([values.drop(index=reference) + half.drop(
        index=reference), (values - half).loc[[reference]]]), reference)
    return lowest, highest


def test_tau_reproduces_table_6_2_within_the_rounding_of_its_rms_rows():
    values, half = _printed({
        "MCA_BM": ["0.625", "0.833", "0.134", "0.017", "0.015", "0.065"],
        "MCA_OPT": ["0.491", "0.571", "0.118", "0.015", "0.007", "0.055"],
    })
    printed_tau = np.array([-21.4, -31.4, -12.4, -12.1, -54.0, -15.8])
    tau = relative_deviation(values, "MCA_BM")
    assert list(tau.index) == ["MCA_OPT"]
    # from the rounded rms: (0.491 - 0.625) / 0.625 = -21.44 %, ...
    np.testing.assert_allclose(tau.loc["MCA_OPT"], [-21.44, -31.45, -11.94, -11.76, -53.33,
                                                    -15.38], atol=0.005)
    low, high = _tau_interval(values, half, "MCA_BM")
    assert np.all(low.loc["MCA_OPT"] - 0.05 <= printed_tau)
    assert np.all(printed_tau <= high.loc["MCA_OPT"] + 0.05)


def test_tau_reproduces_table_7_1_except_the_printed_mpc_roll_rate():
    values, half = _printed({
        "MCA_BM": ["0.5191", "0.88", "0.134", "0.017", "0.015", "0.065"],
        "MCA_MPC": ["0.500", "0.791", "0.144", "0.013", "0.010", "0.062"],
        "MCA_OFF": ["0.346", "0.560", "0.110", "0.014", "0.009", "0.018"],
    })
    printed = pd.DataFrame([[50.1, 57.8, 22.1, 21.2, 58.4, 261.7],
                            [44.6, 41.2, 30.3, 5.9, 3.9, 244.9]],
                           index=["MCA_BM", "MCA_MPC"], columns=list(CUE_CHANNELS))
    tau = relative_deviation(values, "MCA_OFF")
    low, high = _tau_interval(values, half, "MCA_OFF")
    within = (low - 0.05 <= printed) & (printed <= high + 0.05)
    # τ of MCA_MPC in ω_x is printed +5.9 %, but rms 0.013 < 0.014 of MCA_OFF: no rounding
    # of the printed rms values gives a positive τ (at most 0 %). Every other cell agrees.
    assert not within.loc["MCA_MPC", "omega_x"]
    assert high.loc["MCA_MPC", "omega_x"] <= 0.0 < printed.loc["MCA_MPC", "omega_x"]
    assert within.to_numpy().sum() == within.size - 1
    np.testing.assert_allclose(tau.loc["MCA_BM", "f_x"], 50.03, atol=0.005)


def test_signed_error_is_negative_for_opposite_signs():
    y_v = np.array([[1.0, -1.0, 2.0, 0.0, 0.5, -0.2]] * 2)
    y_s = np.array([[0.4, 0.5, 3.0, 0.1, 0.0, -0.5],
                    [-0.4, -0.5, -1.0, -0.1, -0.2, 0.0]])
    e = signed_error(y_v, y_s)
    np.testing.assert_allclose(e[0], [0.6, -1.5, 1.0, 0.1, 0.5, 0.3])
    np.testing.assert_allclose(e[1], [-1.4, 0.5, -3.0, 0.1, -0.7, 0.2])
    np.testing.assert_allclose(np.abs(e), np.abs(omi(y_v, y_s)))


def test_scale_and_sign_sums_of_constructed_errors():
    n = 400
    e = np.zeros((n, 6))
    e[: n // 2, 0] = 0.17            # half the samples one threshold too large
    e[n // 2: 3 * n // 4, 0] = -0.34  # a quarter two thresholds with the wrong sign
    tau_w = math.radians(3.0)
    e[:, 5] = np.where(np.arange(n) % 2 == 0, 2 * tau_w, -tau_w)
    table = scale_sign_errors(e)
    assert list(table.index) == ["E_scale", "E_sign"]
    np.testing.assert_allclose(table["f_x"], [50.0, -50.0])
    np.testing.assert_allclose(table["omega_z"], [100.0, -50.0])
    np.testing.assert_allclose(table[["f_y", "f_z", "omega_x", "omega_y"]], 0.0)
    custom = scale_sign_errors(e, PerceptionThresholds(specific_force=0.34))
    np.testing.assert_allclose(custom["f_x"], [25.0, -25.0])


def test_max_omi_by_section_group():
    x = RNG.uniform(-0.1, 0.1, size=(1000, 6))
    sections = np.repeat(np.arange(1, 11), 100)
    x[150, 0] = 3.0   # section 2: in no group
    x[420, 1] = -2.5  # section 5: group 1
    x[720, 5] = 0.33  # section 8: group 2
    table = max_omi_by_group(x, sections)
    assert list(table.index) == list(THESIS_SECTION_GROUPS)
    in_group1 = np.isin(sections, [1, 5, 10])
    np.testing.assert_allclose(table.loc["group 1"], np.abs(x[in_group1]).max(axis=0))
    assert table.loc["group 1", "f_y"] == 2.5 and table.loc["group 2", "omega_z"] == 0.33
    assert table["f_x"].max() < 3.0
    custom = max_omi_by_group(x, sections, {"straights": (2,)})
    assert custom.loc["straights", "f_x"] == 3.0
    both = max_omi_table({"BM": x, "OFF": x / 2}, {"BM": sections, "OFF": sections})
    assert both.index.names == ["group", "condition"]
    assert both.loc[("group 2", "OFF"), "omega_z"] == pytest.approx(0.165)
    with pytest.raises(AnalysisInputError, match=r"group 'g' \(sections \[42\]\) has no samples"):
        max_omi_by_group(x, sections, {"g": (42,)})


def test_perceived_omi_filters_both_signals():
    n = 2000
    y_v = np.hstack([RNG.normal(size=(n, 2)), np.full((n, 1), 9.81), RNG.normal(size=(n, 3))])
    y_s = 0.5 * y_v
    y_s[:, 2] = 9.81  # both feel gravity: no vertical incongruence
    dt = 0.01
    got = perceived_omi(y_v, y_s, dt)
    np.testing.assert_allclose(got[:, :3], perceive(OTO_2, (y_v - y_s)[:, :3], dt), atol=1e-10)
    np.testing.assert_allclose(got[:, 3:], perceive(SEMI_2, (y_v - y_s)[:, 3:], dt), atol=1e-10)
    np.testing.assert_allclose(got[:, 2], 0.0, atol=1e-10)
    steady = perceived_cues(y_v, dt, start="steady")
    assert steady[0, 2] == pytest.approx(0.4 * 9.81)


def test_to_tidy_round_trips():
    table = section_rms_table({"A": RNG.normal(size=(50, 6))}, {"A": np.repeat([1, 2], 25)})
    tidy = to_tidy(table)
    assert list(tidy.columns) == ["condition", "section", "channel", "unit", "rms"]
    assert len(tidy) == table.size
    assert set(tidy.loc[tidy.channel == "omega_y", "unit"]) == {"rad/s"}
    back = tidy.pivot_table(index=["condition", "section"], columns="channel", values="rms")
    pd.testing.assert_frame_equal(back[list(CUE_CHANNELS)], table, check_names=False)


def test_bad_inputs_give_clear_errors():
    with pytest.raises(AnalysisInputError, match=r"y_vehicle: expected an array of shape \(N, 6\)"):
        omi(np.zeros((5, 3)), np.zeros((5, 6)))
    with pytest.raises(AnalysisInputError, match="expected 5 samples like y_vehicle, got 4"):
        omi(np.zeros((5, 6)), np.zeros((4, 6)))
    with pytest.raises(AnalysisInputError, match="non-finite omega_x at sample 2"):
        rms(np.vstack([np.zeros((2, 6)), [[0, 0, 0, np.nan, 0, 0]]]))
    with pytest.raises(AnalysisInputError, match="sections: expected 5 section ids"):
        section_rms(np.zeros((5, 6)), [1, 2])
    with pytest.raises(AnalysisInputError, match="reference: condition 'X' not in the table"):
        relative_deviation(rms_table({"A": np.ones((3, 6))}), "X")
    with pytest.raises(AnalysisInputError, match="no section ids for condition"):
        section_rms_table({"A": np.ones((3, 6))}, {"B": [1, 1, 1]})
    with pytest.raises(AnalysisInputError, match=r"f, omega: expected two arrays"):
        cue_channels(np.zeros((3, 3)), np.zeros((2, 3)))
