"""Event-based longitudinal pre-positioning of the hybrid MCA (thesis ch. 8.4.5).

The longitudinal dynamics vary too much between drivers to be taken from a reference
(Table 8.2), but the *places* of strong accelerations and decelerations recur: speed limits,
village entrances, the roundabout. So the recorded drives are searched for them:

1. **Events per drive**: stretches where ``|dv/dt|`` exceeds ``event_acceleration`` for at
   least ``min_duration``; each has a sign (+1 accelerating, -1 braking), its onset station,
   its duration and peak ``|dv/dt|``.
2. **Grouped events** (Fig. 8.9, upper plot): events of one sign whose onsets lie within
   ``group_distance`` of each other (single linkage along the road) form a group; groups
   found in at least ``min_share`` of the drives are kept, at their mean onset station, with
   their mean duration and peak.

From the grouped events, on the reference drive's time axis (each event at the time the
reference reaches its station):

* **translational pre-positioning** of the tripod x (the hexapod's room is too small,
  ch. 8.4.5): before an event the platform moves *against* it — to the rear before an
  acceleration, to the front before braking — by ``r_pp = r_pp,max · peak / max(peaks)``
  (the strongest event gets the full stroke), starting ``t_pp`` before the onset with
  ``t_pp = k_pp sqrt(2 r_pp,max / r̈_pp)`` (eq. 8.9), and is released at the onset (moving
  back to neutral *with* the event's own acceleration). The step target is smoothed by a
  third-order low-pass ``ω³ / (s + ω)³`` whose step response reaches 90 % in ``t_pp``
  (``ω = 5.32 / t_pp``); its peak acceleration ``0.23 r_pp ω²`` is below ``r̈_pp`` (chosen
  below the perception threshold 0.17 m/s²) for ``k_pp >= 1.8`` — checked, and ω lowered if
  overlapping events would exceed it;
* **tilt pre-positioning** of the hexapod pitch: ahead of the onset the platform tilts at the
  constant rate ``ω_pp,θ`` (below the rotational threshold 3 °/s) to ``θ_pp`` (at most 2°)
  in the direction of the event's specific force (``f_x = -g sin θ``, eq. 3.6: braking tilts
  θ > 0), holds it through the event and returns at the same rate — the rate- and
  acceleration-limited tracker of the filter MCA's tilt (2 °/s² at the ramps' corners),
  started early enough to be at ``θ_pp`` at the onset.

The translation axis is the inertial x of the tripod: the pre-positioning acts on straights
before braking and accelerating, where the platform's yaw is small (documented
simplification; at 20° of yaw 6 % of the motion goes sideways).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import StateSpace, lsim

from mca_runtime.exceptions import McaConfigError
from mca_runtime.filter.sections import RateLimitedTracker
from mca_runtime.motion import N_DOF, VehicleMotion

__all__ = [
    "AccelerationEvent",
    "EventPrepositioningConfig",
    "extract_events",
    "prepositioning_motion",
]

TRIPOD_X, HEXAPOD_THETA = 0, 7
_STEP_RISE = 5.322  # ω t at which the step response of ω³/(s+ω)³ reaches 90 %
_TILT_ACCELERATION = math.radians(2.0)  # rad/s²: corners of the constant-rate tilt ramps
_TILT_GAIN = 4.0  # 1/s: approach of the tilt target (below 0.25° the rate tapers off)


@dataclass(frozen=True)
class EventPrepositioningConfig:
    """Parameters of the event extraction and the pre-positioning (module docstring).

    Attributes
    ----------
    event_acceleration : float
        ``|dv/dt|`` above which a stretch of a drive is an event [m/s²].
    min_duration : float
        Shortest event [s].
    group_distance : float
        Onsets closer than this along the road group together [m].
    min_share : float
        Fraction of the drives a group must occur in.
    stroke : float
        ``r_pp,max``: pre-positioning of the strongest event [m].
    acceleration : float
        ``r̈_pp``: bound of the pre-positioning acceleration [m/s²].
    k_pp : float
        Factor of eq. 8.9 for the spread of the event positions.
    tilt : float
        ``θ_pp``: pre-tilt angle [rad] (at most 2°).
    tilt_rate : float
        ``ω_pp,θ``: constant tilt rate [rad/s] (below 3 °/s).
    """

    event_acceleration: float = 1.2
    min_duration: float = 1.0
    group_distance: float = 60.0
    min_share: float = 0.5
    stroke: float = 0.25
    acceleration: float = 0.1
    k_pp: float = 2.0
    tilt: float = math.radians(2.0)
    tilt_rate: float = math.radians(1.0)

    def __post_init__(self) -> None:
        positive = ("event_acceleration", "min_duration", "group_distance", "stroke",
                    "acceleration", "k_pp", "tilt_rate")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise McaConfigError(
                    f"pre-positioning parameter {name!r}: expected a number > 0, got {value}"
                )
        if not 0.0 < self.min_share <= 1.0:
            raise McaConfigError(
                f"pre-positioning parameter 'min_share': expected 0 < share <= 1, got "
                f"{self.min_share}"
            )
        if not 0.0 <= self.tilt <= math.radians(2.0) + 1e-12:
            raise McaConfigError(
                f"pre-positioning parameter 'tilt': expected 0 to 2° (ch. 8.4.5), got "
                f"{math.degrees(self.tilt):.3g}°"
            )
        if self.tilt_rate >= math.radians(3.0):
            raise McaConfigError(
                "pre-positioning parameter 'tilt_rate': expected below the 3 °/s rotation "
                f"threshold, got {math.degrees(self.tilt_rate):.3g} °/s"
            )


@dataclass(frozen=True)
class AccelerationEvent:
    """A grouped acceleration (+1) or deceleration (-1) event of a course.

    Attributes
    ----------
    station : float
        Mean onset station [m].
    sign : int
        +1 accelerating, -1 braking.
    peak : float
        Mean peak ``|dv/dt|`` [m/s²].
    duration : float
        Mean duration [s].
    drives : int
        Number of drives it occurred in.
    """

    station: float
    sign: int
    peak: float
    duration: float
    drives: int


def _drive_events(drive: VehicleMotion, config: EventPrepositioningConfig) -> list[tuple]:
    """(station, sign, peak, duration) of every event of one drive."""
    accel = np.gradient(drive.speed, drive.dt)
    events = []
    for sign in (1, -1):
        strong = sign * accel > config.event_acceleration
        edges = np.flatnonzero(np.diff(np.concatenate([[0], strong.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            duration = (stop - start) * drive.dt
            if duration >= config.min_duration:
                peak = float(np.max(sign * accel[start:stop]))
                events.append((float(drive.s[start]), sign, peak, duration))
    return events


def extract_events(
    drives: Sequence[VehicleMotion], config: EventPrepositioningConfig | None = None
) -> tuple[AccelerationEvent, ...]:
    """Find the grouped acceleration events of several drives of one course (module docstring).

    Returns
    -------
    tuple of AccelerationEvent
        Sorted by station.
    """
    config = config or EventPrepositioningConfig()
    found = []
    for index, drive in enumerate(drives):
        found.extend((*event, index) for event in _drive_events(drive, config))
    needed = config.min_share * len(drives)
    groups: list[AccelerationEvent] = []
    for sign in (1, -1):
        events = sorted(e for e in found if e[1] == sign)
        cluster: list[tuple] = []
        for event in [*events, None]:
            if event is not None and (not cluster or
                                      event[0] - cluster[-1][0] <= config.group_distance):
                cluster.append(event)
                continue
            drives_in = len({e[4] for e in cluster})
            if cluster and drives_in >= needed:
                groups.append(AccelerationEvent(
                    station=float(np.mean([e[0] for e in cluster])), sign=sign,
                    peak=float(np.mean([e[2] for e in cluster])),
                    duration=float(np.mean([e[3] for e in cluster])), drives=drives_in,
                ))
            cluster = [event] if event is not None else []
    return tuple(sorted(groups, key=lambda e: e.station))


def _low_pass(target: np.ndarray, omega: float, dt: float) -> np.ndarray:
    """Velocity of the output of ``ω³/(s + ω)³`` driven by ``target``."""
    # states: position, velocity, acceleration of the filter output
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-omega**3, -3 * omega**2, -3 * omega]])
    b = np.array([[0.0], [0.0], [omega**3]])
    system = StateSpace(a, b, np.eye(3), np.zeros((3, 1)))
    _, states, _ = lsim(system, target, np.arange(target.size) * dt)
    return states[:, 1]


def prepositioning_motion(
    events: Sequence[AccelerationEvent],
    t: np.ndarray,
    station: np.ndarray,
    config: EventPrepositioningConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compute the pre-positioning trajectory on a reference time axis (module docstring).

    Parameters
    ----------
    events : sequence of AccelerationEvent
    t, station : numpy.ndarray
        Shape (N,): time [s] and road station [m] of the reference drive.
    config : EventPrepositioningConfig, optional

    Returns
    -------
    pos, vel, acc : numpy.ndarray
        Shape (N, 9): non-zero in tripod x and hexapod θ only.
    """
    config = config or EventPrepositioningConfig()
    n, dt = t.size, float(t[1] - t[0])
    pos, vel, acc = (np.zeros((n, N_DOF)) for _ in range(3))
    if not events:
        return pos, vel, acc
    onsets = np.interp([e.station for e in events], station, t)
    strongest = max(e.peak for e in events)
    t_pp = config.k_pp * math.sqrt(2.0 * config.stroke / config.acceleration)  # eq. 8.9
    target = np.zeros(n)
    for event, onset in zip(events, onsets, strict=True):
        during = (t >= onset - t_pp) & (t < onset)
        target[during] = -event.sign * config.stroke * event.peak / strongest
    omega = _STEP_RISE / t_pp
    while True:
        v = _low_pass(target, omega, dt)
        # the command convention (constant acceleration per interval): trapezoidal position
        # and difference acceleration of the filter's exact velocity samples
        a = np.concatenate([[0.0], np.diff(v) / dt])
        if np.max(np.abs(a)) <= config.acceleration:
            break
        omega *= 0.9  # overlapping events: slower
    pos[:, TRIPOD_X] = np.concatenate([[0.0], np.cumsum(0.5 * dt * (v[1:] + v[:-1]))])
    vel[:, TRIPOD_X], acc[:, TRIPOD_X] = v, a

    # Tilt: a target plateau of ±θ_pp from the ramp's start to the event's end, followed at
    # the constant rate ω_pp,θ by the filter MCA's rate- and acceleration-limited tracker.
    tracker = RateLimitedTracker(config.tilt_rate, _TILT_ACCELERATION, _TILT_GAIN, dt)
    lead = (config.tilt / config.tilt_rate + config.tilt_rate / _TILT_ACCELERATION
            + 2.0 / _TILT_GAIN)
    tilt_target = np.zeros(n)
    for event, onset in zip(events, onsets, strict=True):
        # f_x = -g sin θ (eq. 3.6): the tilt's specific force points with the event
        during = (t >= onset - lead) & (t < onset + event.duration)
        tilt_target[during] = -event.sign * config.tilt
    for k, target in enumerate(tilt_target):
        pos[k, HEXAPOD_THETA], vel[k, HEXAPOD_THETA], acc[k, HEXAPOD_THETA] = tracker.step(
            float(target))
    return pos, vel, acc
