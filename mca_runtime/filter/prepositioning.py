"""Longitudinal pre-positioning of MCA_FILT (thesis ch. 3.6, eq. 3.18-3.20).

Pre-positioning moves the washout's neutral point of the tripod's x axis in advance of the
manoeuvres the vehicle speed makes likely, opposite to their direction, so that more stroke
is left for them: a standing vehicle will accelerate (platform to the rear), a fast one will
brake (platform to the front). Two targets are offered:

* ``speed`` — the piecewise-linear function of the speed of eq. 3.18 (Fig. 3.6);
* ``acceleration`` — the averaged acceleration capability of eq. 3.19-3.20 (Fig. 3.7):
  ``ā(v) = (a_pos,max(v) + a_neg,max) / 2`` and ``r_pp = -ā(v) r_pp,max / max|ā|``.
  Eq. 3.20 has no minus sign; it is written here so that the platform moves opposite to the
  expected acceleration, as ch. 3.6 describes (equivalently, eq. 3.20 with a negative
  ``r_pp,x,max``). The normalisation ``max|ā|`` is taken over the speeds of the
  ``a_pos,max`` table.

The target is followed by a :class:`~mca_runtime.filter.sections.RateLimitedTracker` whose
acceleration limit lies below the translational perception threshold (0.17 m/s², ch. 2.7.2),
so the pre-positioning motion itself is not perceived ("preferably below the human
perception threshold", ch. 3.6).

The thesis gives the shape of both functions but no numbers; the data file
``protocols/mca/filter-defaults.toml`` holds the chosen ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mca_runtime.filter.sections import RateLimitedTracker

__all__ = [
    "PREPOSITIONING_MODES",
    "Prepositioning",
    "PrepositioningConfig",
    "acceleration_target",
    "averaged_acceleration",
    "speed_target",
]

PREPOSITIONING_MODES = ("off", "speed", "acceleration")
"""``off``; ``speed`` (eq. 3.18); ``acceleration`` (eq. 3.19-3.20)."""


@dataclass(frozen=True)
class PrepositioningConfig:
    """Pre-positioning of the tripod's x axis (SI inside; the data file uses km/h for speeds).

    Attributes
    ----------
    mode : str
        One of :data:`PREPOSITIONING_MODES`.
    velocity_max : float
        Velocity limit of the neutral-point motion [m/s].
    acceleration_max : float
        Acceleration limit of the neutral-point motion [m/s²] (below the 0.17 m/s² threshold).
    gain : float
        Tracking gain near the target [1/s].
    rear : float
        ``r_pp,x,1`` of eq. 3.18: distance to the rear at standstill [m].
    front : float
        ``r_pp,x,2`` of eq. 3.18: distance to the front at and above ``v_max`` [m].
    v1, v2, v_max : float
        Speeds of eq. 3.18 [m/s], ``0 < v1 <= v2 < v_max``.
    max_offset : float
        ``r_pp,x,max`` of eq. 3.20 [m].
    a_neg_max : float
        ``a_neg,max`` of eq. 3.19 [m/s²] (negative: the braking capability).
    a_pos_speeds : tuple of float
        Speeds of the ``a_pos,max(v)`` table [m/s], increasing.
    a_pos_max : tuple of float
        ``a_pos,max`` at those speeds [m/s²] (interpolated linearly, held beyond the ends).
    """

    mode: str
    velocity_max: float
    acceleration_max: float
    gain: float
    rear: float
    front: float
    v1: float
    v2: float
    v_max: float
    max_offset: float
    a_neg_max: float
    a_pos_speeds: tuple[float, ...]
    a_pos_max: tuple[float, ...]


def speed_target(speed: float, config: PrepositioningConfig) -> float:
    """Speed-based pre-positioning ``r_pp,x`` of eq. 3.18 [m] (rear negative, front positive).

    Parameters
    ----------
    speed : float
        Longitudinal vehicle speed ``v_x ≥ 0`` [m/s] (negative speeds count as 0).
    config : PrepositioningConfig
    """
    v = max(0.0, speed)
    if v <= config.v1:
        return config.rear / config.v1 * v - config.rear
    if v <= config.v2:
        return 0.0
    if v <= config.v_max:
        return (v - config.v2) * config.front / (config.v_max - config.v2)
    return config.front


def averaged_acceleration(speed: float, config: PrepositioningConfig) -> float:
    """Averaged acceleration capability ``ā(v)`` of eq. 3.19 [m/s²]."""
    a_pos = float(np.interp(max(0.0, speed), config.a_pos_speeds, config.a_pos_max))
    return 0.5 * (a_pos + config.a_neg_max)


def acceleration_target(speed: float, config: PrepositioningConfig) -> float:
    """Acceleration-based pre-positioning ``r_pp,x`` of eq. 3.20 [m] (opposite to ``ā``)."""
    averages = 0.5 * (np.asarray(config.a_pos_max) + config.a_neg_max)
    peak = float(np.abs(averages).max())
    return -averaged_acceleration(speed, config) * config.max_offset / peak


class Prepositioning:
    """The pre-positioning neutral point of the tripod's x axis, rate- and acceleration-limited.

    Parameters
    ----------
    config : PrepositioningConfig
    dt : float
        Sample time [s].
    """

    def __init__(self, config: PrepositioningConfig, dt: float) -> None:
        self.config = config
        self._target = {"speed": speed_target, "acceleration": acceleration_target}.get(
            config.mode
        )
        self._tracker = RateLimitedTracker(
            config.velocity_max, config.acceleration_max, config.gain, dt
        )

    def reset(self) -> None:
        """Rest at the neutral pose (the target is approached from there, below threshold)."""
        self._tracker.reset()

    def step(self, speed: float) -> tuple[float, float, float]:
        """Advance one sample; return the neutral point's (position [m], velocity, acceleration)."""
        if self._target is None:
            return 0.0, 0.0, 0.0
        return self._tracker.step(self._target(speed, self.config))
