"""Actuator space of the tripod and hexapod: inverse and direct kinematics, Jacobians.

Thesis ch. 2.5.1 and 4.2. The tripod's actuators join lower joints fixed in I to upper
joints in T (eq. 2.20 / 4.3); the hexapod's legs join lower joints in T to upper joints in H
(eq. 2.19 / 4.2). For actuator ``i`` with leg vector ``d_i`` (lower to upper joint, in the
base frame), its length is ``q_i = ‖d_i‖`` (eq. 2.22), with unit vector ``n_i = d_i / q_i``
and arm ``a_i = R u_i`` (upper joint relative to the platform origin, in the base frame):

* velocity ``q̇_i = n_iᵀ (ṙ + ω × a_i)`` — eq. 2.25-2.28, ``q̇ = J [ṙ; ω]`` with
  ``J_i = [n_iᵀ, (a_i × n_i)ᵀ]``;
* acceleration ``q̈_i = n_iᵀ (r̈ + ω̇ × a_i + ω × (ω × a_i)) + (‖ḋ_i‖² − q̇_i²) / q_i``.
  The last term (the rotation of the unit vector ``n_i``, ``ṅ_iᵀ ḋ_i``) is part of the second
  time derivative of eq. 2.22 that eq. 2.29 defines, but eq. 2.31-2.32 omit it; it is kept
  here, so that ``q̈`` is the exact derivative of ``q̇`` (tested by finite differences).

ω is the platform's angular velocity relative to its base, in the base frame: ``[0, 0, ψ̇]``
for the tripod, ``T ω_TH = T J_ω(θ, ψ) β̇_TH`` (eq. A.18) for the hexapod.

The hexapod chain through the CRP (eq. 2.19 / 4.2),
``d_i = −l_i + T r_T,CRP + T R_H (H u_i − H r_H,CRP)`` with
``T r_T,CRP = T r_TH + T R_H H r_H,CRP``, is identically ``−l_i + T r_TH + T R_H H u_i``
(eq. 2.20), so the lengths do not depend on the reference point; the Jacobian w.r.t. the
twist does, and :func:`twist_jacobians` offers both (``hexapod_point="origin"`` or ``"crp"``).

What the MCAs command are the DoF coordinates (Cardan angles), so the Jacobian the MPC of
ch. 5.6 linearises, ``q̇ = J(w) ẇ`` (eq. 5.58-5.61), is :func:`dof_jacobian`.

Every computation exists as a batch function on arrays (N, 9) and a ``*_sample`` function
on one sample that runs on Python floats (same formulas, see
:mod:`mca_runtime.simulator._components`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.exceptions import DirectKinematicsError
from mca_runtime.simulator._components import (
    as_dof_array,
    as_dof_floats,
    cardan_from_trig,
    cross,
    dof_components,
    mat_t_vec,
)
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "ActuatorSample",
    "ActuatorStates",
    "actuator_lengths",
    "actuator_sample",
    "actuator_states",
    "actuator_terms",
    "direct_kinematics",
    "dof_jacobian",
    "dof_jacobian_sample",
    "twist_jacobians",
]


class ActuatorSample(NamedTuple):
    """Actuator states of one sample (per-sample path): tuples of floats.

    Lengths [m], velocities [m/s], accelerations [m/s²]; 3 tripod actuators and 6 hexapod
    legs in the order of the definition file.
    """

    tripod_length: tuple[float, ...]
    tripod_vel: tuple[float, ...]
    tripod_acc: tuple[float, ...]
    hexapod_length: tuple[float, ...]
    hexapod_vel: tuple[float, ...]
    hexapod_acc: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class ActuatorStates:
    """Actuator lengths, velocities and accelerations over time (``/sim/actuators``).

    Attributes
    ----------
    tripod_length, tripod_vel, tripod_acc : numpy.ndarray
        Shape (N, 3) [m, m/s, m/s²].
    hexapod_length, hexapod_vel, hexapod_acc : numpy.ndarray
        Shape (N, 6) [m, m/s, m/s²].
    """

    tripod_length: np.ndarray
    tripod_vel: np.ndarray
    tripod_acc: np.ndarray
    hexapod_length: np.ndarray
    hexapod_vel: np.ndarray
    hexapod_acc: np.ndarray

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.tripod_length.shape[0])

    def __len__(self) -> int:
        return self.n

    @property
    def length(self) -> np.ndarray:
        """All nine lengths (tripod, then hexapod), shape (N, 9) [m]."""
        return np.concatenate((self.tripod_length, self.hexapod_length), axis=-1)

    @property
    def vel(self) -> np.ndarray:
        """All nine velocities, shape (N, 9) [m/s]."""
        return np.concatenate((self.tripod_vel, self.hexapod_vel), axis=-1)

    @property
    def acc(self) -> np.ndarray:
        """All nine accelerations, shape (N, 9) [m/s²]."""
        return np.concatenate((self.tripod_acc, self.hexapod_acc), axis=-1)

    def sample(self, k: int) -> ActuatorSample:
        """Sample ``k`` as an :class:`ActuatorSample`."""
        return ActuatorSample(
            *(tuple(getattr(self, name)[k].tolist()) for name in ActuatorSample._fields)
        )

    @classmethod
    def from_samples(cls, samples: list[ActuatorSample]) -> ActuatorStates:
        """Stack per-sample states (e.g. streamed by a real-time MCA)."""
        columns = zip(*samples, strict=True) if samples else [()] * 6
        shapes = (3, 3, 3, 6, 6, 6)
        return cls(
            *(
                np.array(column, dtype=float).reshape(-1, width)
                for column, width in zip(columns, shapes, strict=True)
            )
        )


@lru_cache(maxsize=16)
def _geometry(definition: SimulatorDefinition) -> tuple:
    """Joint coordinates, neutral ``T r_TH`` and ``H r_H,CRP`` as tuples of Python floats."""

    def legs(actuators):
        return tuple(
            (tuple(lo), tuple(up))
            for lo, up in zip(actuators.lower.tolist(), actuators.upper.tolist(), strict=True)
        )

    return (
        legs(definition.tripod),
        legs(definition.hexapod),
        tuple(definition.hexapod.neutral_position.tolist()),
        tuple(definition.crp.tolist()),
    )


# --- kernels (xp = math for floats, numpy for arrays of shape (N,)) -------------------------


def _tripod_legs(xp, legs: tuple, p) -> list:
    """Per actuator ``(q, n, a)``: length, unit vector and arm ``I R_T T u`` (eq. 2.20, 4.3)."""
    c, s = xp.cos(p[2]), xp.sin(p[2])
    out = []
    for lower, upper in legs:
        ax, ay, az = c * upper[0] - s * upper[1], s * upper[0] + c * upper[1], upper[2]
        dx, dy, dz = p[0] + ax - lower[0], p[1] + ay - lower[1], az - lower[2]
        q = xp.sqrt(dx * dx + dy * dy + dz * dz)
        out.append((q, (dx / q, dy / q, dz / q), (ax, ay, az)))
    return out


def _tripod_states(xp, legs: tuple, p, v, a) -> tuple[list, list, list]:
    """Tripod lengths, velocities, accelerations; platform ω = [0, 0, ψ̇_IT] in I."""
    w, w_dot = v[2], a[2]
    lengths, velocities, accelerations = [], [], []
    for q, n, arm in _tripod_legs(xp, legs, p):
        vx, vy = v[0] - w * arm[1], v[1] + w * arm[0]
        q_dot = n[0] * vx + n[1] * vy
        ax = a[0] - w_dot * arm[1] - w * w * arm[0]
        ay = a[1] + w_dot * arm[0] - w * w * arm[1]
        lengths.append(q)
        velocities.append(q_dot)
        accelerations.append(n[0] * ax + n[1] * ay + (vx * vx + vy * vy - q_dot * q_dot) / q)
    return lengths, velocities, accelerations


def _hexapod_legs(xp, legs: tuple, r_neutral: tuple, p) -> tuple:
    """Trig of β_TH, ``H R_T`` and per leg ``(q, n, a)`` with ``a = T R_H H u`` (eq. 2.20)."""
    trig = (xp.cos(p[6]), xp.sin(p[6]), xp.cos(p[7]), xp.sin(p[7]), xp.cos(p[8]), xp.sin(p[8]))
    r_ht = cardan_from_trig(*trig)
    x, y, z = r_neutral[0] + p[3], r_neutral[1] + p[4], r_neutral[2] + p[5]
    out = []
    for lower, upper in legs:
        arm = mat_t_vec(r_ht, upper)
        dx, dy, dz = x + arm[0] - lower[0], y + arm[1] - lower[1], z + arm[2] - lower[2]
        q = xp.sqrt(dx * dx + dy * dy + dz * dz)
        out.append((q, (dx / q, dy / q, dz / q), arm))
    return trig, r_ht, out


def _hexapod_states(xp, legs: tuple, r_neutral: tuple, p, v, a) -> tuple[list, list, list]:
    """Hexapod lengths, velocities, accelerations; ω = T ω_TH from eq. A.18 and its rate."""
    (_, _, cth, sth, cpsi, spsi), _, leg_geometry = _hexapod_legs(xp, legs, r_neutral, p)
    dphi, dth, dpsi = v[6], v[7], v[8]
    omega = (cpsi * cth * dphi - spsi * dth, spsi * cth * dphi + cpsi * dth, -sth * dphi + dpsi)
    omega_dot = (
        cpsi * cth * a[6]
        - spsi * a[7]
        - (spsi * cth * dpsi + cpsi * sth * dth) * dphi
        - cpsi * dpsi * dth,
        spsi * cth * a[6]
        + cpsi * a[7]
        + (cpsi * cth * dpsi - spsi * sth * dth) * dphi
        - spsi * dpsi * dth,
        -sth * a[6] + a[8] - cth * dth * dphi,
    )
    lengths, velocities, accelerations = [], [], []
    for q, n, arm in leg_geometry:
        w_arm = cross(omega, arm)
        vx, vy, vz = v[3] + w_arm[0], v[4] + w_arm[1], v[5] + w_arm[2]
        q_dot = n[0] * vx + n[1] * vy + n[2] * vz
        tangential = cross(omega_dot, arm)
        centripetal = cross(omega, w_arm)
        acc = (
            a[3] + tangential[0] + centripetal[0],
            a[4] + tangential[1] + centripetal[1],
            a[5] + tangential[2] + centripetal[2],
        )
        lengths.append(q)
        velocities.append(q_dot)
        accelerations.append(
            n[0] * acc[0]
            + n[1] * acc[1]
            + n[2] * acc[2]
            + (vx * vx + vy * vy + vz * vz - q_dot * q_dot) / q
        )
    return lengths, velocities, accelerations


def _dof_jacobian_rows(xp, geometry: tuple, p) -> tuple[list, list]:
    """Rows of ∂q/∂w for the tripod (3 × 3) and hexapod (6 × 6) in DoF coordinates."""
    tripod_legs, hexapod_legs, r_neutral, _ = geometry
    tripod = [
        (n[0], n[1], arm[0] * n[1] - arm[1] * n[0])
        for _, n, arm in _tripod_legs(xp, tripod_legs, p)
    ]
    (_, _, cth, sth, cpsi, spsi), _, leg_geometry = _hexapod_legs(xp, hexapod_legs, r_neutral, p)
    hexapod = []
    for _, n, arm in leg_geometry:
        m = cross(arm, n)  # ∂q/∂ω; times T J_ω(θ, ψ) of eq. A.18 gives ∂q/∂β
        hexapod.append(
            (
                n[0],
                n[1],
                n[2],
                (m[0] * cpsi + m[1] * spsi) * cth - m[2] * sth,
                m[1] * cpsi - m[0] * spsi,
                m[2],
            )
        )
    return tripod, hexapod


# --- public API -----------------------------------------------------------------------------


def actuator_states(
    definition: SimulatorDefinition, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike
) -> ActuatorStates:
    """Inverse kinematics on position, velocity and acceleration level (eq. 2.22-2.32, 4.2-4.5).

    Parameters
    ----------
    definition : SimulatorDefinition
    pos, vel, acc : array_like, shape (N, 9)
        DoF positions, velocities, accelerations (order ``DOF_NAMES``)
        [m, rad; m/s, rad/s; m/s², rad/s²].

    Returns
    -------
    ActuatorStates
        Tripod (N, 3) and hexapod (N, 6) lengths [m], velocities [m/s], accelerations [m/s²].
    """
    tripod_legs, hexapod_legs, r_neutral, _ = _geometry(definition)
    p, v, a = dof_components(pos=np.atleast_2d(pos), vel=np.atleast_2d(vel), acc=np.atleast_2d(acc))
    tripod = _tripod_states(np, tripod_legs, p, v, a)
    hexapod = _hexapod_states(np, hexapod_legs, r_neutral, p, v, a)
    return ActuatorStates(*(np.stack(level, axis=-1) for level in (*tripod, *hexapod)))


def actuator_sample(
    definition: SimulatorDefinition, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike
) -> ActuatorSample:
    """Per-sample :func:`actuator_states` (the 100 Hz path): nine numbers per level in."""
    tripod_legs, hexapod_legs, r_neutral, _ = _geometry(definition)
    p, v, a = as_dof_floats("pos", pos), as_dof_floats("vel", vel), as_dof_floats("acc", acc)
    tripod = _tripod_states(math, tripod_legs, p, v, a)
    hexapod = _hexapod_states(math, hexapod_legs, r_neutral, p, v, a)
    return ActuatorSample(*(tuple(level) for level in (*tripod, *hexapod)))


def actuator_terms(xp, definition: SimulatorDefinition, p, v, a) -> tuple[list, ...]:
    """Inverse kinematics (eq. 2.22-2.32) on DoF components, for any numeric namespace ``xp``.

    The kernel behind :func:`actuator_states` and :func:`actuator_sample`, exposed for
    callers that evaluate it on other number types (``xp`` provides ``cos``, ``sin``,
    ``sqrt``): forward-mode dual numbers (:mod:`mca_runtime.offline.forward_diff`) or CasADi
    symbols. Parameters as :func:`mca_runtime.simulator.kinematics.cues_terms` (``xp``, the
    definition, and the 9 DoF components of position, velocity and acceleration).

    Returns
    -------
    tuple of 6 lists
        Tripod lengths, velocities, accelerations (3 each), then hexapod lengths,
        velocities, accelerations (6 each) [m, m/s, m/s²].
    """
    tripod_legs, hexapod_legs, r_neutral, _ = _geometry(definition)
    tripod = _tripod_states(xp, tripod_legs, p, v, a)
    hexapod = _hexapod_states(xp, hexapod_legs, r_neutral, p, v, a)
    return (*tripod, *hexapod)


def actuator_lengths(definition: SimulatorDefinition, pos: ArrayLike) -> np.ndarray:
    """Actuator lengths ``q_S`` (eq. 2.22, 4.2, 4.3): shape (..., 9), tripod then hexapod [m]."""
    tripod_legs, hexapod_legs, r_neutral, _ = _geometry(definition)
    (p,) = dof_components(pos=pos)
    tripod = [q for q, _, _ in _tripod_legs(np, tripod_legs, p)]
    hexapod = [q for q, _, _ in _hexapod_legs(np, hexapod_legs, r_neutral, p)[2]]
    return np.stack(tripod + hexapod, axis=-1)


def dof_jacobian(definition: SimulatorDefinition, pos: ArrayLike) -> np.ndarray:
    """Jacobian of the actuator lengths w.r.t. the DoF coordinates, ``q̇ = J(w) ẇ``.

    This is the matrix the MPC linearises its actuator constraints with (eq. 5.58-5.61):
    ``J = ∂q/∂w`` with ``w`` the nine DoF coordinates (Cardan angles for rotations), i.e.
    the twist Jacobian of eq. 2.28 times ``blockdiag(I, J_ω)``.

    Parameters
    ----------
    definition : SimulatorDefinition
    pos : array_like, shape (N, 9) or (9,)
        DoF positions at which to linearise [m, rad].

    Returns
    -------
    numpy.ndarray
        Shape (N, 9, 9) (or (9, 9)), block-diagonal: rows are the actuators (3 tripod, then
        6 hexapod legs), columns the DoFs in ``DOF_NAMES`` order; rows 0-2 × columns 0-2 is
        the tripod block, rows 3-8 × columns 3-8 the hexapod block [m/m, m/rad].
    """
    (p,) = dof_components(pos=pos)
    tripod, hexapod = _dof_jacobian_rows(np, _geometry(definition), p)
    jacobian = np.zeros((*np.shape(p[0]), 9, 9))
    jacobian[..., :3, :3] = np.stack([np.stack(row, axis=-1) for row in tripod], axis=-2)
    jacobian[..., 3:, 3:] = np.stack([np.stack(row, axis=-1) for row in hexapod], axis=-2)
    return jacobian


def dof_jacobian_sample(definition: SimulatorDefinition, pos: ArrayLike) -> np.ndarray:
    """Per-sample :func:`dof_jacobian`: nine numbers in, the (9, 9) block-diagonal matrix out.

    Call it once per MPC step at the previous workspace configuration ``w_S[k-1]``
    (eq. 5.59): ``q̇ ≈ J @ vel`` for a DoF velocity vector ``vel`` of shape (9,).
    """
    tripod, hexapod = _dof_jacobian_rows(math, _geometry(definition), as_dof_floats("pos", pos))
    jacobian = np.zeros((9, 9))
    jacobian[:3, :3] = tripod
    jacobian[3:, 3:] = hexapod
    return jacobian


def twist_jacobians(
    definition: SimulatorDefinition, pos: ArrayLike, hexapod_point: str = "origin"
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians w.r.t. the platform twists (eq. 2.27-2.28), ``q̇ = J [ṙ; ω]``.

    Parameters
    ----------
    definition : SimulatorDefinition
    pos : array_like, shape (N, 9) or (9,)
        DoF positions [m, rad].
    hexapod_point : {"origin", "crp"}
        Reference point of the hexapod twist: the origin of H (``[T ṙ_TH; T ω_TH]``,
        eq. 2.20) or the CRP (``[T ṙ_T,CRP; T ω_TH]``, eq. 2.19 / 4.2).

    Returns
    -------
    tripod : numpy.ndarray
        Shape (N, 3, 6) (or (3, 6)): w.r.t. ``[I ṙ_IT; I ω_IT]`` (both in I) [1, m].
    hexapod : numpy.ndarray
        Shape (N, 6, 6) (or (6, 6)): w.r.t. the hexapod twist in T [1, m].
    """
    if hexapod_point not in ("origin", "crp"):
        raise ValueError(f"hexapod_point: expected 'origin' or 'crp', got {hexapod_point!r}")
    tripod_legs, hexapod_legs, r_neutral, crp = _geometry(definition)
    (p,) = dof_components(pos=pos)
    tripod = [(*n, *cross(arm, n)) for _, n, arm in _tripod_legs(np, tripod_legs, p)]
    _, r_ht, legs = _hexapod_legs(np, hexapod_legs, r_neutral, p)
    offset = mat_t_vec(r_ht, crp) if hexapod_point == "crp" else (0.0, 0.0, 0.0)
    hexapod = [(*n, *cross(tuple(arm[i] - offset[i] for i in range(3)), n)) for _, n, arm in legs]

    def stack(rows):
        return np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)

    return stack(tripod), stack(hexapod)


def direct_kinematics(
    definition: SimulatorDefinition,
    lengths: ArrayLike,
    initial: ArrayLike | None = None,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
) -> np.ndarray:
    """DoF positions from actuator lengths by Newton-Raphson (eq. 2.33-2.36).

    ``w[k+1] = w[k] + J⁻¹(w[k]) (q_S − F(w[k]))`` with ``J`` = :func:`dof_jacobian`
    (``∂G/∂w = −J`` in eq. 2.35), until ``‖q_S − F(w)‖ < tolerance`` (eq. 2.36) for every
    sample. Tripod and hexapod are solved together (the Jacobian is block-diagonal).

    Parameters
    ----------
    definition : SimulatorDefinition
    lengths : array_like, shape (N, 9) or (9,)
        Actuator lengths, tripod then hexapod [m].
    initial : array_like, shape (N, 9) or (9,), optional
        Starting poses (the best known current pose; the solution is not unique in general).
        Default: the neutral pose.
    tolerance : float
        Residual threshold ε of eq. 2.36 [m].
    max_iterations : int
        Iteration limit.

    Returns
    -------
    numpy.ndarray
        DoF positions, same shape as ``lengths`` [m, rad].

    Raises
    ------
    DirectKinematicsError
        If some sample does not converge within ``max_iterations`` or meets a singular
        Jacobian (lengths unreachable, or a starting pose too far away).
    """
    target = as_dof_array("lengths", lengths)
    pose = np.zeros(target.shape) if initial is None else as_dof_array("initial", initial).copy()
    pose = np.broadcast_to(pose, target.shape).copy()
    for iteration in range(max_iterations + 1):
        residual = target - actuator_lengths(definition, pose)
        norms = np.linalg.norm(residual, axis=-1)
        if np.all(norms < tolerance):
            return pose
        if iteration == max_iterations:
            break
        try:
            pose += np.linalg.solve(dof_jacobian(definition, pose), residual[..., None])[..., 0]
        except np.linalg.LinAlgError:
            raise DirectKinematicsError(
                f"direct kinematics: singular Jacobian at iteration {iteration}; the lengths "
                "are not reachable from the starting pose"
            ) from None
    norms = np.atleast_1d(np.nan_to_num(norms, nan=np.inf))
    worst = int(np.argmax(norms))
    raise DirectKinematicsError(
        f"direct kinematics did not converge at sample {worst}: residual {norms[worst]:.3g} m "
        f"after {max_iterations} iterations (tolerance {tolerance:g} m); the lengths may be "
        "unreachable or the starting pose too far away"
    )
