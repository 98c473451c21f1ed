import math

import numpy as np
import pytest

from mca_runtime.motion import DOF_NAMES
from mca_runtime.simulator.actuators import actuator_lengths, actuator_sample, actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.workspace import LEVELS, check_sample, check_workspace

DIM = load_simulator("dim")
LIMITS = DIM.dof_limits
IDX = {name: i for i, name in enumerate(DOF_NAMES)}


def _trajectory(n=10):
    """A quiet trajectory: small motion well within every limit."""
    rng = np.random.default_rng(3)
    return tuple(
        0.2 * rng.uniform(-1, 1, (n, 9)) * level
        for level in (LIMITS.position, LIMITS.velocity, LIMITS.acceleration)
    )


def test_quiet_trajectory_is_within_limits_and_usage_matches_definition():
    pos, vel, acc = _trajectory()
    check = check_workspace(DIM, pos, vel, acc)
    assert check.all_in_limits and check.first_violation is None
    np.testing.assert_allclose(check.dof_usage[:, 0], np.abs(pos) / LIMITS.position)
    np.testing.assert_allclose(check.dof_usage[:, 2], np.abs(acc) / LIMITS.acceleration)
    lengths = actuator_lengths(DIM, pos)
    np.testing.assert_allclose(
        check.actuator_usage[:, 0, 3:],
        np.abs(lengths[:, 3:] - DIM.hexapod.mid_stroke) / DIM.hexapod.half_stroke,
    )
    peaks = check.peak_usage()
    assert peaks["hexapod_theta.velocity"] == pytest.approx(
        np.max(np.abs(vel[:, 7])) / LIMITS.velocity[7]
    )
    assert len(peaks) == 2 * 3 * 9 and "hexapod.legs[5].acceleration" in peaks


def test_constructed_violations_are_flagged_exactly():
    pos, vel, acc = _trajectory()
    pos[3], vel[3], acc[3] = 0.0, 0.0, 0.0
    pos[3, IDX["hexapod_theta"]] = np.radians(-21.0)  # DoF position beyond ±20°
    vel[5, IDX["tripod_x"]] = -1.8  # DoF velocity beyond 1.7 m/s
    # Sample 7: every hexapod DoF at +95 % of its limit: each DoF is within Table 2.2, the
    # combination is beyond a leg's stroke.
    pos[7, 3:] = 0.95 * LIMITS.position[3:]
    vel[7], acc[7] = 0.0, 0.0
    # Sample 8: tripod DoF accelerations at 90 % together exceed an actuator's acceleration.
    acc[8, :3] = 0.9 * LIMITS.acceleration[:3]
    check = check_workspace(DIM, pos, vel, acc)
    assert np.flatnonzero(~check.in_limits).tolist() == [3, 5, 7, 8]
    first = check.first_violation
    assert (first.sample, first.subject, first.level) == (3, "hexapod_theta", "position")
    assert first.value == pytest.approx(np.radians(-21.0))
    assert first.limit == pytest.approx(np.radians(-20.0))
    assert first.usage == pytest.approx(21.0 / 20.0)
    assert str(first).startswith("sample 3: hexapod_theta position -21 ° below the minimum -20 °")
    assert check.dof_usage[5, 1, IDX["tripod_x"]] == pytest.approx(1.8 / 1.7)
    assert np.all(check.dof_usage[7] <= 0.95 + 1e-12)
    assert check.actuator_usage[7, 0, 3:].max() > 1.0
    assert check.actuator_usage[8, 2, :3].max() > 1.0 and check.dof_usage[8].max() <= 0.9 + 1e-12


def test_value_exactly_at_a_limit_is_within_and_just_beyond_is_not():
    pos, vel, acc = (np.zeros((3, 9)) for _ in range(3))
    pos[0, IDX["tripod_psi"]] = LIMITS.position[IDX["tripod_psi"]]
    pos[1, IDX["tripod_psi"]] = -LIMITS.position[IDX["tripod_psi"]] * (1 + 1e-6)
    check = check_workspace(DIM, pos, vel, acc)
    assert check.in_limits.tolist() == [True, False, True]
    assert check.first_violation.limit == -LIMITS.position[IDX["tripod_psi"]]
    assert "below the minimum -25 °" in str(check.first_violation)


def test_actuator_stroke_violation_names_the_leg_and_bound():
    pos = np.zeros((1, 9))
    pos[0, 3:] = LIMITS.position[3:]  # hexapod corner: beyond the stroke
    check = check_workspace(DIM, pos, np.zeros((1, 9)), np.zeros((1, 9)))
    first = check.first_violation
    leg = DIM.actuator_labels.index(first.subject)
    length = actuator_lengths(DIM, pos)[0, leg]
    assert first.subject.startswith("hexapod.legs[") and first.level == "position"
    assert first.value == pytest.approx(length)
    assert first.limit in (DIM.hexapod.length_min, DIM.hexapod.length_max)
    assert " length " in str(first) and " m " in str(first)


def test_per_sample_check_equals_batch_check():
    pos, vel, acc = _trajectory(40)
    pos[::3] *= 4.5  # many samples out of limits, some not
    vel[1::4] *= 5.5
    check = check_workspace(DIM, pos, vel, acc)
    assert 0 < np.count_nonzero(check.in_limits) < 40
    states = actuator_states(DIM, pos, vel, acc)
    for k in range(40):
        sample = check_sample(
            DIM, pos[k], vel[k], acc[k], actuator_sample(DIM, pos[k], vel[k], acc[k])
        )
        assert sample.in_limits == check.in_limits[k]
        peak = max(check.dof_usage[k].max(), check.actuator_usage[k].max())
        assert sample.peak_usage == pytest.approx(peak, abs=1e-12)
        if not sample.in_limits:
            one = check_workspace(DIM, pos[k : k + 1], vel[k : k + 1], acc[k : k + 1])
            assert (sample.violation.subject, sample.violation.level) == (
                one.first_violation.subject,
                one.first_violation.level,
            )
        assert check_sample(DIM, pos[k], vel[k], acc[k], states.sample(k)) == sample


def test_nan_is_never_within_limits():
    zero = [0.0] * 9
    states = actuator_sample(DIM, zero, zero, zero)
    bad = states._replace(hexapod_vel=(0.0, math.nan, 0.0, 0.0, 0.0, 0.0))
    result = check_sample(DIM, zero, zero, zero, bad)
    assert not result.in_limits
    assert result.violation.subject == "hexapod.legs[1]" and result.violation.level == "velocity"
    assert LEVELS == ("position", "velocity", "acceleration")
