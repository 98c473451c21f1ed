import math

import numpy as np
import pytest

from mca_runtime.cue_scores import (
    cue_flags,
    neglected_terms,
    perceived_cues,
    rest_cues,
    score_cues,
    score_run,
)
from mca_runtime.motion import SimMotion
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.vestibular.dynamics import perceive
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR
from tests.mca_runtime.mpc_drives import pulse_drive

DEFINITION = load_simulator("dim")
G = DEFINITION.gravity
DT = 0.01


def test_false_and_missing_cues_of_a_hand_made_case():
    tau = np.array([1.0])
    vehicle = np.array([0.0, 0.5, 2.0, 2.0, 2.0, -2.0, 0.0, 0.5])[:, None]
    simulator = np.array([0.0, 2.0, 2.0, 0.5, -2.0, 2.0, -1.5, 0.9])[:, None]
    false, missing = cue_flags(vehicle, simulator, tau)
    # sample 1: felt in the simulator only; 4, 5: opposite signs above both thresholds;
    # 6: felt in the simulator only (the vehicle is at rest)
    assert false[:, 0].tolist() == [False, True, False, False, True, True, True, False]
    # sample 3: felt in the vehicle only; 4, 5: the sign errors again
    assert missing[:, 0].tolist() == [False, False, False, True, True, True, False, False]


def test_thresholds_are_exclusive_and_zero_cues_have_no_sign():
    tau = np.array([1.0, 1.0])
    vehicle = np.array([[1.0, 0.0]])
    simulator = np.array([[1.0, 1.0000001]])
    false, missing = cue_flags(vehicle, simulator, tau)
    assert false.tolist() == [[False, True]] and missing.tolist() == [[False, False]]


def _sine_drive(n=3000):
    t = np.arange(n) * DT
    y = rest_cues(n, G)
    y[:, 0] = 2.0 * np.sin(2 * np.pi * 0.2 * t)       # f_x
    y[:, 5] = 0.2 * np.sin(2 * np.pi * 0.1 * t + 1)   # ω_z
    return y


def test_a_simulator_at_rest_scores_as_the_rest_baseline():
    y_v = _sine_drive()
    scores = score_cues(y_v, rest_cues(len(y_v), G), DT, G)
    np.testing.assert_array_equal(scores.physical, scores.physical_rest)
    np.testing.assert_array_equal(scores.perceived, scores.perceived_rest)
    np.testing.assert_array_equal(scores.missing_share, scores.missing_share_rest)
    assert not scores.false_share.any()
    # analytic rms of the physical OMI at rest: amplitude / √2 over whole periods, else 0
    np.testing.assert_allclose(scores.physical_rest, [2 / math.sqrt(2), 0, 0, 0, 0,
                                                      0.2 / math.sqrt(2)], rtol=2e-3, atol=1e-12)


def test_perfect_cueing_scores_zero_and_the_perceived_omi_is_the_filtered_error():
    y_v = _sine_drive()
    perfect = score_cues(y_v, y_v, DT, G)
    assert not perfect.physical.any() and not perfect.perceived.any()
    assert not perfect.false_share.any() and not perfect.missing_share.any()
    half = rest_cues(len(y_v), G) + 0.5 * (y_v - rest_cues(len(y_v), G))
    scores = score_cues(y_v, half, DT, G)
    reference = np.hstack([perceive(MPC_OTOLITH, y_v[:, :3], DT, start="steady")
                           - perceive(MPC_OTOLITH, half[:, :3], DT, start="steady"),
                           perceive(MPC_SEMICIRCULAR, y_v[:, 3:], DT, start="steady")
                           - perceive(MPC_SEMICIRCULAR, half[:, 3:], DT, start="steady")])
    np.testing.assert_allclose(scores.perceived, np.sqrt(np.mean(reference**2, axis=0)),
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(scores.physical, scores.physical_rest / 2, rtol=1e-12)
    assert not scores.false_share.any()  # a scaled cue of the right sign is never false


def test_rest_is_perceived_as_its_steady_state():
    seen = perceived_cues(rest_cues(50, G), DT)
    np.testing.assert_allclose(seen[:, 2], 0.4 * G, rtol=1e-12)  # κ_oto g (eq. 5.10b)
    assert not np.delete(seen, 2, axis=1).any()


def test_neglected_terms_are_the_tangential_acceleration_of_a_roll_acceleration():
    n = 4
    pos, vel, acc = np.zeros((n, 9)), np.zeros((n, 9)), np.zeros((n, 9))
    acc[:, 6] = 0.5  # hexapod roll acceleration [rad/s²] at rest: only ω̇ × r_CRP remains
    terms = neglected_terms(DEFINITION, SimMotion(np.arange(n) * DT, pos, vel, acc))
    expected = np.cross([0.5, 0.0, 0.0], DEFINITION.crp)
    np.testing.assert_allclose(terms, np.tile(expected, (n, 1)), atol=1e-12)
    acc[:] = 0.0
    acc[:, 3] = 2.0  # a pure translation: eq. 5.4 is exact
    assert not neglected_terms(DEFINITION, SimMotion(np.arange(n) * DT, pos, vel, acc)).any()


def test_score_run_of_a_motionless_simulator():
    vehicle = pulse_drive(200)
    zeros = np.zeros((vehicle.n, 9))
    scores = score_run(DEFINITION, vehicle, SimMotion(vehicle.t, zeros, zeros, zeros))
    np.testing.assert_array_equal(scores.cues.physical, scores.cues.physical_rest)
    assert scores.in_limits and not scores.neglected_max.any() and scores.neglected_share == 0
    assert scores.peak_usage["dof"]["position"] == pytest.approx(0.0, abs=1e-12)
