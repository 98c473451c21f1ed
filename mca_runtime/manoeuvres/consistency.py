"""Physical consistency of vehicle motion, checked from its own columns only.

Whatever produced a :class:`~mca_runtime.motion.VehicleMotion` (the course generator, a
CSV file, a recorded drive), its channels must describe one rigid motion. From position,
heading and speed the checks reconstruct the Cardan angles: ψ = heading; grade γ from
the climb of the path, θ = −γ (no side slip, pitch follows the road); roll φ by
integrating the first row of eq. A.14, ``φ̇ = ω_x + sin θ ψ̇``, from φ = 0 at the start.
Then (central differences, 100 Hz):

==========================  ==========================================================
check                       compares
==========================  ==========================================================
``station rate``            ds/dt with the speed (exact on the centre line; a driver
                            offset by n from it has ds/dt = v / (1 − nκ))
``path speed``              |dp/dt| with the speed
``path heading``            the direction of dp/dt with the heading (while moving)
``pitch rate, yaw rate``    ω_y, ω_z with ``J_ω(φ, θ) β̇`` (eq. A.14)
``specific force``          f with ``R(φ, θ, ψ) (p̈ + [0, 0, g])`` (eq. 2.1)
``longitudinal (dv/dt)``    t̂·p̈ with dv/dt
``lateral (v²κ)``           the horizontal normal component of p̈ with ``v ψ̇ cos γ``
                            (= v²κ cos γ, eq. 8.1-8.2)
``speed change (∫a_x dt)``  ∫(f_x − g sin γ) dt with v_end − v_start
``at rest (f_z = g)``       |f| with g while the speed is 0
==========================  ==========================================================

The default :class:`Tolerances` are what the finite differences resolve: a central
difference errs by about ``Δ(next derivative) · dt / 4`` where a rate steps, e.g. the
steering rate at the ends of clothoids and lane changes (0.003 rad/s in yaw rate, 0.07 m/s²
in specific force for the 50 km/h double lane change); a sign, scale or frame error is
orders of magnitude larger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid, trapezoid

from mca_runtime.manoeuvres.generator import GRAVITY
from mca_runtime.motion import VehicleMotion
from mca_runtime.simulator.rotations import cardan_matrix, omega_body_jacobian

__all__ = ["ConsistencyCheck", "Tolerances", "check_consistency"]

_MOVING = 1.0  # m/s: direction-based checks use samples faster than this


@dataclass(frozen=True)
class Tolerances:
    """Largest accepted residuals of :func:`check_consistency`."""

    station_rate: float = 0.01
    """|ds/dt − v| [m/s]."""
    path_speed: float = 0.01
    """||dp/dt| − v| [m/s]."""
    path_heading: float = 2e-3
    """Heading vs direction of dp/dt [rad]."""
    angular_rate: float = 5e-3
    """ω_y, ω_z vs J_ω β̇ [rad/s]."""
    specific_force: float = 0.1
    """|f − R (p̈ + g e_z)| [m/s²]."""
    acceleration: float = 0.05
    """dv/dt and v²κ checks [m/s²]."""
    speed_change: float = 0.02
    """|∫a_x dt − Δv| [m/s]."""
    at_rest: float = 0.01
    """||f| − g| at standstill [m/s²]."""


@dataclass(frozen=True)
class ConsistencyCheck:
    """One check: its largest residual, the tolerance and whether it passed."""

    name: str
    residual: float
    tolerance: float
    unit: str

    @property
    def passed(self) -> bool:
        """True if the residual is within the tolerance."""
        return bool(self.residual <= self.tolerance)


def _grade(velocity: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Grade angle from the velocity while moving, held across standstills."""
    grade = np.arctan2(velocity[:, 2], np.hypot(velocity[:, 0], velocity[:, 1]))
    index = np.where(moving, np.arange(grade.size), 0)
    np.maximum.accumulate(index, out=index)
    held = grade[index]
    held[~moving & (np.cumsum(moving) == 0)] = 0.0
    return held


def check_consistency(motion: VehicleMotion, tolerances: Tolerances | None = None
                      ) -> list[ConsistencyCheck]:
    """Check that the channels of ``motion`` describe one rigid motion (module docstring).

    Parameters
    ----------
    motion : VehicleMotion
        The drive.
    tolerances : Tolerances, optional
        Accepted residuals (defaults: what a generated 100 Hz drive meets).

    Returns
    -------
    list of ConsistencyCheck
        One entry per check, in the order of the module docstring.
    """
    tol = tolerances or Tolerances()
    dt = motion.dt
    v, psi = motion.speed, motion.heading
    velocity = np.gradient(motion.p, dt, axis=0)
    accel = np.gradient(velocity, dt, axis=0)
    inner = slice(2, -2)  # one-sided differences at the ends are first order only
    moving = v > _MOVING
    grade = _grade(velocity, moving)
    theta = -grade
    psi_rate = np.gradient(psi, dt)
    theta_rate = np.gradient(theta, dt)
    phi = cumulative_trapezoid(motion.omega[:, 0] + np.sin(theta) * psi_rate, dx=dt,
                               initial=0.0)
    rates = np.column_stack([np.gradient(phi, dt), theta_rate, psi_rate])
    omega_expected = np.einsum("nij,nj->ni", omega_body_jacobian(phi, theta), rates)
    rotation = cardan_matrix(phi, theta, psi)
    f_expected = np.einsum("nij,nj->ni", rotation, accel + np.array([0.0, 0.0, GRAVITY]))
    tangent = np.column_stack([np.cos(grade) * np.cos(psi), np.cos(grade) * np.sin(psi),
                               np.sin(grade)])
    normal = np.column_stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)])
    heading_error = np.angle(np.exp(1j * (np.arctan2(velocity[:, 1], velocity[:, 0]) - psi)))
    long_acc = motion.f[:, 0] - GRAVITY * np.sin(grade)
    at_rest = v == 0.0

    def worst(values: np.ndarray, mask: np.ndarray | None = None) -> float:
        values = np.abs(values[inner]) if mask is None else np.abs(values[inner][mask[inner]])
        return float(values.max()) if values.size else 0.0

    return [
        ConsistencyCheck("station rate", worst(np.gradient(motion.s, dt) - v),
                         tol.station_rate, "m/s"),
        ConsistencyCheck("path speed", worst(np.linalg.norm(velocity, axis=1) - v),
                         tol.path_speed, "m/s"),
        ConsistencyCheck("path heading", worst(heading_error, moving), tol.path_heading, "rad"),
        ConsistencyCheck("pitch rate", worst(motion.omega[:, 1] - omega_expected[:, 1]),
                         tol.angular_rate, "rad/s"),
        ConsistencyCheck("yaw rate", worst(motion.omega[:, 2] - omega_expected[:, 2]),
                         tol.angular_rate, "rad/s"),
        ConsistencyCheck("specific force", worst(np.linalg.norm(motion.f - f_expected, axis=1)),
                         tol.specific_force, "m/s²"),
        ConsistencyCheck("longitudinal (dv/dt)",
                         worst(np.einsum("ni,ni->n", tangent, accel) - np.gradient(v, dt)),
                         tol.acceleration, "m/s²"),
        ConsistencyCheck("lateral (v²κ)",
                         worst(np.einsum("ni,ni->n", normal, accel)
                               - v * psi_rate * np.cos(grade)),
                         tol.acceleration, "m/s²"),
        ConsistencyCheck("speed change (∫a_x dt)",
                         abs(trapezoid(long_acc, dx=dt) - (v[-1] - v[0])),
                         tol.speed_change, "m/s"),
        ConsistencyCheck("at rest (f_z = g)",
                         worst(np.linalg.norm(motion.f, axis=1) - GRAVITY, at_rest),
                         tol.at_rest, "m/s²"),
    ]
