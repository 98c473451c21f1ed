"""Motion containers shared by every part of cuelab: vehicle reference and simulator command.

Conventions (thesis ch. 2.2, 2.4; DESIGN.md):

* SI units, radians. Frames follow ISO 8855 with z up.
* Vehicle motion is given at the driver's head in the vehicle frame V: specific force ``f``
  includes gravity, so a car at rest has ``f = [0, 0, +g]``; ``omega`` is the angular
  velocity of V relative to the inertial frame, expressed in V (eq. 4.1, 5.1-5.2).
* The simulator has nine degrees of freedom in the fixed order :data:`DOF_NAMES`: tripod pose
  in the inertial frame I (x, y, ψ) and hexapod pose relative to the tripod frame T
  (x, y, z, φ, θ, ψ; Cardan angles, eq. 2.7-2.8). Velocities and accelerations are the time
  derivatives of these coordinates (Cardan-angle rates for angles).
* Sampling is uniform; :data:`SAMPLE_TIME` (10 ms, 100 Hz) is the real-time cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mca_runtime.exceptions import MotionDataError

__all__ = [
    "CUE_CHANNELS",
    "DOF_NAMES",
    "HEXAPOD",
    "N_DOF",
    "SAMPLE_TIME",
    "TRIPOD",
    "SimCommand",
    "SimMotion",
    "VehicleMotion",
    "VehicleSample",
]

SAMPLE_TIME = 0.01
"""Real-time cycle of every MCA and recording [s] (100 Hz)."""

DOF_NAMES: tuple[str, ...] = (
    "tripod_x",
    "tripod_y",
    "tripod_psi",
    "hexapod_x",
    "hexapod_y",
    "hexapod_z",
    "hexapod_phi",
    "hexapod_theta",
    "hexapod_psi",
)
"""The nine simulator DoFs, in the order used by every array of shape (..., 9)."""

CUE_CHANNELS: tuple[str, ...] = ("f_x", "f_y", "f_z", "omega_x", "omega_y", "omega_z")
"""The six motion cue channels, in the order of eq. 2.43: specific force f [m/s²] and angular
velocity ω [rad/s], each x, y, z — the columns of every (N, 6) cue array."""

N_DOF = len(DOF_NAMES)
TRIPOD = slice(0, 3)
"""Index of the tripod DoFs (x, y [m], ψ [rad]) in a 9-DoF vector."""
HEXAPOD = slice(3, 9)
"""Index of the hexapod DoFs (x, y, z [m], φ, θ, ψ [rad]) in a 9-DoF vector."""

_SPACING_TOLERANCE = 1e-6  # relative tolerance on uniform sample spacing


def _as_array(name: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=False)
    ):
        expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise MotionDataError(f"{name}: expected an array of shape {expected}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.argwhere(~np.isfinite(array))[0][0])
        raise MotionDataError(f"{name}: non-finite value at sample {bad}")
    return array


def _check_time(t: np.ndarray) -> float:
    if t.size < 2:
        raise MotionDataError(f"t: need at least 2 samples, got {t.size}")
    steps = np.diff(t)
    dt = float(steps[0])
    if dt <= 0 or np.max(np.abs(steps - dt)) > _SPACING_TOLERANCE * max(dt, 1.0):
        worst = int(np.argmax(np.abs(steps - dt)))
        raise MotionDataError(
            f"t: expected uniform, increasing sample times; step {worst} is {steps[worst]!r} s "
            f"but the first step is {dt!r} s"
        )
    return dt


@dataclass(frozen=True)
class VehicleSample:
    """One sample of vehicle motion at the driver's head (the streaming interface).

    Attributes
    ----------
    t : float
        Time since the start of the drive [s].
    f : numpy.ndarray
        Specific force in frame V, gravity included, shape (3,) [m/s²].
    omega : numpy.ndarray
        Angular velocity of frame V in V, shape (3,) [rad/s].
    p : numpy.ndarray
        Vehicle position in the inertial frame I, shape (3,) [m].
    heading : float
        Yaw angle of the vehicle in I [rad].
    speed : float
        Longitudinal speed [m/s].
    s : float
        Road station (distance along the course) [m].
    section : int
        Id of the rated section the vehicle is in (1-based), 0 outside any rated section.
    """

    t: float
    f: np.ndarray
    omega: np.ndarray
    p: np.ndarray
    heading: float
    speed: float
    s: float
    section: int


@dataclass(frozen=True, eq=False)
class VehicleMotion:
    """Vehicle motion at the driver's head, uniformly sampled (batch form of a drive).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, uniform and increasing [s].
    f : array_like, shape (N, 3)
        Specific force in frame V, gravity included (f_z ≈ +g at rest) [m/s²].
    omega : array_like, shape (N, 3)
        Angular velocity of V in V [rad/s].
    p : array_like, shape (N, 3)
        Position in the inertial frame I [m].
    heading : array_like, shape (N,)
        Yaw angle in I [rad] (continuous, not wrapped).
    speed : array_like, shape (N,)
        Longitudinal speed [m/s].
    s : array_like, shape (N,)
        Road station [m], non-decreasing.
    section : array_like, shape (N,)
        Rated-section id per sample (1-based; 0 = outside any rated section).
    name : str
        Manoeuvre name (e.g. ``thesis-urban`` or ``thesis-urban@3``).
    section_names : tuple of str
        ``section_names[i]`` names section id ``i + 1``.
    """

    t: np.ndarray
    f: np.ndarray
    omega: np.ndarray
    p: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    s: np.ndarray
    section: np.ndarray
    name: str = "unnamed"
    section_names: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        t = _as_array("t", self.t, (None,))
        n = t.size
        object.__setattr__(self, "t", t)
        for key, shape in (
            ("f", (n, 3)),
            ("omega", (n, 3)),
            ("p", (n, 3)),
            ("heading", (n,)),
            ("speed", (n,)),
            ("s", (n,)),
        ):
            object.__setattr__(self, key, _as_array(key, getattr(self, key), shape))
        section = np.asarray(self.section)
        if section.shape != (n,) or not np.issubdtype(section.dtype, np.number):
            raise MotionDataError(f"section: expected {n} integer ids, got shape {section.shape}")
        if not np.all(section == np.round(section)) or np.any(section < 0):
            raise MotionDataError("section: ids must be non-negative integers")
        if section.size and section.max() > len(self.section_names):
            raise MotionDataError(
                f"section: id {int(section.max())} has no name; "
                f"{len(self.section_names)} section names given"
            )
        object.__setattr__(self, "section", section.astype(np.int64))
        object.__setattr__(self, "section_names", tuple(self.section_names))
        _check_time(t)
        if np.any(np.diff(self.s) < -1e-9):
            worst = int(np.argmin(np.diff(self.s)))
            raise MotionDataError(f"s: road station decreases at sample {worst + 1}")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return float(self.t[1] - self.t[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.t[-1] - self.t[0])

    def sample(self, k: int) -> VehicleSample:
        """Return sample ``k`` as a :class:`VehicleSample` (for streaming MCAs)."""
        return VehicleSample(
            t=float(self.t[k]),
            f=self.f[k].copy(),
            omega=self.omega[k].copy(),
            p=self.p[k].copy(),
            heading=float(self.heading[k]),
            speed=float(self.speed[k]),
            s=float(self.s[k]),
            section=int(self.section[k]),
        )

    def __len__(self) -> int:
        return self.n


@dataclass(frozen=True)
class SimCommand:
    """One simulator command: the nine DoFs on position, velocity and acceleration level.

    Attributes
    ----------
    t : float
        Time [s].
    pos, vel, acc : numpy.ndarray
        Shape (9,), order :data:`DOF_NAMES` [m, rad; m/s, rad/s; m/s², rad/s²].
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


@dataclass(frozen=True, eq=False)
class SimMotion:
    """A simulator trajectory: the nine DoFs over time (batch form of commands).

    Parameters
    ----------
    t : array_like, shape (N,)
        Uniform sample times [s].
    pos, vel, acc : array_like, shape (N, 9)
        DoF positions, velocities, accelerations in the order :data:`DOF_NAMES`
        [m, rad; m/s, rad/s; m/s², rad/s²].
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray

    def __post_init__(self) -> None:
        t = _as_array("t", self.t, (None,))
        _check_time(t)
        object.__setattr__(self, "t", t)
        for key in ("pos", "vel", "acc"):
            object.__setattr__(self, key, _as_array(key, getattr(self, key), (t.size, N_DOF)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return float(self.t[1] - self.t[0])

    def command(self, k: int) -> SimCommand:
        """Return sample ``k`` as a :class:`SimCommand`."""
        return SimCommand(
            float(self.t[k]), self.pos[k].copy(), self.vel[k].copy(), self.acc[k].copy()
        )

    @classmethod
    def from_commands(cls, commands: list[SimCommand]) -> SimMotion:
        """Stack streamed commands into a trajectory."""
        return cls(
            t=np.array([c.t for c in commands]),
            pos=np.array([c.pos for c in commands]),
            vel=np.array([c.vel for c in commands]),
            acc=np.array([c.acc for c in commands]),
        )

    def __len__(self) -> int:
        return self.n
