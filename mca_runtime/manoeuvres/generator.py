"""Vehicle motion at the driver's head from a course: the course generator.

Pipeline (all vectorised; a 5-min course takes a fraction of a second):

1. **Speed envelope** v(ℓ) on the path nodes: the minimum of the speed targets, the
   curvature limit ``v²|κ| ≤ a_y,max`` (eq. 8.1) approached with the driver's deceleration,
   the braking curves into lower targets (each target's deceleration), stops and the end,
   then the forward pass with the acceleration limits. Each pass is the closed-form
   min-plus recursion on v², e.g. ``w_i = C_i + min_{j≤i}(L_j − C_j)`` with
   ``C_i = Σ_{k<i} 2 a_k Δℓ_k``.
2. **Time**: ``Δt = 2 Δℓ / (v_i + v_{i+1})`` (exact for piecewise-constant acceleration),
   standstill plateaus inserted at stops, resampled to :data:`SAMPLE_TIME`.
3. **Jerk limit**: a centred moving average of width ``W = (a_max + d_max) / j_max``
   over v(t). The derivative of the average is a difference quotient over W, so the jerk
   is bounded by (range of a within W) / W ≤ j_max; accelerations become trapezoids. The
   average preserves the distance driven up to any standstill, so stops stay where they
   are; plateaus are lengthened by W so that each standstill lasts its dwell time.
4. **Kinematics** along the path (no side slip; V at the driver's head, lever arms to the
   roll axis neglected): ``ψ̇ = vκ`` (eq. 8.2), ``γ̇ = vκ_v``, velocity ``v t̂`` with
   ``t̂ = [cγ cψ, cγ sψ, sγ]``, all integrated in time with the trapezoidal rule;
   acceleration ``a_I = v̇ t̂ + v²(κ cγ n̂_h + κ_v n̂_v)`` (so ``a_y = v²κ``, eq. 8.1); pitch
   from the road grade ``θ = −γ`` (ISO 8855: nose up is negative θ); roll by the
   first-order model ``τ φ̇ + φ = K a_y`` (trapezoidal/Tustin discretisation), where
   ``K > 0`` rolls the body outwards: in a left turn the right side dips, which is
   ``φ > 0`` because V's y axis (to the left) then points upwards.
5. **Specific force and angular velocity in V**: ``f = R(φ, θ, ψ) (a_I + [0, 0, g])``
   (eq. 2.1, gravity included, f_z = +g at rest) and ``ω = J_ω(φ, θ) β̇`` (eq. A.14).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.ndimage import uniform_filter1d
from scipy.signal import lfilter

from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.course import Course, DriverParameters, VehicleParameters
from mca_runtime.manoeuvres.geometry import Layout, Path, centreline, course_layout, offset_path
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion
from mca_runtime.simulator.rotations import cardan_matrix, omega_body_jacobian

__all__ = ["GRAVITY", "CourseDrive", "DriverStyle", "course_motion", "generate_drive"]

GRAVITY = 9.81
"""Gravitational acceleration of the vehicle reference [m/s²] (the thesis' value)."""


@dataclass(frozen=True)
class DriverStyle:
    """How one driver departs from the nominal driver of a course (ch. 8.2).

    The default is the nominal driver. Tuples are indexed like the course's speed targets
    (empty = no change); the first target, at the start, never moves.
    """

    speed_offsets: tuple[float, ...] = ()
    """Added to each speed target [m/s]."""
    target_shifts: tuple[float, ...] = ()
    """Moves each speed target along the road [m] (< 0: earlier braking/acceleration)."""
    accel_scale: float = 1.0
    """Factor on every acceleration limit."""
    decel_scale: float = 1.0
    """Factor on every deceleration limit."""
    lateral_scale: float = 1.0
    """Factor on the comfort limit of the lateral acceleration."""
    jerk_scale: float = 1.0
    """Factor on the jerk limit."""
    speed_wander: Callable[[np.ndarray], np.ndarray] | None = None
    """Relative deviation of the cruise speed from the targets along the road,
    ``speed_wander(s)`` (e.g. 0.03: 3 % faster); applies to the targets, not to the
    curvature limit; None: none."""
    lane_offset: Callable[[np.ndarray, int], np.ndarray] | None = None
    """Lateral offset n(s) from the centre line and its derivatives, ``lane_offset(s, nu)``
    [m] (> 0 to the left); None keeps the centre line."""
    speed_band: float | None = None
    """If set, the speed envelope stays within ± this of the nominal driver's at the same
    road station [m/s]."""


@dataclass(frozen=True, eq=False)
class CourseDrive:
    """A generated drive: the vehicle motion plus the quantities it was built from.

    All arrays have one entry per sample of ``motion``.
    """

    motion: VehicleMotion
    """The vehicle motion at the driver's head."""
    angles: np.ndarray
    """Cardan angles [φ, θ, ψ] of V in I, shape (N, 3) [rad]."""
    angle_rates: np.ndarray
    """Their rates [φ̇, θ̇, ψ̇], shape (N, 3) [rad/s]."""
    acceleration: np.ndarray
    """Acceleration of the driver's head in I, shape (N, 3) [m/s²]."""
    longitudinal_acceleration: np.ndarray
    """dv/dt [m/s²]."""
    lateral_acceleration: np.ndarray
    """v²κ cos γ, the input of the roll model [m/s²]."""
    curvature: np.ndarray
    """Path curvature κ [1/m]."""
    vertical_curvature: np.ndarray
    """Vertical path curvature κ_v [1/m]."""
    grade: np.ndarray
    """Road grade angle γ [rad] (> 0 uphill)."""
    path_length: np.ndarray
    """Distance travelled along the driver's path ℓ [m]."""
    smoothing_window: float
    """Width W of the jerk-limiting moving average [s]."""


@dataclass(frozen=True)
class _Targets:
    """Speed targets as arrays along the path: station, path length, speed, limits."""

    station: np.ndarray
    ell: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    decel: np.ndarray


def _targets(layout: Layout, path: Path, driver: DriverParameters, style: DriverStyle) -> _Targets:
    count = len(layout.targets)
    for label, values in (("speed_offsets", style.speed_offsets),
                          ("target_shifts", style.target_shifts)):
        if values and len(values) != count:
            raise ManoeuvreError(
                f"driver style {label}: expected {count} values (one per speed target), "
                f"found {len(values)}"
            )
    station = np.array([s for s, _ in layout.targets])
    if style.target_shifts:
        shifted = station + np.asarray(style.target_shifts)
        shifted[station == 0.0] = 0.0
        station = np.clip(shifted, 0.0, layout.length)
        if np.any(np.diff(station) < 0):
            raise ManoeuvreError("driver style target_shifts: targets would change order")
    speed = np.array([t.speed for _, t in layout.targets])
    if style.speed_offsets:
        speed = np.maximum(speed + np.asarray(style.speed_offsets), 1.0)
    accel = np.array([driver.accel if t.accel is None else t.accel for _, t in layout.targets])
    decel = np.array([driver.decel if t.decel is None else t.decel for _, t in layout.targets])
    return _Targets(station, np.interp(station, path.station, path.length), speed,
                    accel * style.accel_scale, decel * style.decel_scale)


def _backward(limit: np.ndarray, ell: np.ndarray, decel: float) -> np.ndarray:
    """Largest w = v² ≤ limit that can brake into every later limit with ``decel``."""
    cumulative = 2.0 * decel * ell
    return np.minimum.accumulate((limit + cumulative)[::-1])[::-1] - cumulative


def _forward(limit: np.ndarray, ell: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Largest w = v² ≤ limit reachable from rest with the node-wise ``accel``."""
    cumulative = np.concatenate([[0.0], np.cumsum(2.0 * accel[:-1] * np.diff(ell))])
    return cumulative + np.minimum.accumulate(limit - cumulative)


def _speed_envelope(path: Path, layout: Layout, driver: DriverParameters,
                    style: DriverStyle) -> np.ndarray:
    """Speed envelope v at the path nodes [m/s] (steps 1 of the module docstring)."""
    ell = path.length
    targets = _targets(layout, path, driver, style)
    active = np.searchsorted(targets.station, path.station, side="right") - 1
    cruise = targets.speed[active]
    if style.speed_wander is not None:
        cruise = cruise * (1.0 + style.speed_wander(path.station))
    limit = cruise**2
    decel = driver.decel * style.decel_scale
    lateral = driver.lateral * style.lateral_scale
    with np.errstate(divide="ignore"):
        curve_limit = lateral / np.abs(path.curvature)
    limit = np.minimum(limit, _backward(curve_limit, ell, decel))
    for ell_j, speed_j, decel_j in zip(targets.ell, targets.speed, targets.decel, strict=True):
        before = ell < ell_j
        limit[before] = np.minimum(limit[before], speed_j**2 + 2 * decel_j * (ell_j - ell[before]))
    stop_nodes = [*_stop_nodes(path, layout), ell.size - 1]
    for node in stop_nodes:
        limit[: node + 1] = np.minimum(limit[: node + 1], 2 * decel * (ell[node] - ell[: node + 1]))
    limit[0] = 0.0
    return np.sqrt(np.maximum(_forward(limit, ell, targets.accel[active]), 0.0))


def _stop_nodes(path: Path, layout: Layout) -> list[int]:
    return [int(np.searchsorted(path.station, station)) for station, _ in layout.stops]


def _time_profile(path: Path, layout: Layout, v_nodes: np.ndarray, window: float):
    """Uniformly sampled envelope speed with standstill plateaus (step 2)."""
    ell = path.length
    mean = v_nodes[:-1] + v_nodes[1:]
    if np.any(mean <= 0):
        node = int(np.argmax(mean <= 0))
        raise ManoeuvreError(f"course stands still between stations {path.station[node]:.1f} "
                             f"and {path.station[node + 1]:.1f} m (speed target 0?)")
    t_nodes = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(ell) / mean)])
    dwell = dict.fromkeys((0, ell.size - 1), 0.0)
    for node, (_, seconds) in zip(_stop_nodes(path, layout), layout.stops, strict=True):
        dwell[node] = seconds
    times, speeds, shift = [], [], 0.0
    previous = 0
    for node in sorted(dwell):
        edge = node in (0, ell.size - 1)
        times.append(t_nodes[previous:node + 1] + shift)
        speeds.append(v_nodes[previous:node + 1])
        shift += dwell[node] + (0.5 if edge else 1.0) * window
        times.append(np.array([t_nodes[node] + shift]))
        speeds.append(np.array([0.0]))
        previous = node + 1
    t_all, v_all = np.concatenate(times), np.concatenate(speeds)
    t = np.arange(int(np.floor(t_all[-1] / SAMPLE_TIME + 1e-9)) + 1) * SAMPLE_TIME
    return t, np.interp(t, t_all, v_all)


def generate_drive(course: Course, style: DriverStyle | None = None,
                   name: str | None = None) -> CourseDrive:
    """Drive ``course`` with the nominal driver or a driver ``style``; sampled at 100 Hz.

    Parameters
    ----------
    course : Course
        The course.
    style : DriverStyle, optional
        A driver's deviations from the nominal driver.
    name : str, optional
        Name of the motion (default: the course name).

    Returns
    -------
    CourseDrive
        The motion and its building blocks (see the module docstring for the equations).
    """
    style = style or DriverStyle()
    layout = course_layout(course)
    base = centreline(course)
    path = offset_path(base, style.lane_offset) if style.lane_offset else base
    driver = course.driver
    v_nodes = _speed_envelope(path, layout, driver, style)
    if style.speed_band is not None:
        nominal = _speed_envelope(base, layout, driver, DriverStyle())
        v_nodes = np.clip(v_nodes, nominal - style.speed_band, nominal + style.speed_band)
    accel_max = max([driver.accel, *(t.accel or 0.0 for _, t in layout.targets)])
    decel_max = max([driver.decel, *(t.decel or 0.0 for _, t in layout.targets)])
    window = ((accel_max * style.accel_scale + decel_max * style.decel_scale)
              / (driver.jerk * style.jerk_scale))
    t, v_envelope = _time_profile(path, layout, v_nodes, window)
    size = max(1, round(window / SAMPLE_TIME)) | 1
    speed = np.maximum(uniform_filter1d(v_envelope, size=size, mode="constant", cval=0.0), 0.0)
    ell = cumulative_trapezoid(speed, dx=SAMPLE_TIME, initial=0.0)
    speed *= path.length[-1] / ell[-1]  # removes the O(dt²) resampling error of the distance
    ell *= path.length[-1] / ell[-1]
    return _kinematics(course, layout, path, t, speed, ell, window,
                       name or course.name)


def _kinematics(course: Course, layout: Layout, path: Path, t: np.ndarray, speed: np.ndarray,
                ell: np.ndarray, window: float, name: str) -> CourseDrive:
    """Compute steps 4-5 of the module docstring."""
    dt = SAMPLE_TIME
    accel = np.gradient(speed, dt)
    kappa = np.interp(ell, path.length, path.curvature)
    kappa_v = np.interp(ell, path.length, path.vertical_curvature)
    station = np.interp(ell, path.length, path.station)
    yaw_rate, grade_rate = speed * kappa, speed * kappa_v
    psi = path.heading[0] + cumulative_trapezoid(yaw_rate, dx=dt, initial=0.0)
    grade = path.grade[0] + cumulative_trapezoid(grade_rate, dx=dt, initial=0.0)
    c_psi, s_psi, c_gr, s_gr = np.cos(psi), np.sin(psi), np.cos(grade), np.sin(grade)
    tangent = np.column_stack([c_gr * c_psi, c_gr * s_psi, s_gr])
    normal_h = np.column_stack([-s_psi, c_psi, np.zeros_like(psi)])
    normal_v = np.column_stack([-s_gr * c_psi, -s_gr * s_psi, c_gr])
    position = path.position[0] + cumulative_trapezoid(speed[:, None] * tangent, dx=dt,
                                                       axis=0, initial=0.0)
    lateral = speed**2 * kappa * c_gr
    acceleration = (accel[:, None] * tangent + lateral[:, None] * normal_h
                    + (speed**2 * kappa_v)[:, None] * normal_v)
    roll, roll_rate = _roll(lateral, course.vehicle, dt)
    angles = np.column_stack([roll, -grade, psi])
    rates = np.column_stack([roll_rate, -grade_rate, yaw_rate])
    rotation = cardan_matrix(roll, -grade, psi)
    f = np.einsum("nij,nj->ni", rotation, acceleration + np.array([0.0, 0.0, GRAVITY]))
    omega = np.einsum("nij,nj->ni", omega_body_jacobian(roll, -grade), rates)
    motion = VehicleMotion(
        t=t, f=f, omega=omega, p=position, heading=psi, speed=speed, s=station,
        section=layout.section_at(station), name=name, section_names=course.rated_sections,
    )
    return CourseDrive(motion, angles, rates, acceleration, accel, lateral, kappa, kappa_v,
                       grade, ell, window)


def _roll(lateral: np.ndarray, vehicle: VehicleParameters, dt: float):
    """Roll angle and rate of ``τ φ̇ + φ = K a_y`` (Tustin), from rest."""
    tau, gain = vehicle.roll_time_constant, vehicle.roll_gain
    c = dt / (2.0 * tau)
    roll = lfilter([c * gain / (1 + c), c * gain / (1 + c)], [1.0, -(1 - c) / (1 + c)], lateral)
    return roll, (gain * lateral - roll) / tau


def course_motion(course: Course, style: DriverStyle | None = None) -> VehicleMotion:
    """Return the vehicle motion of ``course`` (see :func:`generate_drive`)."""
    return generate_drive(course, style).motion
