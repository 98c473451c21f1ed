"""Cardan rotations and angular-velocity Jacobians (thesis eq. 2.1-2.2, 2.7-2.8, appendix A).

The Cardan sequence z-y-x (ψ, θ, φ) of ISO 8855 maps inertial coordinates into body
coordinates: ``_N r = R(β) _I r`` with ``R(β) = Rx(φ) Ry(θ) Rz(ψ)`` (eq. 2.1, A.2). Its
transpose maps body into inertial coordinates. Every function accepts scalars or arrays of
angles and broadcasts over leading axes: an input of shape (N,) gives matrices (N, 3, 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "cardan_matrix",
    "omega_body_jacobian",
    "omega_inertial_jacobian",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
]


def _frame(c: np.ndarray) -> np.ndarray:
    return np.zeros((*c.shape, 3, 3))


def rot_x(phi: ArrayLike) -> np.ndarray:
    """Elementary rotation Rx(φ) of eq. 2.2 (passive: coordinates into the rotated frame).

    Parameters
    ----------
    phi : array_like
        Roll angle(s) [rad].

    Returns
    -------
    numpy.ndarray
        Shape ``(*phi.shape, 3, 3)``.
    """
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    m = _frame(c)
    m[..., 0, 0] = 1.0
    m[..., 1, 1], m[..., 1, 2] = c, s
    m[..., 2, 1], m[..., 2, 2] = -s, c
    return m


def rot_y(theta: ArrayLike) -> np.ndarray:
    """Elementary rotation Ry(θ) of eq. 2.2; θ [rad]; shape ``(*theta.shape, 3, 3)``."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    m = _frame(c)
    m[..., 0, 0], m[..., 0, 2] = c, -s
    m[..., 1, 1] = 1.0
    m[..., 2, 0], m[..., 2, 2] = s, c
    return m


def rot_z(psi: ArrayLike) -> np.ndarray:
    """Elementary rotation Rz(ψ) of eq. 2.2 / 2.7; ψ [rad]; shape ``(*psi.shape, 3, 3)``."""
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    m = _frame(c)
    m[..., 0, 0], m[..., 0, 1] = c, s
    m[..., 1, 0], m[..., 1, 1] = -s, c
    m[..., 2, 2] = 1.0
    return m


def cardan_matrix(phi: ArrayLike, theta: ArrayLike, psi: ArrayLike) -> np.ndarray:
    """Cardan rotation ``_N R_I = Rx(φ) Ry(θ) Rz(ψ)`` (eq. 2.1, A.4).

    Maps inertial (parent-frame) coordinates into body coordinates; the transpose maps body
    coordinates into the parent frame (eq. A.6).

    Parameters
    ----------
    phi, theta, psi : array_like
        Roll, pitch, yaw [rad]; broadcast against each other.

    Returns
    -------
    numpy.ndarray
        Shape ``(*broadcast_shape, 3, 3)``.
    """
    phi, theta, psi = np.broadcast_arrays(
        np.asarray(phi, float), np.asarray(theta, float), np.asarray(psi, float)
    )
    return rot_x(phi) @ rot_y(theta) @ rot_z(psi)


def omega_body_jacobian(phi: ArrayLike, theta: ArrayLike) -> np.ndarray:
    """Jacobian ``_N J_ω`` mapping Cardan rates to body angular velocity (eq. A.14, 2.10, 5.6).

    ``_N ω = J(φ, θ) [φ̇, θ̇, ψ̇]ᵀ`` with
    ``J = [[1, 0, -sθ], [0, cφ, cθ sφ], [0, -sφ, cθ cφ]]``.

    Parameters
    ----------
    phi, theta : array_like
        Roll and pitch [rad].

    Returns
    -------
    numpy.ndarray
        Shape ``(*broadcast_shape, 3, 3)``.
    """
    phi, theta = np.broadcast_arrays(np.asarray(phi, float), np.asarray(theta, float))
    cphi, sphi, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    m = _frame(cphi)
    m[..., 0, 0], m[..., 0, 2] = 1.0, -sth
    m[..., 1, 1], m[..., 1, 2] = cphi, cth * sphi
    m[..., 2, 1], m[..., 2, 2] = -sphi, cth * cphi
    return m


def omega_inertial_jacobian(theta: ArrayLike, psi: ArrayLike) -> np.ndarray:
    """Jacobian ``_I J_ω`` mapping Cardan rates to angular velocity in the parent frame (eq. A.18).

    ``_I ω = J(θ, ψ) [φ̇, θ̇, ψ̇]ᵀ`` with
    ``J = [[cψ cθ, -sψ, 0], [sψ cθ, cψ, 0], [-sθ, 0, 1]]``.
    """
    theta, psi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(psi, float))
    cth, sth, cpsi, spsi = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    m = _frame(cth)
    m[..., 0, 0], m[..., 0, 1] = cpsi * cth, -spsi
    m[..., 1, 0], m[..., 1, 1] = spsi * cth, cpsi
    m[..., 2, 0], m[..., 2, 2] = -sth, 1.0
    return m


def skew(v: ArrayLike) -> np.ndarray:
    """Tilde operator: ``skew(a) @ b == cross(a, b)`` (eq. 2.6); shape ``(*v.shape[:-1], 3, 3)``."""
    v = np.asarray(v, dtype=float)
    m = np.zeros((*v.shape[:-1], 3, 3))
    m[..., 0, 1], m[..., 0, 2] = -v[..., 2], v[..., 1]
    m[..., 1, 0], m[..., 1, 2] = v[..., 2], -v[..., 0]
    m[..., 2, 0], m[..., 2, 1] = -v[..., 1], v[..., 0]
    return m
