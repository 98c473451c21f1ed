"""Component-wise 3-vector algebra for the kinematic kernels: one code path, two speeds.

The kernels of :mod:`mca_runtime.simulator.kinematics` and :mod:`mca_runtime.simulator.actuators`
are written on scalar components and take a math namespace ``xp``. Called with Python floats and the
:mod:`math` module they are the per-sample path of the 100 Hz loop (no array allocation, no
broadcasting overhead); called with arrays of shape (N,) and :mod:`numpy` they are the
vectorised batch path. Both paths evaluate the same formulas.

Vectors are 3-tuples of components; matrices are row-major 9-tuples.
"""

from __future__ import annotations

import numpy as np

from mca_runtime.exceptions import MotionDataError
from mca_runtime.motion import N_DOF

__all__ = [
    "as_dof_array",
    "as_dof_arrays",
    "as_dof_floats",
    "cardan_from_trig",
    "cross",
    "dof_components",
    "dot",
    "mat_t_vec",
    "mat_vec",
]


def cardan_from_trig(cphi, sphi, cth, sth, cpsi, spsi) -> tuple:
    """Return ``N R_I = Rx(φ) Ry(θ) Rz(ψ)`` (eq. 2.1, A.4), row-major, from cos and sin."""
    return (
        cpsi * cth,
        cth * spsi,
        -sth,
        cpsi * sphi * sth - cphi * spsi,
        cphi * cpsi + sphi * spsi * sth,
        cth * sphi,
        sphi * spsi + cphi * cpsi * sth,
        cphi * spsi * sth - cpsi * sphi,
        cphi * cth,
    )


def mat_vec(m: tuple, v: tuple) -> tuple:
    """Return ``M v`` for a row-major 9-tuple ``M``."""
    return (
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    )


def mat_t_vec(m: tuple, v: tuple) -> tuple:
    """Return ``Mᵀ v`` for a row-major 9-tuple ``M``."""
    return (
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2],
    )


def cross(a: tuple, b: tuple) -> tuple:
    """Return ``a × b`` (``skew(a) @ b``, eq. 2.6)."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def dot(a: tuple, b: tuple):
    """Return ``aᵀ b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def as_dof_array(name: str, value: object) -> np.ndarray:
    """``value`` as a float array of shape (..., 9), checked finite (batch path input)."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0 or array.shape[-1] != N_DOF:
        raise MotionDataError(f"{name}: expected an array of shape (N, {N_DOF}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise MotionDataError(
            f"{name}: non-finite value at index {np.argwhere(~np.isfinite(array))[0]}"
        )
    return array


def as_dof_floats(name: str, value: object) -> list[float]:
    """``value`` (nine numbers: a list or an array of shape (9,)) as a list of floats."""
    floats = value.tolist() if isinstance(value, np.ndarray) else [float(v) for v in value]
    if len(floats) != N_DOF or isinstance(floats[0], list):
        raise MotionDataError(f"{name}: expected {N_DOF} numbers, got {np.shape(value)}")
    return floats


def as_dof_arrays(**arrays: object) -> list[np.ndarray]:
    """Check named arrays of shape (..., 9) that must share one shape; return them in order."""
    checked = {name: as_dof_array(name, value) for name, value in arrays.items()}
    if len({array.shape for array in checked.values()}) > 1:
        found = ", ".join(f"{name} {array.shape}" for name, array in checked.items())
        raise MotionDataError(f"expected arrays of one shape, got {found}")
    return list(checked.values())


def dof_components(**arrays: object) -> list[list[np.ndarray]]:
    """Check named (..., 9) arrays (:func:`as_dof_arrays`) and split each into its columns.

    Returns one list of nine contiguous arrays per argument, in argument order: the inputs
    of a numpy kernel.
    """
    return [list(np.moveaxis(array, -1, 0).copy()) for array in as_dof_arrays(**arrays)]
