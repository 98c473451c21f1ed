import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mca_runtime.exceptions import DirectKinematicsError
from mca_runtime.simulator.actuators import (
    ActuatorSample,
    ActuatorStates,
    actuator_lengths,
    actuator_sample,
    actuator_states,
    direct_kinematics,
    dof_jacobian,
    dof_jacobian_sample,
    twist_jacobians,
)
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.rotations import omega_inertial_jacobian
from tests.mca_runtime.simulator.sim_trajectories import (
    first_derivative,
    second_derivative,
    smooth_trajectory,
)

DIM = load_simulator("dim")
LIMITS = DIM.dof_limits


def _random(seed, n, fraction=1.0):
    rng = np.random.default_rng(seed)
    return tuple(
        fraction * rng.uniform(-1, 1, (n, 9)) * level
        for level in (LIMITS.position, LIMITS.velocity, LIMITS.acceleration)
    )


def _reference_lengths(definition, pos):
    """Eq. 4.3 (tripod) and eq. 4.2 (hexapod, chain through the CRP), with scipy rotations."""
    tripod, hexapod = definition.tripod, definition.hexapod
    i_r_t = Rotation.from_euler("z", pos[:, 2:3]).as_matrix()
    r_it = np.column_stack([pos[:, 0], pos[:, 1], np.zeros(len(pos))])
    legs_t = -tripod.lower + r_it[:, None] + np.einsum("nij,kj->nki", i_r_t, tripod.upper)
    t_r_h = Rotation.from_euler("ZYX", pos[:, [8, 7, 6]]).as_matrix()
    crp = definition.crp
    t_r_crp = hexapod.neutral_position + pos[:, 3:6] + t_r_h @ crp
    legs_h = (
        -hexapod.lower + t_r_crp[:, None] + np.einsum("nij,kj->nki", t_r_h, hexapod.upper - crp)
    )
    return np.concatenate([np.linalg.norm(legs_t, axis=-1), np.linalg.norm(legs_h, axis=-1)], 1)


def test_neutral_lengths_and_reference_inverse_kinematics():
    np.testing.assert_allclose(
        actuator_lengths(DIM, np.zeros(9)),
        np.concatenate([DIM.tripod.neutral_lengths, DIM.hexapod.neutral_lengths]),
        atol=1e-15,
    )
    pos, _, _ = _random(0, 200)
    np.testing.assert_allclose(actuator_lengths(DIM, pos), _reference_lengths(DIM, pos), atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_velocity_and_acceleration_equal_finite_differences_of_lengths(seed):
    # Eq. 2.28 and the exact second derivative of eq. 2.22 (eq. 2.29) on a smooth trajectory.
    trajectory = smooth_trajectory(seed, scale=LIMITS.position)
    t = np.linspace(0.0, 3.0, 61)
    states = actuator_states(DIM, *trajectory.states(t))

    def lengths(times):
        return actuator_lengths(DIM, trajectory.derivative(times, 0))

    np.testing.assert_allclose(states.length, lengths(t), atol=1e-15)
    np.testing.assert_allclose(states.vel, first_derivative(lengths, t, h=1e-3), atol=1e-8)
    np.testing.assert_allclose(states.acc, second_derivative(lengths, t, h=1e-3), atol=2e-6)
    assert np.max(np.abs(states.acc)) > 1.0  # the trajectory moves the actuators


def test_per_sample_path_equals_batch_path():
    pos, vel, acc = _random(3, 40)
    states = actuator_states(DIM, pos, vel, acc)
    jacobian = dof_jacobian(DIM, pos)
    for k in range(40):
        sample = actuator_sample(DIM, pos[k], vel[k], acc[k])
        assert isinstance(sample, ActuatorSample)
        for field in ActuatorSample._fields:
            np.testing.assert_allclose(
                getattr(sample, field), getattr(states, field)[k], rtol=0, atol=1e-12
            )
        np.testing.assert_allclose(dof_jacobian_sample(DIM, pos[k]), jacobian[k], atol=1e-13)
    restacked = ActuatorStates.from_samples([states.sample(k) for k in range(40)])
    np.testing.assert_array_equal(restacked.length, states.length)
    np.testing.assert_array_equal(restacked.hexapod_acc, states.hexapod_acc)
    assert len(restacked) == 40 and restacked.tripod_vel.shape == (40, 3)


def test_dof_jacobian_equals_finite_differences_and_maps_dof_rates():
    pos, vel, _ = _random(4, 25)
    jacobian = dof_jacobian(DIM, pos)
    h = 1e-6
    numeric = np.stack(
        [
            (actuator_lengths(DIM, pos + h * e) - actuator_lengths(DIM, pos - h * e)) / (2 * h)
            for e in np.eye(9)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(jacobian, numeric, atol=1e-8)
    assert np.all(jacobian[:, :3, 3:] == 0) and np.all(jacobian[:, 3:, :3] == 0)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", jacobian, vel),
        actuator_states(DIM, pos, vel, 0 * vel).vel,
        atol=1e-12,
    )


@pytest.mark.parametrize("point", ["origin", "crp"])
def test_twist_jacobians_map_platform_twists(point):
    # Eq. 2.28: q̇ = J [ṙ; ω] with ω the platform rate relative to its base, in the base frame.
    pos, vel, _ = _random(5, 25)
    expected = actuator_states(DIM, pos, vel, 0 * vel).vel
    tripod, hexapod = twist_jacobians(DIM, pos, hexapod_point=point)
    twist_t = np.column_stack([vel[:, 0], vel[:, 1], np.zeros((25, 3)), vel[:, 2]])
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", tripod, twist_t), expected[:, :3], atol=1e-12
    )
    omega = np.einsum("nij,nj->ni", omega_inertial_jacobian(pos[:, 7], pos[:, 8]), vel[:, 6:9])
    r_dot = vel[:, 3:6]
    if point == "crp":  # ṙ_CRP = ṙ_TH + ω × (T R_H H r_H,CRP)
        t_r_h = Rotation.from_euler("ZYX", pos[:, [8, 7, 6]]).as_matrix()
        r_dot = r_dot + np.cross(omega, t_r_h @ DIM.crp)
    twist_h = np.column_stack([r_dot, omega])
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", hexapod, twist_h), expected[:, 3:], atol=1e-12
    )
    with pytest.raises(ValueError, match="hexapod_point"):
        twist_jacobians(DIM, pos, hexapod_point="head")


def test_direct_kinematics_inverts_inverse_kinematics():
    pos, _, _ = _random(6, 300)
    recovered = direct_kinematics(DIM, actuator_lengths(DIM, pos))
    np.testing.assert_allclose(recovered, pos, atol=1e-9)
    one = direct_kinematics(DIM, actuator_lengths(DIM, pos[0]), initial=pos[0] * 0.9)
    np.testing.assert_allclose(one, pos[0], atol=1e-9)


def test_direct_kinematics_reports_unreachable_lengths():
    lengths = actuator_lengths(DIM, np.zeros(9))
    lengths[0] = 10.0  # 7 m longer than at neutral: no planar pose fits the other two
    with pytest.raises(DirectKinematicsError, match="direct kinematics"):
        direct_kinematics(DIM, lengths, max_iterations=30)
    with pytest.raises(DirectKinematicsError, match=r"did not converge at sample 0: residual"):
        direct_kinematics(DIM, actuator_lengths(DIM, _random(7, 1)[0]), max_iterations=1)
