import numpy as np
import pytest
from scipy import linalg

from mca_runtime.exceptions import McaConfigError
from mca_runtime.mpc.model import (
    KIN,
    PredictionModel,
    dof_acceleration,
    dof_position,
    dof_velocity,
    virtual_input_matrix,
)
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import angular_velocity, simplified_specific_force_sample
from mca_runtime.simulator.rotations import cardan_matrix, omega_body_jacobian
from mca_runtime.vestibular.dynamics import state_space
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR

DEFINITION = load_simulator("dim")
G = DEFINITION.gravity


def _direct_input_matrices(angles):
    """B_pred and D_pred of eq. 5.25 assembled block by block from eq. 5.6, 5.13, 5.23-5.24."""
    phi, theta, psi_th, psi_it = angles
    _, b_semi, _, d_semi = state_space(MPC_SEMICIRCULAR)
    _, b_oto, _, d_oto = state_space(MPC_OTOLITH)
    h_j = omega_body_jacobian(phi, theta)
    k3 = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.0]])
    h_r_t = cardan_matrix(phi, theta, psi_th)
    rz = np.array([[np.cos(psi_it), np.sin(psi_it)], [-np.sin(psi_it), np.cos(psi_it)], [0, 0]])
    k2 = np.hstack((h_r_t, h_r_t @ rz))
    b_s = np.zeros((14, 9))
    b_s[0:4, 0:4] = np.eye(4)
    for row, col in ((5, 4), (7, 5), (9, 6), (11, 7), (13, 8)):
        b_s[row, col] = 1.0
    b_pred = np.zeros((26, 9))
    b_pred[0:6, 0:4] = b_semi @ h_j @ k3
    b_pred[6:12, 4:9] = b_oto @ k2
    b_pred[12:, :] = b_s
    d_pred = np.zeros((20, 9))
    d_pred[0:3, 0:4] = d_semi @ h_j @ k3
    d_pred[3:6, 4:9] = d_oto @ k2
    return b_pred, d_pred


def test_virtual_input_factorisation_equals_eq_5_25():
    model = PredictionModel.create(G)
    rng = np.random.default_rng(3)
    for _ in range(5):
        angles = rng.uniform(-0.35, 0.35, 4)
        b_pred, d_pred = _direct_input_matrices(angles)
        m = virtual_input_matrix(angles)
        np.testing.assert_allclose(model.b_virtual @ m, b_pred, atol=1e-14)
        np.testing.assert_allclose(model.d_virtual @ m, d_pred, atol=1e-14)


def test_a_pred_couples_tilt_into_the_otolith_and_euler_discretises():
    model = PredictionModel.create(G)
    a_oto = state_space(MPC_OTOLITH)[0]
    b_oto = state_space(MPC_OTOLITH)[1]
    k1 = np.zeros((3, 14))
    k1[0, 1], k1[1, 0] = -G, G  # eq. 5.22
    np.testing.assert_allclose(model.a_pred[6:12, 6:12], a_oto)
    np.testing.assert_allclose(model.a_pred[6:12, KIN], b_oto @ k1)
    np.testing.assert_allclose(model.a_d, np.eye(26) + 0.01 * model.a_pred)  # eq. 5.32
    np.testing.assert_allclose(model.b_d, 0.01 * model.b_virtual)


def test_model_is_exact_at_the_current_pose():
    """f of the model (K1 d + K2 u + gravity offset) is eq. 5.4 with full gravity; ω is eq. 5.6."""
    model = PredictionModel.create(G)
    rng = np.random.default_rng(7)
    for _ in range(5):
        d, u, u_prev = rng.uniform(-0.3, 0.3, 14), rng.uniform(-2, 2, 9), rng.uniform(-2, 2, 9)
        v = model.virtual_input(d[:4], u)
        f_model = v[3:6] + G * np.array([-d[1], d[0], 0.0])  # + K1 d
        pos, vel = dof_position(d), dof_velocity(d, u)
        acc = dof_acceleration(u, u_prev)
        np.testing.assert_allclose(f_model, simplified_specific_force_sample(DEFINITION, pos, acc),
                                   atol=1e-12)
        np.testing.assert_allclose(v[0:3], angular_velocity(pos, vel), atol=1e-12)


def test_euler_bound_of_eq_5_35():
    eigenvalues = linalg.eigvals(PredictionModel.create(G).a_pred)
    assert min(eigenvalues.real) == pytest.approx(-62.5)  # Fig. 5.4: λ_min = −1/τ_S,oto
    PredictionModel.create(G, dt=0.032)  # T_max of eq. 5.36
    with pytest.raises(McaConfigError, match=r"explicit Euler .* 0.032"):
        PredictionModel.create(G, dt=0.033)


def test_rest_state_is_steady_under_gravity():
    model = PredictionModel.create(G)
    x = model.rest_state()
    x_next, y = model.step(x, np.zeros(9))
    np.testing.assert_allclose(x_next, x, atol=1e-12)
    np.testing.assert_allclose(y[3:6], [0, 0, 0.4 * G], atol=1e-9)  # κ_oto g
