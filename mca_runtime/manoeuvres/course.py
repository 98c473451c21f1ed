"""Course definitions: a road as a list of sections (the validated representation).

A course is what a driver drives: horizontal geometry (straights, curves, roundabouts, lane
changes), vertical geometry (crests, sags), speed targets and stops, in driving order. The
generator :mod:`mca_runtime.manoeuvres.generator` turns it into vehicle motion at the driver's head.

Courses are written in TOML files (format: :mod:`mca_runtime.manoeuvres.course_file`); units inside
are SI and radians, angles and directions follow ISO 8855 (z up, positive yaw = left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mca_runtime.exceptions import ManoeuvreError

__all__ = [
    "Course",
    "Curve",
    "DriverParameters",
    "LaneChange",
    "SpeedTarget",
    "Stop",
    "Straight",
    "VehicleParameters",
    "VerticalCurve",
]

KMH = 1.0 / 3.6  # one km/h in m/s


@dataclass(frozen=True)
class DriverParameters:
    """The nominal driver of a course (``[driver]`` table)."""

    accel: float = 2.0
    """Acceleration towards a higher speed target [m/s²]."""
    decel: float = 2.5
    """Deceleration for curves, stops and the end of the course [m/s²]."""
    lateral: float = 4.0
    """Comfort limit of the lateral acceleration v²κ; the driver slows for curves [m/s²]."""
    jerk: float = 3.0
    """Bound of the longitudinal jerk of speed changes [m/s³]."""


@dataclass(frozen=True)
class VehicleParameters:
    """First-order roll model ``τ φ̇ + φ = K a_y`` (``[vehicle]`` table).

    The thesis gives no body-roll model. Passenger cars roll outwards by about 3-7° per g
    of lateral acceleration (0.3-0.7 °/(m/s²)) with a roll eigenfrequency of 1-2 Hz; a
    first-order lag of 0.2 s with 0.5 °/(m/s²) is a representative choice.
    """

    roll_gain: float = math.radians(0.5)
    """Steady-state roll angle per lateral acceleration K [rad/(m/s²)]; > 0: in a left turn
    (a_y > 0) the body rolls to the right, which is a positive roll angle in ISO 8855."""
    roll_time_constant: float = 0.2
    """Time constant τ of the roll lag [s]."""


@dataclass(frozen=True)
class Straight:
    """A straight, level road."""

    length: float
    """Length [m]."""
    name: str = ""
    rated: int = 0
    """Rated-section id (1-based; 0 = not rated)."""


@dataclass(frozen=True)
class Curve:
    """A horizontal curve: clothoid, circular arc, clothoid (curvature continuous)."""

    radius: float
    """Radius of the circular arc [m]."""
    angle: float
    """Heading change [rad]; > 0 to the left."""
    transition: float
    """Clothoid length at entry and at exit [m] (≤ radius·|angle|)."""
    name: str = ""
    rated: int = 0

    @property
    def length(self) -> float:
        """Path length [m]: arc ``R|α| − L_t`` plus two clothoids ``L_t``."""
        return self.radius * abs(self.angle) + self.transition


@dataclass(frozen=True)
class LaneChange:
    """A lateral shift of the path with sinusoidal curvature (zero at both ends)."""

    length: float
    """Longitudinal length [m]."""
    offset: float
    """Lateral offset [m]; > 0 to the left."""
    name: str = ""
    rated: int = 0

    @property
    def peak_heading(self) -> float:
        """Peak heading ψ_m [rad] of ``ψ(σ) = ψ_m (1 − cos 2πσ/L) / 2``.

        With this heading profile the lateral and longitudinal extents are
        ``L J0(ψ_m/2) sin(ψ_m/2)`` and ``L J0(ψ_m/2) cos(ψ_m/2)``, so their ratio gives
        ``ψ_m = 2 atan(offset / length)`` exactly.
        """
        return 2.0 * math.atan2(self.offset, self.length)

    @property
    def arc_length(self) -> float:
        """Path length L [m] that covers ``length`` longitudinally."""
        from scipy.special import j0

        half = 0.5 * self.peak_heading
        return self.length / (math.cos(half) * float(j0(half)))


@dataclass(frozen=True)
class VerticalCurve:
    """A crest (or sag): ``κ_v(u) = ∓ (cos 2πu − cos 4πu) / (2R)`` for ``u = σ/L``.

    Grade and vertical curvature are zero at both ends; the peak vertical curvature
    ∓1/R is at the middle; the road returns to its height; the top (bottom) is
    ``L²/(4π²R)`` above (below) the ends.
    """

    length: float
    """Path length L [m]."""
    radius: float
    """Vertical radius R at the top (bottom) [m]."""
    crest: bool
    """True for a crest, False for a sag."""
    name: str = ""
    rated: int = 0


@dataclass(frozen=True)
class SpeedTarget:
    """The driver's target speed from this point on."""

    speed: float
    """Target speed [m/s]."""
    accel: float | None = None
    """Acceleration to reach it from below after this point [m/s²] (None: driver's)."""
    decel: float | None = None
    """Deceleration to reach it from above before this point [m/s²] (None: driver's)."""


@dataclass(frozen=True)
class Stop:
    """A standstill at this point."""

    dwell: float
    """Time at standstill [s]."""


Section = Straight | Curve | LaneChange | VerticalCurve | SpeedTarget | Stop
GEOMETRIC = (Straight, Curve, LaneChange, VerticalCurve)


@dataclass(frozen=True)
class Course:
    """A validated course: sections in driving order plus driver and vehicle parameters.

    Parameters
    ----------
    name : str
        Course name (file stem of its definition).
    sections : tuple
        :class:`Straight`, :class:`Curve`, :class:`LaneChange`, :class:`VerticalCurve`,
        :class:`SpeedTarget`, :class:`Stop` in driving order.
    rated_sections : tuple of str
        ``rated_sections[i]`` names rated-section id ``i + 1``.
    driver, vehicle
        Nominal driver and roll model.
    description : str
        What the course is.
    geometry_name : str
        Name of the course that defines the geometry (the base of a derived course);
        driver variants are seeded by it, so a relabelled course has the same drives.
    source : str
        The file it was read from (for messages).
    """

    name: str
    sections: tuple[Section, ...]
    rated_sections: tuple[str, ...] = ()
    driver: DriverParameters = field(default_factory=DriverParameters)
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)
    description: str = ""
    geometry_name: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        if not self.geometry_name:
            object.__setattr__(self, "geometry_name", self.name)
        where = self.source or f"course {self.name!r}"
        geometric = [s for s in self.sections if isinstance(s, GEOMETRIC)]
        if not geometric:
            raise ManoeuvreError(f"{where}: expected at least one geometric section, found none")
        first = next(i for i, s in enumerate(self.sections) if isinstance(s, GEOMETRIC))
        if not any(isinstance(s, SpeedTarget) for s in self.sections[:first]):
            raise ManoeuvreError(
                f"{where}: [[section]] {first + 1}: expected a 'speed' target before the "
                "first geometric section, found none (the car would not move)"
            )
        runs: dict[int, list[int]] = {}
        for index, section in enumerate(geometric):
            if not 0 <= section.rated <= len(self.rated_sections):
                raise ManoeuvreError(
                    f"{where}: rated-section id {section.rated} out of range "
                    f"0..{len(self.rated_sections)}"
                )
            if section.rated:
                runs.setdefault(section.rated, []).append(index)
        for rated, name in enumerate(self.rated_sections, start=1):
            indices = runs.get(rated)
            if not indices:
                raise ManoeuvreError(
                    f"{where}: rated section {name!r} is listed but no section is rated with it"
                )
            if indices[-1] - indices[0] + 1 != len(indices):
                raise ManoeuvreError(
                    f"{where}: rated section {name!r} must cover one contiguous run of "
                    "sections, found gaps"
                )

    @property
    def geometric_sections(self) -> tuple[Straight | Curve | LaneChange | VerticalCurve, ...]:
        """The geometric sections in driving order."""
        return tuple(s for s in self.sections if isinstance(s, GEOMETRIC))
