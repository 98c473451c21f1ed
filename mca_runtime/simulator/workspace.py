"""Workspace check: DoF limits (Table 2.2) and actuator stroke, velocity, acceleration limits.

A simulator command is feasible when every DoF stays within its position, velocity and
acceleration limit and every actuator within its stroke ``[q_min, q_max]``, velocity and
acceleration limit (the constraints of eq. 5.69). Each limit's *usage* is the fraction of it
used — ``|value| / limit`` for the symmetric DoF, velocity and acceleration limits and
``|q − q_mid| / (q_max − q_mid)`` for the stroke — so 1 is at the limit and a peak usage
summarises how much of each limit a trajectory needs.

:func:`check_workspace` checks a trajectory (batch); :func:`check_sample` one command of the
100 Hz loop (same rules, Python floats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.exceptions import MotionDataError
from mca_runtime.motion import DOF_NAMES, N_DOF
from mca_runtime.simulator._components import as_dof_arrays, as_dof_floats
from mca_runtime.simulator.actuators import ActuatorSample, ActuatorStates, actuator_states
from mca_runtime.simulator.definition import ANGULAR_DOFS, SimulatorDefinition

__all__ = [
    "LEVELS",
    "SampleCheck",
    "Violation",
    "WorkspaceCheck",
    "check_sample",
    "check_workspace",
]

LEVELS = ("position", "velocity", "acceleration")
"""The three levels of every limit; for actuators "position" is the length (stroke)."""

DEFAULT_TOLERANCE = 1e-9
"""Relative slack before a value counts as beyond its limit (absorbs round-off only)."""

_UNITS = {False: ("m", "m/s", "m/s²"), True: ("°", "°/s", "°/s²")}


@dataclass(frozen=True)
class Violation:
    """One limit exceeded.

    Attributes
    ----------
    sample : int
        Sample index (0 for :func:`check_sample`).
    subject : str
        A DoF name (``"hexapod_theta"``) or an actuator label (``"hexapod.legs[3]"``).
    level : str
        ``"position"`` (actuator: length), ``"velocity"`` or ``"acceleration"``.
    value : float
        The value found [SI: m, rad, m/s, rad/s, m/s², rad/s²].
    limit : float
        The bound crossed, with its sign (``-limit``/``+limit``, or ``q_min``/``q_max``) [SI].
    usage : float
        Fraction of the limit used (> 1).
    """

    sample: int
    subject: str
    level: str
    value: float
    limit: float
    usage: float

    def __str__(self) -> str:
        angular = self.subject in ANGULAR_DOFS
        unit = _UNITS[angular][LEVELS.index(self.level)]
        scale = 180.0 / math.pi if angular else 1.0
        what = "length" if self.level == "position" and "[" in self.subject else self.level
        relation = "above the maximum" if self.value > self.limit else "below the minimum"
        of = "of the half-stroke" if what == "length" else "of the limit"
        return (
            f"sample {self.sample}: {self.subject} {what} {self.value * scale:.4g} {unit} "
            f"{relation} {self.limit * scale:.4g} {unit} ({100 * self.usage:.1f} % {of})"
        )


@dataclass(frozen=True, eq=False)
class WorkspaceCheck:
    """Result of :func:`check_workspace` for a trajectory of N samples.

    Attributes
    ----------
    in_limits : numpy.ndarray
        Shape (N,), bool: every DoF and actuator limit holds at that sample.
    dof_usage : numpy.ndarray
        Shape (N, 3, 9): usage of each DoF limit; axis 1 is :data:`LEVELS`, axis 2
        ``DOF_NAMES``.
    actuator_usage : numpy.ndarray
        Shape (N, 3, 9): usage of each actuator limit; axis 2 is
        :attr:`SimulatorDefinition.actuator_labels` (3 tripod, then 6 hexapod).
    first_violation : Violation or None
        At the first sample out of limits, the limit used most; ``None`` if all hold.
    actuator_labels : tuple of str
        Names of the nine actuators.
    """

    in_limits: np.ndarray
    dof_usage: np.ndarray
    actuator_usage: np.ndarray
    first_violation: Violation | None
    actuator_labels: tuple[str, ...]

    @property
    def all_in_limits(self) -> bool:
        """Whether every sample is within every limit."""
        return bool(np.all(self.in_limits))

    @property
    def peak_dof_usage(self) -> np.ndarray:
        """Peak usage of each DoF limit over the trajectory, shape (3, 9)."""
        return self.dof_usage.max(axis=0)

    @property
    def peak_actuator_usage(self) -> np.ndarray:
        """Peak usage of each actuator limit over the trajectory, shape (3, 9)."""
        return self.actuator_usage.max(axis=0)

    def peak_usage(self) -> dict[str, float]:
        """Peak usage per limit, keyed ``"<DoF or actuator>.<level>"`` (for summaries)."""
        table = {}
        for names, peaks in (
            (DOF_NAMES, self.peak_dof_usage),
            (self.actuator_labels, self.peak_actuator_usage),
        ):
            for level, row in zip(LEVELS, peaks, strict=True):
                for name, value in zip(names, row.tolist(), strict=True):
                    table[f"{name}.{level}"] = value
        return table


class SampleCheck(NamedTuple):
    """Result of :func:`check_sample` for one command.

    Attributes
    ----------
    in_limits : bool
        Every DoF and actuator limit holds.
    peak_usage : float
        The largest usage of any limit (1 = at a limit).
    violation : Violation or None
        The limit used most, if beyond it.
    """

    in_limits: bool
    peak_usage: float
    violation: Violation | None


@lru_cache(maxsize=16)
def _limits(definition: SimulatorDefinition) -> tuple:
    """Centres, scales (1 / limit), bounds and names of all 54 limits, flat, as floats.

    Order: DoF position, velocity, acceleration (9 each), then actuator length, velocity,
    acceleration (9 each).
    """
    dof = definition.dof_limits
    mechanisms = (definition.tripod, definition.hexapod)
    mid = [m.mid_stroke for m in mechanisms for _ in range(m.n)]
    half = [m.half_stroke for m in mechanisms for _ in range(m.n)]
    vmax = [m.velocity_max for m in mechanisms for _ in range(m.n)]
    amax = [m.acceleration_max for m in mechanisms for _ in range(m.n)]
    bounds = [*dof.position.tolist(), *dof.velocity.tolist(), *dof.acceleration.tolist()]
    bounds += half + vmax + amax
    centres = [0.0] * (3 * N_DOF) + mid + [0.0] * (2 * N_DOF)
    subjects = list(DOF_NAMES) * 3 + list(definition.actuator_labels) * 3
    levels = [level for level in LEVELS for _ in range(N_DOF)] * 2
    return (
        tuple(centres),
        tuple(1.0 / b for b in bounds),
        tuple(bounds),
        tuple(subjects),
        tuple(levels),
    )


def _violation(limits: tuple, sample: int, index: int, value: float, usage: float) -> Violation:
    centres, _, bounds, subjects, levels = limits
    offset = value - centres[index]
    bound = math.copysign(bounds[index], offset) + centres[index]
    return Violation(sample, subjects[index], levels[index], value, bound, usage)


def check_workspace(
    definition: SimulatorDefinition,
    pos: ArrayLike,
    vel: ArrayLike,
    acc: ArrayLike,
    states: ActuatorStates | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> WorkspaceCheck:
    """Check a trajectory against every DoF and actuator limit.

    Parameters
    ----------
    definition : SimulatorDefinition
    pos, vel, acc : array_like, shape (N, 9)
        DoF positions, velocities, accelerations [m, rad; m/s, rad/s; m/s², rad/s²].
    states : ActuatorStates, optional
        The actuator states of this trajectory if already computed (else computed here).
    tolerance : float
        Relative slack: a value beyond its limit by less than ``tolerance × limit`` passes.

    Returns
    -------
    WorkspaceCheck
    """
    pos, vel, acc = as_dof_arrays(
        pos=np.atleast_2d(pos), vel=np.atleast_2d(vel), acc=np.atleast_2d(acc)
    )
    dof = np.stack((pos, vel, acc), axis=1)  # (N, 3, 9)
    if states is None:
        states = actuator_states(definition, pos, vel, acc)
    actuator = np.stack((states.length, states.vel, states.acc), axis=1)  # (N, 3, 9)
    if actuator.shape != dof.shape:
        raise MotionDataError(
            f"states: expected actuator states of {dof.shape[0]} samples, got {actuator.shape[0]}"
        )
    limits = _limits(definition)
    centres, scales = (np.array(x).reshape(2, 3, N_DOF) for x in limits[:2])
    values = np.stack((dof, actuator), axis=1)  # (N, 2, 3, 9)
    usage = np.abs(values - centres) * scales
    flat = np.nan_to_num(usage.reshape(usage.shape[0], -1), nan=np.inf)
    in_limits = np.all(flat <= 1.0 + tolerance, axis=1)
    first = None
    if not np.all(in_limits):
        sample = int(np.argmin(in_limits))
        index = int(np.argmax(flat[sample]))
        value = float(values.reshape(values.shape[0], -1)[sample, index])
        first = _violation(limits, sample, index, value, float(flat[sample, index]))
    return WorkspaceCheck(
        in_limits=in_limits,
        dof_usage=usage[:, 0],
        actuator_usage=usage[:, 1],
        first_violation=first,
        actuator_labels=definition.actuator_labels,
    )


def check_sample(
    definition: SimulatorDefinition,
    pos: ArrayLike,
    vel: ArrayLike,
    acc: ArrayLike,
    states: ActuatorSample,
    tolerance: float = DEFAULT_TOLERANCE,
) -> SampleCheck:
    """Per-sample :func:`check_workspace` (the 100 Hz path).

    Parameters
    ----------
    definition : SimulatorDefinition
    pos, vel, acc : sequence of 9 floats or numpy.ndarray of shape (9,)
        The command [m, rad; m/s, rad/s; m/s², rad/s²].
    states : ActuatorSample
        Its actuator states (:func:`~mca_runtime.simulator.actuators.actuator_sample`).
    tolerance : float
        Relative slack, as in :func:`check_workspace`.

    Returns
    -------
    SampleCheck
    """
    limits = _limits(definition)
    centres, scales = limits[0], limits[1]
    values = (
        *as_dof_floats("pos", pos),
        *as_dof_floats("vel", vel),
        *as_dof_floats("acc", acc),
        *states.tripod_length,
        *states.hexapod_length,
        *states.tripod_vel,
        *states.hexapod_vel,
        *states.tripod_acc,
        *states.hexapod_acc,
    )
    usage = [abs(x - c) * s for x, c, s in zip(values, centres, scales, strict=True)]
    if math.isnan(sum(usage)):
        usage = [math.inf if math.isnan(u) else u for u in usage]
    peak = max(usage)
    if peak <= 1.0 + tolerance:
        return SampleCheck(True, peak, None)
    index = usage.index(peak)
    return SampleCheck(False, peak, _violation(limits, 0, index, values[index], peak))
