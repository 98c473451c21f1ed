"""Simulator kinematics: the cues at the cockpit reference point (thesis ch. 2.4, 5.3.1).

From the nine DoFs (order :data:`~mca_runtime.motion.DOF_NAMES`: tripod ``I r_IT`` x, y and
``ψ_IT``; hexapod ``T r_TH`` x, y, z as displacements from the neutral position and Cardan
angles ``β_TH = [φ, θ, ψ]``) on position, velocity and acceleration level this module
computes what the driver feels at the CRP, in the hexapod frame H:

* the angular velocity ``H ω_IH = H J_ω(φ_TH, θ_TH) (β̇_IT + β̇_TH)`` (eq. 2.9-2.10, 5.6);
* the full specific force of eq. 2.17 (tripod acceleration, hexapod relative acceleration,
  Coriolis, tripod tangential and centripetal acceleration on ``T r_TH``, hexapod tangential
  and centripetal acceleration on ``H r_H,CRP``, gravity);
* the simplified specific force of the MPC model, eq. 5.4 (no rotational terms).

Specific force includes gravity with ``I g = [0, 0, +g]``: at rest ``f = [0, 0, g]``.

Every function exists twice with identical formulas: a batch form on arrays of shape
(N, 9) → (N, 3), and a ``*_sample`` form on one sample (nine numbers) for the 100 Hz loop,
which runs on Python floats (see :mod:`mca_runtime.simulator._components`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.motion import SimMotion
from mca_runtime.simulator._components import (
    as_dof_floats,
    cardan_from_trig,
    cross,
    dof_components,
    mat_t_vec,
    mat_vec,
)
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "Cues",
    "angular_velocity",
    "crp_position",
    "cues",
    "cues_sample",
    "cues_terms",
    "simplified_specific_force",
    "simplified_specific_force_sample",
    "specific_force",
]


@dataclass(frozen=True, eq=False)
class Cues:
    """Specific force and angular velocity at the CRP in frame H over time (``/sim/cues``).

    Attributes
    ----------
    t : numpy.ndarray
        Shape (N,): sample times [s].
    f : numpy.ndarray
        Shape (N, 3): specific force ``H f_CRP`` incl. gravity (eq. 2.17) [m/s²].
    omega : numpy.ndarray
        Shape (N, 3): angular velocity ``H ω_IH`` (eq. 2.10) [rad/s].
    """

    t: np.ndarray
    f: np.ndarray
    omega: np.ndarray


@lru_cache(maxsize=16)
def _constants(definition: SimulatorDefinition) -> tuple[float, tuple, tuple]:
    """g, ``H r_H,CRP`` and the neutral ``T r_TH`` of a definition as Python floats."""
    return (
        float(definition.gravity),
        tuple(definition.crp.tolist()),
        tuple(definition.hexapod.neutral_position.tolist()),
    )


def _body_rates(cphi, sphi, cth, sth, rates: tuple, rates_dot: tuple):
    """``H ω_IH`` and its derivative ``H ω̇_IH`` from the summed Cardan rates (eq. 2.10).

    ``rates = [φ̇_TH, θ̇_TH, ψ̇_TH + ψ̇_IT]``: the third axis of T and H is the yaw axis of the
    tripod, so the tripod yaw rate adds to ψ̇_TH. ``ω̇ = J β̈ + J̇ β̇`` with ``J`` of eq. A.14.
    """
    dphi, dth, dpsi = rates
    omega = (
        dphi - sth * dpsi,
        cphi * dth + cth * sphi * dpsi,
        -sphi * dth + cth * cphi * dpsi,
    )
    if rates_dot is None:
        return omega, None
    ddphi, ddth, ddpsi = rates_dot
    omega_dot = (
        ddphi - sth * ddpsi - cth * dth * dpsi,
        cphi * ddth
        + cth * sphi * ddpsi
        - sphi * dphi * dth
        + (cth * cphi * dphi - sth * sphi * dth) * dpsi,
        -sphi * ddth
        + cth * cphi * ddpsi
        - cphi * dphi * dth
        - (cth * sphi * dphi + sth * cphi * dth) * dpsi,
    )
    return omega, omega_dot


def _cue_kernel(xp, constants: tuple, p, v, a, full: bool):
    """Specific force (eq. 2.17 if ``full`` else eq. 5.4) and ``H ω_IH`` (eq. 2.10).

    ``p, v, a`` are the nine DoF components on position, velocity and acceleration level
    (floats with ``xp = math``, arrays of shape (N,) with ``xp = numpy``).
    """
    g, crp, r_neutral = constants
    phi, theta, psi_th = p[6], p[7], p[8]
    psi_ih = p[2] + psi_th
    cphi, sphi, cth, sth = xp.cos(phi), xp.sin(phi), xp.cos(theta), xp.sin(theta)
    r_ht = cardan_from_trig(cphi, sphi, cth, sth, xp.cos(psi_th), xp.sin(psi_th))  # eq. 2.8
    r_hi = cardan_from_trig(cphi, sphi, cth, sth, xp.cos(psi_ih), xp.sin(psi_ih))  # H R_T T R_I
    rates = (v[6], v[7], v[8] + v[2])
    # H R_I (I r̈_IT + I g): tripod acceleration and gravity (first and last terms of 2.17).
    f_tripod = mat_vec(r_hi, (a[0], a[1], g))
    if full:
        # Acceleration of H relative to I, in T: hexapod relative acceleration, Coriolis
        # 2 ω_IT × ṙ_TH, tangential ω̇_IT × r_TH and centripetal ω_IT × (ω_IT × r_TH), with
        # T ω_IT = [0, 0, ψ̇_IT] (eq. 2.17, second and third lines).
        w, w_dot = v[2], a[2]
        rx, ry = r_neutral[0] + p[3], r_neutral[1] + p[4]
        a_t = (
            a[3] - 2.0 * w * v[4] - w_dot * ry - w * w * rx,
            a[4] + 2.0 * w * v[3] + w_dot * rx - w * w * ry,
            a[5],
        )
        omega, omega_dot = _body_rates(cphi, sphi, cth, sth, rates, (a[6], a[7], a[8] + a[2]))
        # (ω̇~ + ω~ ω~) H r_H,CRP: hexapod tangential and centripetal acceleration at the CRP.
        tangential = cross(omega_dot, crp)
        centripetal = cross(omega, cross(omega, crp))
        f_hexapod = mat_vec(r_ht, a_t)
        f = (
            f_tripod[0] + f_hexapod[0] + tangential[0] + centripetal[0],
            f_tripod[1] + f_hexapod[1] + tangential[1] + centripetal[1],
            f_tripod[2] + f_hexapod[2] + tangential[2] + centripetal[2],
        )
    else:
        omega, _ = _body_rates(cphi, sphi, cth, sth, rates, None)
        f_hexapod = mat_vec(r_ht, (a[3], a[4], a[5]))  # H R_T T r̈_TH (eq. 5.4)
        f = (f_tripod[0] + f_hexapod[0], f_tripod[1] + f_hexapod[1], f_tripod[2] + f_hexapod[2])
    return f, omega


def _batch(definition, pos, vel, acc, full: bool) -> tuple[np.ndarray, np.ndarray]:
    p, v, a = dof_components(pos=pos, vel=vel, acc=acc)
    f, omega = _cue_kernel(np, _constants(definition), p, v, a, full)
    return np.stack(f, axis=-1), np.stack(omega, axis=-1)


def specific_force(
    definition: SimulatorDefinition, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike
) -> np.ndarray:
    """Full specific force at the CRP in frame H, ``H f_CRP`` (eq. 2.14-2.17).

    Parameters
    ----------
    definition : SimulatorDefinition
        Gives ``H r_H,CRP``, the neutral ``T r_TH`` and g.
    pos, vel, acc : array_like, shape (N, 9) or (9,)
        DoF positions, velocities, accelerations (order ``DOF_NAMES``)
        [m, rad; m/s, rad/s; m/s², rad/s²].

    Returns
    -------
    numpy.ndarray
        Shape (N, 3) (or (3,)): specific force incl. gravity [m/s²]; ``[0, 0, g]`` at rest.
    """
    return _batch(definition, pos, vel, acc, full=True)[0]


def simplified_specific_force(
    definition: SimulatorDefinition, pos: ArrayLike, acc: ArrayLike
) -> np.ndarray:
    """Simplified specific force of the MPC model (eq. 5.4).

    ``H f_S ≈ H R_I I r̈_IT + H R_T T r̈_TH + H R_I I g``: eq. 2.17 without the Coriolis,
    tangential and centripetal terms (their sum is eq. 5.5). Shapes as in
    :func:`specific_force`.
    """
    zeros = np.zeros(np.shape(pos))
    return _batch(definition, pos, zeros, acc, full=False)[0]


def angular_velocity(pos: ArrayLike, vel: ArrayLike) -> np.ndarray:
    """Angular velocity of H relative to I, in H: ``H ω_IH`` (eq. 2.9-2.10, 5.6).

    Parameters
    ----------
    pos, vel : array_like, shape (N, 9) or (9,)
        DoF positions and velocities [m, rad; m/s, rad/s].

    Returns
    -------
    numpy.ndarray
        Shape (N, 3) (or (3,)) [rad/s].
    """
    p, v = dof_components(pos=pos, vel=vel)
    cphi, sphi, cth, sth = np.cos(p[6]), np.sin(p[6]), np.cos(p[7]), np.sin(p[7])
    omega, _ = _body_rates(cphi, sphi, cth, sth, (v[6], v[7], v[8] + v[2]), None)
    return np.stack(omega, axis=-1)


def cues(definition: SimulatorDefinition, motion: SimMotion) -> Cues:
    """Specific force (eq. 2.17) and angular velocity (eq. 2.10) at the CRP of a trajectory."""
    f, omega = _batch(definition, motion.pos, motion.vel, motion.acc, full=True)
    return Cues(t=motion.t, f=f, omega=omega)


def cues_terms(xp, definition: SimulatorDefinition, p, v, a) -> tuple[tuple, tuple]:
    """Eq. 2.17 and 2.10 on DoF components, for any numeric namespace ``xp``.

    The kernel behind :func:`specific_force` and :func:`cues_sample`, exposed for callers
    that evaluate it on other number types: ``xp`` provides ``cos``, ``sin`` (and the
    components support ``+ - * /``), e.g. forward-mode dual numbers
    (:mod:`mca_runtime.offline.forward_diff`) or CasADi symbols (``benchmarks/``).

    Parameters
    ----------
    xp : module or namespace
        ``math``, ``numpy`` or an equivalent.
    definition : SimulatorDefinition
    p, v, a : sequence of 9 components
        DoF positions, velocities, accelerations (order ``DOF_NAMES``).

    Returns
    -------
    f, omega : tuple of 3 components
        ``H f_CRP`` [m/s²] and ``H ω_IH`` [rad/s].
    """
    return _cue_kernel(xp, _constants(definition), p, v, a, full=True)


def cues_sample(
    definition: SimulatorDefinition, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample :func:`specific_force` and :func:`angular_velocity` (the 100 Hz path).

    Parameters
    ----------
    definition : SimulatorDefinition
    pos, vel, acc : sequence of 9 floats or numpy.ndarray of shape (9,)
        One sample (e.g. the fields of a :class:`~mca_runtime.motion.SimCommand`).

    Returns
    -------
    f, omega : numpy.ndarray
        Shape (3,) each: ``H f_CRP`` [m/s²] (eq. 2.17) and ``H ω_IH`` [rad/s] (eq. 2.10).
    """
    f, omega = _cue_kernel(
        math,
        _constants(definition),
        as_dof_floats("pos", pos),
        as_dof_floats("vel", vel),
        as_dof_floats("acc", acc),
        full=True,
    )
    return np.array(f), np.array(omega)


def simplified_specific_force_sample(
    definition: SimulatorDefinition, pos: ArrayLike, acc: ArrayLike
) -> np.ndarray:
    """Per-sample :func:`simplified_specific_force` (eq. 5.4); returns shape (3,) [m/s²]."""
    f, _ = _cue_kernel(
        math,
        _constants(definition),
        as_dof_floats("pos", pos),
        [0.0] * 9,
        as_dof_floats("acc", acc),
        full=False,
    )
    return np.array(f)


def crp_position(definition: SimulatorDefinition, pos: ArrayLike) -> np.ndarray:
    """Position of the CRP in the inertial frame, ``I r_I,CRP`` (eq. 2.11-2.12).

    ``I r_I,CRP = I r_IT + I R_T T r_TH + I R_H H r_H,CRP`` with ``T r_TH`` = neutral position
    + hexapod translation DoFs.

    Parameters
    ----------
    definition : SimulatorDefinition
    pos : array_like, shape (N, 9) or (9,)
        DoF positions [m, rad].

    Returns
    -------
    numpy.ndarray
        Shape (N, 3) (or (3,)) [m].
    """
    _, crp, r_neutral = _constants(definition)
    (p,) = dof_components(pos=pos)
    phi, theta, psi_ih = p[6], p[7], p[2] + p[8]
    r_hi = cardan_from_trig(
        np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi_ih), np.sin(psi_ih)
    )
    c, s = np.cos(p[2]), np.sin(p[2])
    rx, ry, rz = r_neutral[0] + p[3], r_neutral[1] + p[4], r_neutral[2] + p[5]
    head = mat_t_vec(r_hi, crp)  # I R_H H r_H,CRP
    return np.stack(
        (p[0] + c * rx - s * ry + head[0], p[1] + s * rx + c * ry + head[1], rz + head[2]),
        axis=-1,
    )
