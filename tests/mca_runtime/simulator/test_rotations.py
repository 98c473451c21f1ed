import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mca_runtime.simulator.rotations import (
    cardan_matrix,
    omega_body_jacobian,
    omega_inertial_jacobian,
    skew,
)

ANGLES = np.random.default_rng(1).uniform(-0.6, 0.6, size=(20, 3))


def test_cardan_matrix_matches_scipy_intrinsic_zyx():
    # Active rotation body->inertial is intrinsic z-y'-x'' (ψ, θ, φ); ours is its transpose.
    for phi, theta, psi in ANGLES:
        active = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
        np.testing.assert_allclose(cardan_matrix(phi, theta, psi), active.T, atol=1e-14)


def test_cardan_matrix_appendix_a4_elements():
    phi, theta, psi = 0.3, -0.2, 0.7
    c, s = np.cos, np.sin
    expected = np.array(
        [
            [c(psi) * c(theta), c(theta) * s(psi), -s(theta)],
            [
                c(psi) * s(phi) * s(theta) - c(phi) * s(psi),
                c(phi) * c(psi) + s(phi) * s(psi) * s(theta),
                c(theta) * s(phi),
            ],
            [
                s(phi) * s(psi) + c(phi) * c(psi) * s(theta),
                c(phi) * s(psi) * s(theta) - c(psi) * s(phi),
                c(phi) * c(theta),
            ],
        ]
    )
    np.testing.assert_allclose(cardan_matrix(phi, theta, psi), expected, atol=1e-15)


@pytest.mark.parametrize("jacobian_frame", ["body", "inertial"])
def test_angular_velocity_jacobians_match_finite_difference_of_rotation(jacobian_frame):
    # ω~ = R_IN^T dR_IN/dt (body) or dR_IN/dt R_IN^T (inertial), R_IN = cardan_matrix^T.
    rng = np.random.default_rng(2)
    h = 1e-6
    for beta in ANGLES:
        rates = rng.normal(size=3)
        r_minus = cardan_matrix(*(beta - h * rates)).T
        r_plus = cardan_matrix(*(beta + h * rates)).T
        r_dot = (r_plus - r_minus) / (2 * h)
        r = cardan_matrix(*beta).T
        if jacobian_frame == "body":
            w_tilde = r.T @ r_dot
            omega = omega_body_jacobian(beta[0], beta[1]) @ rates
        else:
            w_tilde = r_dot @ r.T
            omega = omega_inertial_jacobian(beta[1], beta[2]) @ rates
        np.testing.assert_allclose(w_tilde, skew(omega), atol=1e-8)


def test_vectorised_shapes():
    assert cardan_matrix(ANGLES[:, 0], ANGLES[:, 1], ANGLES[:, 2]).shape == (20, 3, 3)
    assert skew(ANGLES).shape == (20, 3, 3)
    np.testing.assert_allclose(skew(ANGLES[0]) @ ANGLES[1], np.cross(ANGLES[0], ANGLES[1]))
