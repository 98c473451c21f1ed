"""Driver variants of a course (``NAME@K``) and the average driver (thesis ch. 8.2, 8.4.1).

Ch. 8.2 measured 15 drives (3 drivers × 5) of one course: lateral acceleration and yaw rate
vary little between drives (they follow from speed and radius, eq. 8.1-8.2, on a
single-lane road), the longitudinal acceleration a lot (Table 8.2: mean variance 0.268
(m/s²)² longitudinal, 0.058 (m/s²)² lateral, 0.00014 (rad/s)² yaw): drivers brake and
accelerate at different points, with individual levels, and do not keep speed limits
exactly; steering corrections move them around in the lane (Fig. 8.6).

Variant K of a course is driven by a :class:`~mca_runtime.manoeuvres.generator.DriverStyle`
drawn from a random generator seeded by (geometry name, K), so it is a pure function of
(course, K); a relabelled course (``thesis-urban-7``) has the same drives as its base.
The draw (each value clipped to the range given):

* speed: a driver bias N(0, 3 km/h) (±6) plus N(0, 2.5 km/h) per speed target, within
  ±8 km/h; the whole speed envelope stays within ±9 km/h of the nominal driver's at the
  same road station, so that the drive stays within about ±10 km/h after jerk smoothing;
* cruise speed: the targets scaled along the road by 1 + a cubic spline through
  N(0, 5 %) knots (±10 %) every 120 m — drivers do not hold a speed exactly;
* target points: each speed target moves by N(0, 25 m) (±60 m, never past the middle to
  its neighbours): shifted braking and acceleration points;
* levels: acceleration and deceleration factors exp(N(0, 0.25)) (0.6-1.6), jerk factor
  exp(N(0, 0.2)) (0.7-1.4), lateral comfort factor exp(N(0, 0.08)) (0.85-1.15);
* lane position: a slow lane offset (cubic spline through N(0, 0.25 m) knots every
  150 m), steering corrections (N(0, 0.04 m) knots every 40 m) and curve cutting towards
  the inside (gain U(0, 12) m² times the curvature smoothed over ±15 m), limited smoothly
  to ±0.8 m by ``0.8 tanh(n / 0.8)``.

Every variant keeps the course's inertial frame and road station: its positions are the
centre line's plus the lane offset, its station is the centre line's.

Over 15 variants of ``thesis-urban`` (the thesis' 15 drives) the mean variance by road
position is 0.13 (m/s²)² for a_x, 0.033 (m/s²)² for a_y and 5e-5 (rad/s)² for the yaw
rate: the ordering and ratio (≈ 4) of Table 8.2, with about half its spread.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.course import KMH, Course
from mca_runtime.manoeuvres.generator import DriverStyle, generate_drive
from mca_runtime.manoeuvres.geometry import centreline, course_layout
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion

__all__ = ["average_drives", "variant_motion", "variant_style"]

SPEED_BAND = 9.0 * KMH
"""Bound of a variant's speed envelope around the nominal driver's [m/s]."""
_LANE_LIMIT = 0.8  # m, half the room a 1.8 m wide car has in a 3.5 m lane
_GRID = 5.0  # m, sampling of the lane-offset spline
_STANDSTILL_LENGTH = 1.0  # m of virtual road per standstill when averaging (any > 0 works)


def _factor(rng: np.random.Generator, sigma: float, low: float, high: float) -> float:
    return float(np.clip(np.exp(rng.normal(0.0, sigma)), low, high))


def _speed_wander(length: float, rng: np.random.Generator) -> CubicSpline:
    knots = np.linspace(0.0, length, max(2, int(np.ceil(length / 120.0)) + 1))
    return CubicSpline(knots, np.clip(rng.normal(0.0, 0.05, knots.size), -0.1, 0.1))


def _lane_offset(course: Course, rng: np.random.Generator) -> CubicSpline:
    path = centreline(course)
    length = float(path.length[-1])
    grid = np.linspace(0.0, length, max(4, int(np.ceil(length / _GRID)) + 1))
    offset = np.zeros_like(grid)
    for spacing, sigma in ((150.0, 0.25), (40.0, 0.04)):
        knots = np.linspace(0.0, length, max(2, int(np.ceil(length / spacing)) + 1))
        offset += CubicSpline(knots, rng.normal(0.0, sigma, knots.size))(grid)
    curvature = np.interp(grid, path.length, path.curvature)
    offset += rng.uniform(0.0, 12.0) * gaussian_filter1d(curvature, 15.0 / (grid[1] - grid[0]))
    return CubicSpline(grid, _LANE_LIMIT * np.tanh(offset / _LANE_LIMIT))


def variant_style(course: Course, k: int) -> DriverStyle:
    """Draw the driver style of variant ``k`` (≥ 0) of ``course`` (module docstring)."""
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
        raise ManoeuvreError(f"driver variant: expected an integer K >= 0, found {k!r}")
    seed = np.random.SeedSequence([zlib.crc32(course.geometry_name.encode()), int(k)])
    rng = np.random.default_rng(seed)
    layout = course_layout(course)
    stations = np.array([s for s, _ in layout.targets])
    bias = np.clip(rng.normal(0.0, 3.0), -6.0, 6.0)
    offsets = np.clip(bias + rng.normal(0.0, 2.5, stations.size), -8.0, 8.0) * KMH
    shifts = np.clip(rng.normal(0.0, 25.0, stations.size), -60.0, 60.0)
    bounds = np.concatenate([[0.0], 0.5 * (stations[:-1] + stations[1:]), [layout.length]])
    shifts = np.clip(stations + shifts, bounds[:-1], bounds[1:]) - stations
    return DriverStyle(
        speed_offsets=tuple(offsets),
        target_shifts=tuple(shifts),
        accel_scale=_factor(rng, 0.25, 0.6, 1.6),
        decel_scale=_factor(rng, 0.25, 0.6, 1.6),
        lateral_scale=_factor(rng, 0.08, 0.85, 1.15),
        jerk_scale=_factor(rng, 0.2, 0.7, 1.4),
        speed_wander=_speed_wander(layout.length, rng),
        lane_offset=_lane_offset(course, rng),
        speed_band=SPEED_BAND,
    )


def variant_motion(course: Course, k: int) -> VehicleMotion:
    """Vehicle motion of driver variant ``k`` of ``course``, named ``"<course>@<k>"``."""
    return generate_drive(course, variant_style(course, k), name=f"{course.name}@{k}").motion


def _progress(motion: VehicleMotion) -> tuple[np.ndarray, int]:
    """Strictly increasing road progress: the station, with each standstill spread out.

    A standstill (consecutive samples with equal station) becomes a stretch of
    :data:`_STANDSTILL_LENGTH` of virtual road, so that drives are aligned by station
    while moving and by the fraction of their dwell time while standing.
    """
    s = motion.s
    starts = np.flatnonzero(np.concatenate([[True], np.diff(s) != 0]))
    lengths = np.diff(np.append(starts, s.size))
    run = np.repeat(np.arange(starts.size), lengths)
    standing = lengths >= 2
    before = np.cumsum(standing) - standing
    fraction = np.where(standing[run],
                        (np.arange(s.size) - starts[run]) / np.maximum(lengths[run] - 1, 1), 0.0)
    return s + _STANDSTILL_LENGTH * (before[run] + fraction), int(standing.sum())


def average_drives(drives: Sequence[VehicleMotion], name: str | None = None) -> VehicleMotion:
    """Average several drives of one course, aligned by road position (the average driver).

    Every signal of every drive is interpolated at the road progress of the first drive
    (its stations while moving; its standstills by fraction of the dwell), averaged over
    the drives, and resampled at :data:`SAMPLE_TIME` on the averaged time axis (ch. 8.4.1:
    a representative mean speed and a representative lane position, Fig. 8.6). Times
    are taken from each drive's start.

    Parameters
    ----------
    drives : sequence of VehicleMotion
        Drives of the same course (same stations, same stops).
    name : str, optional
        Name of the result (default ``"<first drive's course>@mean"``).

    Raises
    ------
    ManoeuvreError
        If no drive is given or the drives do not cover the same road.
    """
    if not drives:
        raise ManoeuvreError("average_drives: expected at least one drive, found none")
    reference, stops = _progress(drives[0])
    length = drives[0].s[-1]
    columns = []
    for index, drive in enumerate(drives):
        progress, drive_stops = _progress(drive)
        if drive_stops != stops or abs(drive.s[-1] - length) > 0.01 * length + 1.0:
            raise ManoeuvreError(
                f"average_drives: drive {index} ({drive.name}) covers 0-{drive.s[-1]:.1f} m "
                f"with {drive_stops} standstills, drive 0 ({drives[0].name}) 0-{length:.1f} m "
                f"with {stops}: expected drives of the same course"
            )
        values = np.column_stack([drive.t - drive.t[0], drive.f, drive.omega, drive.p,
                                  drive.heading, drive.speed, drive.s])
        columns.append(np.column_stack([np.interp(reference, progress, v) for v in values.T]))
    mean = np.mean(columns, axis=0)
    t_mean = mean[:, 0]
    t = np.arange(int(np.floor(t_mean[-1] / SAMPLE_TIME + 1e-9)) + 1) * SAMPLE_TIME
    resampled = np.column_stack([np.interp(t, t_mean, v) for v in mean[:, 1:].T])
    hold = np.clip(np.searchsorted(t_mean, t + 1e-9, side="right") - 1, 0, t_mean.size - 1)
    base = drives[0].name.split("@")[0]
    return VehicleMotion(
        t=t, f=resampled[:, 0:3], omega=resampled[:, 3:6], p=resampled[:, 6:9],
        heading=resampled[:, 9], speed=resampled[:, 10], s=np.maximum.accumulate(resampled[:, 11]),
        section=drives[0].section[hold], name=name or f"{base}@mean",
        section_names=drives[0].section_names,
    )
