"""Geometry of the 3-D view of a replayed trial: platform poses, leg end points, drawing sizes.

Poses follow the thesis frames (ch. 2.4-2.5): the tripod pose ``I r_IT`` (x, y) and ``ψ_IT``
in I, the hexapod pose relative to T, ``T r_TH`` = neutral position + (x, y, z) and the
Cardan angles ``β_TH``. The Cardan matrix ``R = Rx Ry Rz`` (eq. 2.1) maps parent into body
coordinates, so a body's rotation *into its parent frame* — what a scene graph stores — is
``Rᵀ``; it is returned as a unit quaternion ``xyzw``.

The thesis gives no platform dimensions; the drawn sizes are derived from the joint
coordinates of the simulator definition and are for drawing only (:func:`drawing_sizes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.rotations import cardan_matrix, rot_z

__all__ = ["DrawingSizes", "PlatformPoses", "drawing_sizes", "leg_end_points", "platform_poses"]


@dataclass(frozen=True, eq=False)
class PlatformPoses:
    """Poses of the tripod platform in I and of the hexapod platform in T over time.

    Attributes
    ----------
    tripod_translation : numpy.ndarray, shape (N, 3)
        ``I r_IT`` [m] (z = 0: the tripod moves in the plane).
    tripod_quat_xyzw : numpy.ndarray, shape (N, 4)
        Rotation of T into I, ``Rz(ψ_IT)ᵀ``.
    hexapod_translation : numpy.ndarray, shape (N, 3)
        ``T r_TH`` [m]: neutral position plus the hexapod translation DoFs.
    hexapod_quat_xyzw : numpy.ndarray, shape (N, 4)
        Rotation of H into T, ``(Rx(φ) Ry(θ) Rz(ψ))ᵀ`` of ``β_TH``.
    """

    tripod_translation: np.ndarray
    tripod_quat_xyzw: np.ndarray
    hexapod_translation: np.ndarray
    hexapod_quat_xyzw: np.ndarray


def _rotations(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``I R_T`` and ``T R_H`` (body into parent), shapes (N, 3, 3), from DoF positions."""
    r_ti = rot_z(pos[:, 2]).transpose(0, 2, 1)
    r_ht = cardan_matrix(pos[:, 6], pos[:, 7], pos[:, 8]).transpose(0, 2, 1)
    return r_ti, r_ht


def platform_poses(definition: SimulatorDefinition, pos: np.ndarray) -> PlatformPoses:
    """Platform poses from the nine DoF positions (order ``DOF_NAMES``), shape (N, 9)."""
    pos = np.atleast_2d(np.asarray(pos, dtype=float))
    r_ti, r_ht = _rotations(pos)
    tripod = np.zeros((pos.shape[0], 3))
    tripod[:, :2] = pos[:, :2]
    return PlatformPoses(
        tripod_translation=tripod,
        tripod_quat_xyzw=Rotation.from_matrix(r_ti).as_quat(),
        hexapod_translation=definition.hexapod.neutral_position + pos[:, 3:6],
        hexapod_quat_xyzw=Rotation.from_matrix(r_ht).as_quat(),
    )


def leg_end_points(definition: SimulatorDefinition, pos: np.ndarray) -> np.ndarray:
    """Lower and upper joint of every actuator in the inertial frame I.

    Tripod actuators join lower joints fixed in I to upper joints in T; hexapod legs join
    lower joints in T to upper joints in H (eq. 2.19-2.20): ``I p = I r_IT + I R_T T p`` and
    ``T p = T r_TH + T R_H H p``. The distance between the two ends is the actuator length of
    eq. 2.22.

    Parameters
    ----------
    definition : SimulatorDefinition
    pos : numpy.ndarray, shape (N, 9)
        DoF positions [m, rad].

    Returns
    -------
    numpy.ndarray, shape (N, 9, 2, 3)
        ``[..., 0, :]`` lower, ``[..., 1, :]`` upper joint [m]; three tripod actuators, then
        six hexapod legs.
    """
    pos = np.atleast_2d(np.asarray(pos, dtype=float))
    n = pos.shape[0]
    r_ti, r_ht = _rotations(pos)
    r_it = np.zeros((n, 1, 3))
    r_it[:, 0, :2] = pos[:, :2]
    r_th = (definition.hexapod.neutral_position + pos[:, 3:6])[:, np.newaxis, :]

    def tripod_to_inertial(points_t: np.ndarray) -> np.ndarray:
        return r_it + np.einsum("nij,nkj->nki", r_ti, points_t)

    tripod_lower = np.broadcast_to(definition.tripod.lower, (n, 3, 3))
    tripod_upper = tripod_to_inertial(np.broadcast_to(definition.tripod.upper, (n, 3, 3)))
    hexapod_lower = tripod_to_inertial(np.broadcast_to(definition.hexapod.lower, (n, 6, 3)))
    upper_in_t = r_th + np.einsum("nij,kj->nki", r_ht, definition.hexapod.upper)
    hexapod_upper = tripod_to_inertial(upper_in_t)
    lower = np.concatenate((tripod_lower, hexapod_lower), axis=1)
    upper = np.concatenate((tripod_upper, hexapod_upper), axis=1)
    return np.stack((lower, upper), axis=2)


@dataclass(frozen=True)
class DrawingSizes:
    """Boxes drawn for floor and platforms (centres in their frames, half sizes) [m].

    Attributes
    ----------
    floor_center, floor_half_size : tuple of float
        A thin box in I under the tripod actuators' lower joints.
    tripod_center, tripod_half_size : tuple of float
        The tripod platform in T: a square plate covering its upper joints and the hexapod's
        lower joints, its top at the T origin plane.
    hexapod_center, hexapod_half_size : tuple of float
        The hexapod platform in H: a plate centred on the H origin covering the upper joints.
    """

    floor_center: tuple[float, float, float]
    floor_half_size: tuple[float, float, float]
    tripod_center: tuple[float, float, float]
    tripod_half_size: tuple[float, float, float]
    hexapod_center: tuple[float, float, float]
    hexapod_half_size: tuple[float, float, float]


_MARGIN = 0.15  # [m] plate overhang beyond the outermost joint (drawing only)
_PLATE = 0.05  # [m] half thickness of the hexapod plate (drawing only)


def drawing_sizes(definition: SimulatorDefinition) -> DrawingSizes:
    """Sizes of the drawn floor and platforms, derived from the joint coordinates."""
    joints_t = np.vstack((definition.tripod.upper, definition.hexapod.lower))
    radius_t = float(np.max(np.abs(joints_t[:, :2]))) + _MARGIN
    bottom_t = float(min(definition.tripod.upper[:, 2].min(), 0.0)) - _MARGIN
    radius_h = float(np.max(np.abs(definition.hexapod.upper[:, :2]))) + _MARGIN
    lower_i = definition.tripod.lower
    lo = lower_i[:, :2].min(axis=0) - 3 * _MARGIN
    hi = lower_i[:, :2].max(axis=0) + 3 * _MARGIN
    floor_z = float(lower_i[:, 2].min()) - _MARGIN
    return DrawingSizes(
        floor_center=(float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2), floor_z - 0.005),
        floor_half_size=(float((hi[0] - lo[0]) / 2), float((hi[1] - lo[1]) / 2), 0.005),
        tripod_center=(0.0, 0.0, bottom_t / 2),
        tripod_half_size=(radius_t, radius_t, -bottom_t / 2),
        hexapod_center=(0.0, 0.0, 0.0),
        hexapod_half_size=(radius_h, radius_h, _PLATE),
    )
