"""Road geometry of a course: section layout by road station and the driven path.

The centre line is built from curvature profiles: horizontal curvature κ(s) = dψ/ds and
vertical curvature κ_v(s) = dγ/ds along the road length s (road grade angle γ, > 0 uphill),
integrated to heading, grade and position ``dp/ds = [cγ cψ, cγ sψ, sγ]`` (x east-like,
y to the left of the start direction, z up; the course starts at the origin heading +x).
A driver's path may be offset laterally from the centre line (:func:`offset_path`); the road
station s stays the centre-line definition for every driver, so drives of one course share
their inertial frame and their stations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import cumulative_trapezoid

from mca_runtime.manoeuvres.course import (
    Course,
    Curve,
    LaneChange,
    SpeedTarget,
    Stop,
    Straight,
    VerticalCurve,
)

__all__ = ["Layout", "Path", "centreline", "course_layout", "offset_path"]

NODE_SPACING = 0.1
"""Spacing of the path nodes [m] (section boundaries and targets are added as nodes)."""


@dataclass(frozen=True, eq=False)
class Layout:
    """Where the sections of a course lie along the road station.

    Attributes
    ----------
    length : float
        Course length [m].
    starts, ends : numpy.ndarray
        Station of the start and end of each geometric section [m].
    rated : numpy.ndarray
        Rated-section id of each geometric section (0 = not rated).
    targets : tuple of (float, SpeedTarget)
        Speed targets with their stations [m].
    stops : tuple of (float, float)
        Stops as (station [m], dwell [s]); a stop at the start is a start hold, at the end
        the final standstill.
    """

    length: float
    starts: np.ndarray
    ends: np.ndarray
    rated: np.ndarray
    targets: tuple[tuple[float, SpeedTarget], ...]
    stops: tuple[tuple[float, float], ...]

    def section_at(self, station: np.ndarray) -> np.ndarray:
        """Rated-section id at each station (a boundary belongs to the section it starts)."""
        index = np.searchsorted(self.starts, station, side="right") - 1
        return self.rated[np.clip(index, 0, self.rated.size - 1)]


@dataclass(frozen=True, eq=False)
class Path:
    """A driven path sampled at nodes along its own length ℓ.

    Attributes
    ----------
    length : numpy.ndarray
        Path length ℓ at the nodes, from 0, increasing [m].
    station : numpy.ndarray
        Road station s of the nodes (centre-line length) [m].
    position : numpy.ndarray
        Node positions in the inertial frame, shape (N, 3) [m].
    heading : numpy.ndarray
        Path heading ψ [rad].
    curvature : numpy.ndarray
        κ = dψ/dℓ [1/m] (> 0 turning left).
    grade : numpy.ndarray
        Grade angle γ [rad] (> 0 uphill).
    vertical_curvature : numpy.ndarray
        κ_v = dγ/dℓ [1/m] (< 0 on a crest).
    """

    length: np.ndarray
    station: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    grade: np.ndarray
    vertical_curvature: np.ndarray


def _geometric_length(section: Straight | Curve | LaneChange | VerticalCurve) -> float:
    return section.arc_length if isinstance(section, LaneChange) else section.length


def course_layout(course: Course) -> Layout:
    """Stations of the sections, speed targets and stops of ``course``."""
    starts, ends, rated = [], [], []
    targets: list[tuple[float, SpeedTarget]] = []
    stops: list[tuple[float, float]] = []
    station = 0.0
    for section in course.sections:
        if isinstance(section, SpeedTarget):
            targets.append((station, section))
        elif isinstance(section, Stop):
            if stops and stops[-1][0] == station:
                stops[-1] = (station, stops[-1][1] + section.dwell)
            else:
                stops.append((station, section.dwell))
        else:
            starts.append(station)
            station += _geometric_length(section)
            ends.append(station)
            rated.append(section.rated)
    return Layout(
        length=station,
        starts=np.array(starts),
        ends=np.array(ends),
        rated=np.array(rated, dtype=np.int64),
        targets=tuple(targets),
        stops=tuple(stops),
    )


def _curvatures(section, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical curvature at local stations ``sigma`` of one section."""
    zero = np.zeros_like(sigma)
    if isinstance(section, Straight):
        return zero, zero
    if isinstance(section, Curve):
        peak = np.sign(section.angle) / section.radius
        ramp = section.transition
        if ramp == 0:
            return np.full_like(sigma, peak), zero
        total = section.length
        shape = np.clip(np.minimum(sigma, total - sigma) / ramp, 0.0, 1.0)
        return peak * shape, zero
    if isinstance(section, LaneChange):
        arc = section.arc_length
        return section.peak_heading * np.pi / arc * np.sin(2 * np.pi * sigma / arc), zero
    u = sigma / section.length
    shape = 0.5 * (np.cos(2 * np.pi * u) - np.cos(4 * np.pi * u))
    return zero, (1.0 if section.crest else -1.0) * shape / section.radius


@lru_cache(maxsize=16)
def centreline(course: Course) -> Path:
    """Sample the centre line of ``course`` every :data:`NODE_SPACING` metres.

    Section boundaries, speed targets and stops are nodes. Heading, grade and position are
    integrated from the curvature profiles with the trapezoidal rule (exact for the
    piecewise-linear curvature of clothoids and arcs).
    """
    layout = course_layout(course)
    marks = [layout.length, *layout.starts, *(s for s, _ in layout.targets),
             *(s for s, _ in layout.stops)]
    for section, start in zip(course.geometric_sections, layout.starts, strict=True):
        if isinstance(section, Curve):  # clothoid ends: curvature kinks, exact as nodes
            marks += [start + section.transition, start + section.length - section.transition]
    s = np.union1d(np.arange(0.0, layout.length, NODE_SPACING), np.array(marks))
    kappa = np.zeros_like(s)
    kappa_v = np.zeros_like(s)
    for section, start, end in zip(course.geometric_sections, layout.starts, layout.ends,
                                   strict=True):
        inside = (s >= start) & ((s < end) | (end == layout.length))
        kappa[inside], kappa_v[inside] = _curvatures(section, s[inside] - start)
    heading = cumulative_trapezoid(kappa, s, initial=0.0)
    grade = cumulative_trapezoid(kappa_v, s, initial=0.0)
    tangent = _tangent(heading, grade)
    position = cumulative_trapezoid(tangent, s, axis=0, initial=0.0)
    arrays = (s, s.copy(), position, heading, kappa, grade, kappa_v)
    for array in arrays:
        array.flags.writeable = False  # cached: shared by every caller
    return Path(*arrays)


def _tangent(heading: np.ndarray, grade: np.ndarray) -> np.ndarray:
    cos_grade = np.cos(grade)
    return np.column_stack(
        [cos_grade * np.cos(heading), cos_grade * np.sin(heading), np.sin(grade)]
    )


def offset_path(path: Path, offset: Callable[[np.ndarray, int], np.ndarray]) -> Path:
    """Return the path of a driver who keeps the lateral offset ``n(s)`` from ``path``.

    Parameters
    ----------
    path : Path
        The centre line (its ``length`` is the road station).
    offset : callable
        ``offset(s, nu)`` gives the offset n [m] (> 0 to the left) for ``nu = 0`` and its
        ``nu``-th derivative with respect to the station s; e.g. a
        :class:`scipy.interpolate.CubicSpline`, so that the curvature stays continuous.

    Returns
    -------
    Path
        Positions ``C(s) + n N(s)`` with the horizontal left normal N; path length, heading,
        grade and curvatures follow from ``dP/ds = (cγ − nκ) T + n' N + sγ e_z``.
    """
    s = path.length
    n, dn = offset(s, 0), offset(s, 1)
    along = np.cos(path.grade) - n * path.curvature
    horizontal = np.hypot(along, dn)
    stretch = np.hypot(horizontal, np.sin(path.grade))
    heading = path.heading + np.arctan2(dn, along)
    grade = np.arctan2(np.sin(path.grade), horizontal)
    normal = np.column_stack([-np.sin(path.heading), np.cos(path.heading), np.zeros_like(s)])
    position = path.position + n[:, None] * normal
    length = cumulative_trapezoid(stretch, s, initial=0.0)
    return Path(
        length=length,
        station=path.station,
        position=position,
        heading=heading,
        curvature=np.gradient(heading, s) / stretch,
        grade=grade,
        vertical_curvature=np.gradient(grade, s) / stretch,
    )
