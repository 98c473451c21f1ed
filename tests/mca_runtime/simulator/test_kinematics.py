import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mca_runtime.exceptions import MotionDataError
from mca_runtime.motion import DOF_NAMES, SimMotion
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import (
    angular_velocity,
    crp_position,
    cues,
    cues_sample,
    simplified_specific_force,
    simplified_specific_force_sample,
    specific_force,
)
from mca_runtime.simulator.rotations import cardan_matrix, skew
from tests.mca_runtime.simulator.sim_trajectories import (
    first_derivative,
    second_derivative,
    smooth_trajectory,
)

DIM = load_simulator("dim")
G = DIM.gravity
ZERO = np.zeros(9)
IDX = {name: i for i, name in enumerate(DOF_NAMES)}


def _pose(**values):
    pose = np.zeros(9)
    for name, value in values.items():
        pose[IDX[name]] = value
    return pose


# --- independent reference: eq. 2.12 with scipy rotations, differentiated numerically -------


def _inertial_from_hexapod(pos):
    """I R_H as scipy active rotations (intrinsic z-y'-x'' with ψ_IH = ψ_IT + ψ_TH)."""
    return Rotation.from_euler(
        "ZYX", np.stack([pos[:, 2] + pos[:, 8], pos[:, 7], pos[:, 6]], axis=-1)
    ).as_matrix()


def _reference_crp(definition, pos):
    """I r_I,CRP = I r_IT + I R_T T r_TH + I R_H H r_H,CRP (eq. 2.12), independently."""
    r_it = np.column_stack([pos[:, 0], pos[:, 1], np.zeros(len(pos))])
    r_th = definition.hexapod.neutral_position + pos[:, 3:6]
    i_r_t = Rotation.from_euler("z", pos[:, 2:3]).as_matrix()
    return (
        r_it + np.einsum("nij,nj->ni", i_r_t, r_th) + _inertial_from_hexapod(pos) @ definition.crp
    )


def test_rest_gives_gravity_up_and_no_rotation():
    f, omega = cues_sample(DIM, ZERO, ZERO, ZERO)
    np.testing.assert_array_equal(f, [0.0, 0.0, G])
    np.testing.assert_array_equal(omega, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(
        specific_force(DIM, ZERO[None], ZERO[None], ZERO[None]), [[0, 0, G]]
    )


@pytest.mark.parametrize("theta_deg", [-20.0, -5.0, 3.0, 12.0, 20.0])
def test_constant_pitch_gives_minus_g_sin_theta(theta_deg):
    # eq. 3.6 / 3.8: a held pitch tilts gravity into f_x; yaw of tripod and hexapod do not matter.
    theta = np.radians(theta_deg)
    pos = _pose(hexapod_theta=theta, tripod_psi=0.3, hexapod_psi=-0.2, hexapod_x=0.1)
    f, omega = cues_sample(DIM, pos, ZERO, ZERO)
    np.testing.assert_allclose(f, [-G * np.sin(theta), 0.0, G * np.cos(theta)], atol=1e-12)
    np.testing.assert_allclose(omega, 0.0, atol=0)


@pytest.mark.parametrize(("phi_deg", "theta_deg"), [(10.0, 0.0), (-15.0, 0.0), (8.0, -12.0)])
def test_constant_roll_and_pitch_follow_eq_3_7_and_3_8(phi_deg, theta_deg):
    phi, theta = np.radians(phi_deg), np.radians(theta_deg)
    f = specific_force(
        DIM, _pose(hexapod_phi=phi, hexapod_theta=theta)[None], ZERO[None], ZERO[None]
    )[0]
    expected = [
        -G * np.sin(theta),
        G * np.cos(theta) * np.sin(phi),
        G * np.cos(theta) * np.cos(phi),
    ]
    np.testing.assert_allclose(f, expected, atol=1e-12)


def test_tripod_yaw_rate_gives_centripetal_acceleration_of_offset_crp():
    # Constant tripod yaw rate w, hexapod displaced by (x, y): the CRP circles the tripod axis
    # at radius r = T r_TH + H r_H,CRP (H parallel to T), so f_xy = -w² r_xy (eq. 2.17), and
    # ω = [0, 0, w] (eq. 2.10).
    w, x, y = 1.2, 0.15, -0.1
    pos = _pose(hexapod_x=x, hexapod_y=y)
    vel = _pose(tripod_psi=w)
    f, omega = cues_sample(DIM, pos, vel, ZERO)
    radius = DIM.hexapod.neutral_position + np.array([x, y, 0.0]) + DIM.crp
    np.testing.assert_allclose(f, [-(w**2) * radius[0], -(w**2) * radius[1], G], atol=1e-12)
    np.testing.assert_allclose(omega, [0.0, 0.0, w], atol=1e-15)


def test_tripod_yaw_rate_with_hexapod_velocity_gives_coriolis():
    # ψ̇_IT = w and hexapod velocity ẋ_H = v along T x: Coriolis 2 w v along T y.
    w, v = 0.8, 0.5
    f, _ = cues_sample(DIM, ZERO, _pose(tripod_psi=w, hexapod_x=v), ZERO)
    radius = DIM.hexapod.neutral_position + DIM.crp
    np.testing.assert_allclose(
        f[:2], [-(w**2) * radius[0], 2 * w * v - w**2 * radius[1]], atol=1e-12
    )


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_full_specific_force_equals_second_derivative_of_crp_position(seed):
    # The key check of eq. 2.17: every term at once, on a random smooth 9-DoF trajectory,
    # against d²/dt² of the CRP position of eq. 2.12 (five-point differences), rotated into H.
    trajectory = smooth_trajectory(seed, scale=DIM.dof_limits.position)
    t = np.linspace(0.0, 3.0, 61)
    pos, vel, acc = trajectory.states(t)

    def crp(times):
        return _reference_crp(DIM, trajectory.derivative(times, 0))

    accel_inertial = second_derivative(crp, t, h=1e-3) + np.array([0.0, 0.0, G])
    expected = np.einsum("nji,nj->ni", _inertial_from_hexapod(pos), accel_inertial)
    np.testing.assert_allclose(specific_force(DIM, pos, vel, acc), expected, atol=2e-6)
    # The simplified model (eq. 5.4) misses measurable terms on such a trajectory.
    assert np.max(np.abs(simplified_specific_force(DIM, pos, acc) - expected)) > 0.05


@pytest.mark.parametrize("seed", [4, 5])
def test_angular_velocity_equals_rotation_rate_of_hexapod_frame(seed):
    # H ω~ = I R_Hᵀ d(I R_H)/dt; eq. 2.10 with the tripod yaw rate added to ψ̇_TH.
    trajectory = smooth_trajectory(seed, scale=DIM.dof_limits.position)
    t = np.linspace(0.0, 2.0, 41)
    pos, vel, _ = trajectory.states(t)

    def rotation(times):
        return _inertial_from_hexapod(trajectory.derivative(times, 0))

    omega_tilde = np.swapaxes(rotation(t), 1, 2) @ first_derivative(rotation, t, h=1e-4)
    np.testing.assert_allclose(skew(angular_velocity(pos, vel)), omega_tilde, atol=1e-9)


def test_simplified_specific_force_is_eq_5_4_and_full_minus_eq_5_5():
    rng = np.random.default_rng(7)
    pos = rng.uniform(-1, 1, (30, 9)) * DIM.dof_limits.position
    vel = rng.uniform(-1, 1, (30, 9)) * DIM.dof_limits.velocity
    acc = rng.uniform(-1, 1, (30, 9)) * DIM.dof_limits.acceleration
    h_r_t = cardan_matrix(pos[:, 6], pos[:, 7], pos[:, 8])
    h_r_i = cardan_matrix(pos[:, 6], pos[:, 7], pos[:, 2] + pos[:, 8])
    r_it_dd = np.column_stack([acc[:, 0], acc[:, 1], np.zeros(30)])
    eq_5_4 = np.einsum("nij,nj->ni", h_r_i, r_it_dd + np.array([0, 0, G])) + np.einsum(
        "nij,nj->ni", h_r_t, acc[:, 3:6]
    )
    simplified = simplified_specific_force(DIM, pos, acc)
    np.testing.assert_allclose(simplified, eq_5_4, atol=1e-12)
    # eq. 5.5, the neglected terms, from its own formula.
    w = np.column_stack([np.zeros((30, 2)), vel[:, 2]])
    w_dot = np.column_stack([np.zeros((30, 2)), acc[:, 2]])
    r_th = DIM.hexapod.neutral_position + pos[:, 3:6]
    omega = angular_velocity(pos, vel)
    omega_dot = (
        angular_velocity(pos + 1e-6 * vel, vel + 1e-6 * acc)
        - angular_velocity(pos - 1e-6 * vel, vel - 1e-6 * acc)
    ) / 2e-6
    tripod_terms = (
        2 * np.cross(w, vel[:, 3:6]) + np.cross(w_dot, r_th) + np.cross(w, np.cross(w, r_th))
    )
    eq_5_5 = (
        np.einsum("nij,nj->ni", h_r_t, tripod_terms)
        + np.cross(omega_dot, DIM.crp)
        + np.cross(omega, np.cross(omega, DIM.crp))
    )
    np.testing.assert_allclose(specific_force(DIM, pos, vel, acc) - simplified, eq_5_5, atol=1e-6)


def test_per_sample_path_equals_batch_path():
    rng = np.random.default_rng(11)
    pos = rng.uniform(-1, 1, (50, 9)) * DIM.dof_limits.position
    vel = rng.uniform(-1, 1, (50, 9)) * DIM.dof_limits.velocity
    acc = rng.uniform(-1, 1, (50, 9)) * DIM.dof_limits.acceleration
    f, omega = specific_force(DIM, pos, vel, acc), angular_velocity(pos, vel)
    f_simple = simplified_specific_force(DIM, pos, acc)
    for k in range(50):
        f_k, omega_k = cues_sample(DIM, pos[k], vel[k].tolist(), tuple(acc[k]))
        np.testing.assert_allclose(f_k, f[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(omega_k, omega[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            simplified_specific_force_sample(DIM, pos[k], acc[k]), f_simple[k], rtol=0, atol=1e-12
        )


def test_cues_of_a_sim_motion_and_crp_position():
    trajectory = smooth_trajectory(9, scale=DIM.dof_limits.position)
    t = np.arange(20) * 0.01
    motion = SimMotion(t, *trajectory.states(t))
    result = cues(DIM, motion)
    np.testing.assert_array_equal(result.t, t)
    np.testing.assert_allclose(result.f, specific_force(DIM, motion.pos, motion.vel, motion.acc))
    np.testing.assert_allclose(result.omega, angular_velocity(motion.pos, motion.vel))
    np.testing.assert_allclose(
        crp_position(DIM, motion.pos), _reference_crp(DIM, motion.pos), atol=1e-14
    )
    np.testing.assert_allclose(
        crp_position(DIM, ZERO), DIM.hexapod.neutral_position + DIM.crp, atol=1e-15
    )


def test_bad_shapes_are_reported():
    with pytest.raises(
        MotionDataError, match=r"pos: expected an array of shape \(N, 9\), got \(4, 8\)"
    ):
        specific_force(DIM, np.zeros((4, 8)), np.zeros((4, 9)), np.zeros((4, 9)))
    with pytest.raises(MotionDataError, match="vel: expected 9 numbers"):
        cues_sample(DIM, ZERO, [0.0] * 8, ZERO)
    with pytest.raises(MotionDataError, match=r"one shape, got pos \(3, 9\), vel \(2, 9\)"):
        specific_force(DIM, np.zeros((3, 9)), np.zeros((2, 9)), np.zeros((3, 9)))
    with pytest.raises(MotionDataError, match="acc: non-finite"):
        specific_force(DIM, ZERO, ZERO, np.full(9, np.nan))
