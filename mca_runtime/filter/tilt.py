"""Tilt coordination of MCA_FILT (thesis ch. 3.3, eq. 3.4-3.10).

Long-lasting (low-pass) accelerations are replicated by tilting the hexapod so that gravity
supplies them: a platform rolled by φ and pitched by θ feels, in H,
``f = Rx(φ) Ry(θ) [0, 0, g] = g [-sin θ, cos θ sin φ, cos θ cos φ]`` (eq. 3.5-3.8), so the
tilt that makes the specific force point along ``(a_x, a_y, g)`` is (eq. 3.9-3.10)::

    φ_tilt = arctan(a_y / g),      θ_tilt = -arctan(a_x cos φ_tilt / g)

with ``f_z ≈ g``. The angles are limited to ``±angle_max`` and followed by a
:class:`~mca_runtime.filter.sections.RateLimitedTracker` each, so the tilt rate stays below the
rotational perception threshold (3 °/s, ch. 2.7.2, 3.3) and the tilt acceleration below
``acc_max`` — the thesis limits only the rate; the acceleration limit keeps the tangential
acceleration that the tilt causes at the CRP, ``≈ acc_max × |H r_H,CRP|``, below the
translational threshold instead of a spike whenever the rate limit switches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mca_runtime.filter.sections import RateLimitedTracker

__all__ = ["Tilt", "TiltConfig", "tilt_angles"]


@dataclass(frozen=True)
class TiltConfig:
    """Tilt-coordination limits (SI inside; the data file gives degrees).

    Attributes
    ----------
    rate_max : float
        Tilt-rate limit [rad/s] (default 3 °/s, the rotational perception threshold).
    acc_max : float
        Tilt angular-acceleration limit [rad/s²].
    angle_max : float
        Maximum tilt angle about each of x and y [rad].
    gain : float
        Tracking gain near the target [1/s].
    """

    rate_max: float
    acc_max: float
    angle_max: float
    gain: float


def tilt_angles(a_x: float, a_y: float, gravity: float, angle_max: float) -> tuple[float, float]:
    """Tilt angles that replicate a low-pass acceleration (eq. 3.9-3.10), limited to ±angle_max.

    Parameters
    ----------
    a_x, a_y : float
        Scaled, low-pass filtered acceleration ``V a_V,low`` in x and y [m/s²].
    gravity : float
        g [m/s²].
    angle_max : float
        Limit of each angle [rad].

    Returns
    -------
    phi, theta : float
        Roll and pitch of the hexapod [rad].
    """
    phi = max(-angle_max, min(angle_max, math.atan(a_y / gravity)))
    theta = -math.atan(a_x * math.cos(phi) / gravity)
    return phi, max(-angle_max, min(angle_max, theta))


class Tilt:
    """Rate- and acceleration-limited tilt angles following :func:`tilt_angles`.

    Parameters
    ----------
    config : TiltConfig
    gravity : float
        g [m/s²].
    dt : float
        Sample time [s].
    """

    def __init__(self, config: TiltConfig, gravity: float, dt: float) -> None:
        self.config, self._gravity = config, gravity
        self.roll = RateLimitedTracker(config.rate_max, config.acc_max, config.gain, dt)
        self.pitch = RateLimitedTracker(config.rate_max, config.acc_max, config.gain, dt)

    def reset(self) -> None:
        """Level platform at rest."""
        self.roll.reset()
        self.pitch.reset()

    def step(self, a_x: float, a_y: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Advance one sample with the low-pass accelerations [m/s²].

        Returns
        -------
        roll, pitch : tuple of 3 floats
            (angle [rad], rate [rad/s], angular acceleration [rad/s²]) of φ_tilt and θ_tilt.
        """
        phi, theta = tilt_angles(a_x, a_y, self._gravity, self.config.angle_max)
        return self.roll.step(phi), self.pitch.step(theta)
