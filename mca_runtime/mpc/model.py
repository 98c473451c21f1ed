"""Linearised prediction model of the MPC motion cueing algorithm (thesis ch. 5.3, 5.5).

The model joins the simulator kinematics and the vestibular system into one linear state
space (eq. 5.25) and discretises it with explicit Euler (eq. 5.32):

* kinematic states ``d_S`` (eq. 5.8, 14) integrate the inputs ``u_S`` (eq. 5.3, 9): Cardan
  rates of the hexapod and the tripod yaw rate, translational accelerations of hexapod (in T)
  and tripod (in I) — :data:`STATE_NAMES`, :data:`INPUT_NAMES`;
* the simulator's angular velocity ``ω_S = H J K3 u_rot`` and simplified specific force
  ``f_S = K1 d_S + K2 u_trans`` (eq. 5.21-5.24, eq. 5.4 without the rotational terms) drive
  the semicircular and otolith models of eq. 5.10-5.19 (Telban defaults, from
  :mod:`mca_runtime.vestibular.models`);
* outputs ``Y_S = [ŷ_S; d_S]``: the perceived ``[ω̂; f̂]`` (eq. 5.11) and the states.

**Virtual inputs.** ``B_pred`` and ``D_pred`` of eq. 5.25 are the only angle-dependent parts,
and they factor as ``B_pred = B̄ M(β)``, ``D_pred = D̄ M(β)`` with constant ``B̄``, ``D̄`` and a
small ``M(β)`` (15 × 9): rows 0-2 ``H J K3`` (angular velocity), rows 3-5 ``K2`` (specific
force of the accelerations), rows 6-14 the identity (the kinematic integrators read ``u_S``
itself). With the virtual input ``v = M u`` the prediction is a constant linear system, so
all prediction matrices are built once (:mod:`mca_runtime.mpc.qp`); per step only ``M`` and
the actuator Jacobian change.

**Re-linearisation of gravity.** Eq. 5.20 linearises ``H g(φ, θ) = g[−sθ, cθ sφ, cφ cθ]`` at
zero angles (``K1``). ``A_pred`` keeps that constant slope, and the linearisation error at
the current angles, ``c = H g(β0) − K1 d_S(β0)``, is added to the specific force as a
constant over the horizon (it rides on the virtual input: ``v = M u + [0; c; 0]``). The model
is then exact at the current pose — the specific force of eq. 5.4 including the full gravity
vector, so the reference keeps ``f_z ≈ g`` too — and its tilt slope is the small-angle one.
``M`` is likewise evaluated at the current angles and held over the horizon (ch. 5.3.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import SAMPLE_TIME
from mca_runtime.vestibular.dynamics import state_space
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR, VestibularModel

__all__ = [
    "INPUT_NAMES",
    "N_INPUT",
    "N_OUTPUT",
    "N_PERCEIVED",
    "N_STATE",
    "N_VIRTUAL",
    "PERCEIVED_NAMES",
    "STATE_NAMES",
    "PredictionModel",
    "dof_acceleration",
    "dof_position",
    "dof_velocity",
    "gravity_offset",
    "input_matrices",
    "virtual_input_matrix",
]

STATE_NAMES: tuple[str, ...] = (
    "hexapod_phi", "hexapod_theta", "hexapod_psi", "tripod_psi",
    "hexapod_x", "hexapod_x_dot", "hexapod_y", "hexapod_y_dot", "hexapod_z", "hexapod_z_dot",
    "tripod_x", "tripod_x_dot", "tripod_y", "tripod_y_dot",
)
"""The kinematic states ``d_S`` of eq. 5.8 [rad, m, m/s]."""
INPUT_NAMES: tuple[str, ...] = (
    "hexapod_phi_dot", "hexapod_theta_dot", "hexapod_psi_dot", "tripod_psi_dot",
    "hexapod_x_ddot", "hexapod_y_ddot", "hexapod_z_ddot", "tripod_x_ddot", "tripod_y_ddot",
)
"""The inputs ``u_S`` of eq. 5.3 [rad/s, m/s²]."""
PERCEIVED_NAMES: tuple[str, ...] = ("omega_x", "omega_y", "omega_z", "f_x", "f_y", "f_z")
"""The perceived outputs ``ŷ = [ω̂; f̂]`` of eq. 5.11 [rad/s, m/s²]."""

N_KIN = len(STATE_NAMES)
N_INPUT = len(INPUT_NAMES)
N_PERCEIVED = len(PERCEIVED_NAMES)
N_VESTIBULAR = 12
"""Vestibular states: 3 axes × 2 (semicircular), then 3 axes × 2 (otolith)."""
N_STATE = N_VESTIBULAR + N_KIN
N_OUTPUT = N_PERCEIVED + N_KIN
N_VIRTUAL = 6 + N_INPUT
"""Virtual inputs ``v = [ω_S (3); f_S from accelerations + gravity offset (3); u_S (9)]``."""
KIN = slice(N_VESTIBULAR, N_STATE)
"""Index of ``d_S`` in the model state ``x_S = [x_semi; x_oto; d_S]``."""

# DoF vectors (order DOF_NAMES: tripod x, y, ψ; hexapod x, y, z, φ, θ, ψ) from d_S and u_S.
_POS_FROM_STATE = (10, 12, 3, 4, 6, 8, 0, 1, 2)
_TRANSLATIONAL_DOFS = (0, 1, 3, 4, 5)
_ANGULAR_DOFS = (2, 6, 7, 8)
_VEL_FROM_STATE = {0: 11, 1: 13, 3: 5, 4: 7, 5: 9}
_RATE_FROM_INPUT = {2: 3, 6: 0, 7: 1, 8: 2}
_ACC_FROM_INPUT = {0: 7, 1: 8, 3: 4, 4: 5, 5: 6}


def _selection(rows: int, cols: int, pairs: dict[int, int]) -> np.ndarray:
    matrix = np.zeros((rows, cols))
    for row, col in pairs.items():
        matrix[row, col] = 1.0
    return matrix


DOF_POSITION_FROM_STATE = _selection(9, N_KIN, dict(enumerate(_POS_FROM_STATE)))
"""(9, 14): DoF positions ``w_S`` (eq. 5.56-5.57) from ``d_S``."""
DOF_VELOCITY_FROM_STATE = _selection(9, N_KIN, _VEL_FROM_STATE)
"""(9, 14): translational DoF velocities from ``d_S`` (eq. 5.60-5.61)."""
DOF_VELOCITY_FROM_INPUT = _selection(9, N_INPUT, _RATE_FROM_INPUT)
"""(9, 9): angular DoF velocities (Cardan rates) from ``u_S`` (eq. 5.60-5.61)."""
DOF_ACCELERATION_FROM_INPUT = _selection(9, N_INPUT, _ACC_FROM_INPUT)
"""(9, 9): translational DoF accelerations from ``u_S``."""
TRANSLATIONAL_DOFS = _TRANSLATIONAL_DOFS
"""DoF indices with a velocity state (tripod x, y; hexapod x, y, z)."""
ANGULAR_DOFS = _ANGULAR_DOFS
"""DoF indices driven by a rate input (tripod ψ; hexapod φ, θ, ψ)."""


def dof_position(d: np.ndarray) -> np.ndarray:
    """DoF positions (order ``DOF_NAMES``) of the kinematic state ``d_S`` [m, rad]."""
    return d[list(_POS_FROM_STATE)]


def dof_velocity(d: np.ndarray, u: np.ndarray) -> np.ndarray:
    """DoF velocities: translational from ``d_S``, Cardan rates from ``u_S`` [m/s, rad/s]."""
    return DOF_VELOCITY_FROM_STATE @ d + DOF_VELOCITY_FROM_INPUT @ u


def dof_acceleration(u: np.ndarray, u_prev: np.ndarray, dt: float = SAMPLE_TIME) -> np.ndarray:
    """DoF accelerations: translational ``u_S``, angular ``(u − u_prev)/T`` [m/s², rad/s²].

    The angular acceleration of a command is the backward difference of the commanded rates:
    the only causal choice, and the one the Δu_S bounds of eq. 5.68 limit.
    """
    return DOF_ACCELERATION_FROM_INPUT @ u + (DOF_VELOCITY_FROM_INPUT @ (u - u_prev)) / dt


def _trig(angles) -> tuple[float, ...]:
    phi, theta, psi_th, psi_it = (float(a) for a in angles[:4])
    return (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), psi_th, psi_it)


def _cardan(cphi, sphi, cth, sth, psi) -> np.ndarray:
    """``Rx(φ) Ry(θ) Rz(ψ)`` (eq. 2.1) as a (3, 3) array."""
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        (
            (cpsi * cth, cth * spsi, -sth),
            (cpsi * sphi * sth - cphi * spsi, cphi * cpsi + sphi * spsi * sth, cth * sphi),
            (sphi * spsi + cphi * cpsi * sth, cphi * spsi * sth - cpsi * sphi, cphi * cth),
        )
    )


def input_matrices(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H J K3`` (3 × 4) and ``K2 = [H R_T, H R_I*]`` (3 × 5) at the angles (eq. 5.6, 5.23).

    Parameters
    ----------
    angles : numpy.ndarray
        ``[φ_TH, θ_TH, ψ_TH, ψ_IT]`` (the first four states of ``d_S``) [rad].
    """
    cphi, sphi, cth, sth, psi_th, psi_it = _trig(angles)
    h_j = np.array(((1.0, 0.0, -sth), (0.0, cphi, cth * sphi), (0.0, -sphi, cth * cphi)))
    h_j_k3 = np.column_stack((h_j, h_j[:, 2]))  # K3 adds ψ̇_IT to ψ̇_TH (eq. 5.24)
    h_r_t = _cardan(cphi, sphi, cth, sth, psi_th)  # eq. 2.8
    h_r_i = _cardan(cphi, sphi, cth, sth, psi_th + psi_it)  # H R_T T R_I
    return h_j_k3, np.column_stack((h_r_t, h_r_i[:, :2]))  # H R_I* = H R_T Rz(ψ_IT)[:, :2]


def virtual_input_matrix(angles: np.ndarray) -> np.ndarray:
    """``M(β)`` (15 × 9): ``v = M u_S``, so that ``B_pred = B̄ M`` and ``D_pred = D̄ M``.

    Rows 0-2 are ``H J K3`` (on the four rates), rows 3-5 ``K2`` (on the five accelerations),
    rows 6-14 the identity.
    """
    h_j_k3, k2 = input_matrices(angles)
    matrix = np.zeros((N_VIRTUAL, N_INPUT))
    matrix[0:3, 0:4] = h_j_k3
    matrix[3:6, 4:9] = k2
    matrix[6:, :] = np.eye(N_INPUT)
    return matrix


def gravity_offset(angles: np.ndarray, gravity: float) -> np.ndarray:
    """``c = H g(φ, θ) − K1 d_S``: the error of eq. 5.20 at the current angles [m/s²]."""
    cphi, sphi, cth, sth, _, _ = _trig(angles)
    phi, theta = float(angles[0]), float(angles[1])
    return gravity * np.array((-sth + theta, cth * sphi - phi, cphi * cth))


@dataclass(frozen=True, eq=False)
class PredictionModel:
    """The continuous model of eq. 5.25 and its explicit-Euler discretisation (eq. 5.32).

    Build it with :meth:`create`. States ``x_S = [x_semi (6); x_oto (6); d_S (14)]``, virtual
    inputs ``v`` (15, see :func:`virtual_input_matrix`), outputs ``Y_S = [ω̂; f̂; d_S]`` (20).

    Attributes
    ----------
    a_pred : numpy.ndarray
        (26, 26) ``A_pred`` of eq. 5.25a (angle-independent).
    b_virtual, c_pred, d_virtual : numpy.ndarray
        ``B̄`` (26, 15), ``C_pred`` (20, 26), ``D̄`` (20, 15).
    a_d, b_d : numpy.ndarray
        ``A_d = I + T A_pred``, ``B̄_d = T B̄`` (eq. 5.32a).
    vehicle_a_d, vehicle_b_d, vehicle_c, vehicle_d : numpy.ndarray
        The vestibular model alone (12 states; inputs ``[ω_V; f_V]``), Euler-discretised the
        same way: the reference ``ŷ_V``, so that equal motion gives equal percepts.
    dt : float
        Sample time T [s].
    gravity : float
        g [m/s²].
    """

    a_pred: np.ndarray
    b_virtual: np.ndarray
    c_pred: np.ndarray
    d_virtual: np.ndarray
    a_d: np.ndarray
    b_d: np.ndarray
    vehicle_a_d: np.ndarray
    vehicle_b_d: np.ndarray
    vehicle_c: np.ndarray
    vehicle_d: np.ndarray
    dt: float
    gravity: float

    @classmethod
    def create(
        cls,
        gravity: float,
        dt: float = SAMPLE_TIME,
        semicircular: VestibularModel = MPC_SEMICIRCULAR,
        otolith: VestibularModel = MPC_OTOLITH,
    ) -> PredictionModel:
        """Assemble eq. 5.25 and discretise it (eq. 5.32), checking the bound of eq. 5.35.

        Raises
        ------
        McaConfigError
            If the models are not second order per axis (eq. 5.12-5.19) or ``dt`` exceeds
            ``2/|λ|`` for an eigenvalue λ of ``A_pred`` (explicit Euler would be unstable).
        """
        a_semi, b_semi, c_semi, d_semi = state_space(semicircular)
        a_oto, b_oto, c_oto, d_oto = state_space(otolith)
        if a_semi.shape != (6, 6) or a_oto.shape != (6, 6):
            raise McaConfigError(
                "vestibular models: the MPC model of eq. 5.25 needs second-order models per "
                f"axis, got {semicircular.name!r} of order {semicircular.order} and "
                f"{otolith.name!r} of order {otolith.order}"
            )
        k1 = np.zeros((3, N_KIN))
        k1[0, 1], k1[1, 0] = -gravity, gravity  # eq. 5.22: f_x ≈ −g θ, f_y ≈ g φ
        a_s = np.zeros((N_KIN, N_KIN))
        b_s = np.zeros((N_KIN, N_INPUT))
        b_s[0:4, 0:4] = np.eye(4)  # angles integrate the rates
        for position, input_index in ((4, 4), (6, 5), (8, 6), (10, 7), (12, 8)):
            a_s[position, position + 1] = 1.0  # eq. 5.9
            b_s[position + 1, input_index] = 1.0
        a_pred = np.zeros((N_STATE, N_STATE))
        a_pred[0:6, 0:6] = a_semi
        a_pred[6:12, 6:12] = a_oto
        a_pred[6:12, KIN] = b_oto @ k1
        a_pred[KIN, KIN] = a_s
        b_virtual = np.zeros((N_STATE, N_VIRTUAL))
        b_virtual[0:6, 0:3] = b_semi
        b_virtual[6:12, 3:6] = b_oto
        b_virtual[KIN, 6:] = b_s
        c_pred = np.zeros((N_OUTPUT, N_STATE))
        c_pred[0:3, 0:6] = c_semi
        c_pred[3:6, 6:12] = c_oto
        c_pred[6:, KIN] = np.eye(N_KIN)
        d_virtual = np.zeros((N_OUTPUT, N_VIRTUAL))
        d_virtual[0:3, 0:3] = d_semi
        d_virtual[3:6, 3:6] = d_oto
        _check_euler(a_pred, dt)
        identity = np.eye(N_STATE)
        vehicle_a = a_pred[:N_VESTIBULAR, :N_VESTIBULAR]  # the vehicle's f_V is measured
        return cls(
            a_pred=a_pred,
            b_virtual=b_virtual,
            c_pred=c_pred,
            d_virtual=d_virtual,
            a_d=identity + dt * a_pred,
            b_d=dt * b_virtual,
            vehicle_a_d=np.eye(N_VESTIBULAR) + dt * vehicle_a,
            vehicle_b_d=dt * b_virtual[:N_VESTIBULAR, :6],
            vehicle_c=c_pred[:N_PERCEIVED, :N_VESTIBULAR],
            vehicle_d=d_virtual[:N_PERCEIVED, :6],
            dt=float(dt),
            gravity=float(gravity),
        )

    def virtual_input(self, angles: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``v = M(β) u + [0; c(β); 0]`` (15,): the input of the constant-matrix model."""
        v = virtual_input_matrix(angles) @ u
        v[3:6] += gravity_offset(angles, self.gravity)
        return v

    def step(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One Euler step at the angles of ``x``: ``(x[k+1], Y_S[k])`` (eq. 5.32a-b)."""
        v = self.virtual_input(x[KIN][:4], u)
        return self.a_d @ x + self.b_d @ v, self.c_pred @ x + self.d_virtual @ v

    def rest_state(self, specific_force: np.ndarray | None = None) -> np.ndarray:
        """Model state at the neutral pose at rest: vestibular states steady under ``f``.

        ``f`` defaults to ``[0, 0, g]``; Euler and the continuous model share the steady
        state ``x = −A⁻¹ B u``.
        """
        f = np.array((0.0, 0.0, self.gravity)) if specific_force is None else specific_force
        x = np.zeros(N_STATE)
        x[:N_VESTIBULAR] = self.vehicle_rest_state(np.zeros(3), f)
        return x

    def vehicle_rest_state(self, omega: np.ndarray, specific_force: np.ndarray) -> np.ndarray:
        """Steady vestibular state (12,) of a vehicle input ``[ω; f]`` held since ever."""
        a = (self.vehicle_a_d - np.eye(N_VESTIBULAR)) / self.dt
        b = self.vehicle_b_d / self.dt
        return -np.linalg.solve(a, b @ np.concatenate((omega, specific_force)))


def _check_euler(a_pred: np.ndarray, dt: float) -> None:
    eigenvalues = np.linalg.eigvals(a_pred)
    moving = eigenvalues[np.abs(eigenvalues) > 1e-12]
    bound = float(np.min(-2.0 * moving.real / np.abs(moving) ** 2))  # eq. 5.34-5.35
    if not 0 < dt <= bound:
        raise McaConfigError(
            f"sample time: explicit Euler (eq. 5.32) needs 0 < T <= {bound:.4g} s for the "
            f"eigenvalues of A_pred (eq. 5.35), got T = {dt!r} s"
        )
