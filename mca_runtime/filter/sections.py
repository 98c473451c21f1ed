"""Discrete filter sections of the filter-based MCA (thesis ch. 3.2-3.4), one sample at a time.

Every transfer function of MCA_FILT is a cascade of first- and second-order continuous-time
sections (eq. 3.1, 3.11-3.13) discretised with the bilinear (Tustin) transform. Tustin maps
``s = 0`` to ``z = 1`` with its multiplicity, so the discrete washout keeps the limit-theorem
property of eq. 3.15 exactly: a filter with ``s^m`` in its numerator has ``(z - 1)^m`` in
its discrete numerator, and a constant input gives a position that returns to neutral.
Tustin also keeps complementary pairs complementary: ``LP + HP = 1`` holds for the discrete
pair as well, which :class:`Section` callers use by forming the high-pass part as
``x - LP(x)``.

The last section of every DoF channel is a :class:`PositionSection`: it outputs position,
velocity and acceleration that are *exactly consistent in discrete time* — the samples of
one piecewise-quadratic trajectory whose acceleration is constant, ``a_k``, on each
interval ``(t_{k-1}, t_k]``::

    v_k = v_{k-1} + T a_k,      p_k = p_{k-1} + T v_{k-1} + T² a_k / 2
    (equivalently  p_k - p_{k-1} = T (v_k + v_{k-1}) / 2)

This is the integration scheme of every command in cuelab's filter MCA (see
:func:`integrate`); the position is the Tustin-filtered signal itself.

Sections run on Python floats: at 100 Hz with a dozen sections a NumPy call per section
would cost more than the arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.signal import bilinear

__all__ = [
    "PositionSection",
    "RateLimitedTracker",
    "Section",
    "high_pass",
    "integrate",
    "low_pass",
]

_FACTOR_TOLERANCE = 1e-9  # relative remainder allowed when factoring (1 + z⁻¹) out


def low_pass(frequency: float) -> tuple[list[float], list[float]]:
    """First-order low-pass ``ω / (s + ω)`` (eq. 3.1 with κ_LP = 1) as (num, den) in s.

    Parameters
    ----------
    frequency : float
        Break frequency ω [rad/s].
    """
    return [frequency], [1.0, frequency]


def high_pass(frequency: float) -> tuple[list[float], list[float]]:
    """First-order high-pass ``s / (s + ω)`` (eq. 3.1, 3.11 with κ_HP = 1) as (num, den)."""
    return [1.0, 0.0], [1.0, frequency]


def _tustin(num: Sequence[float], den: Sequence[float], dt: float) -> tuple[np.ndarray, ...]:
    """Bilinear transform; returns (b, a) in powers of z⁻¹ with a[0] = 1, padded to len(den)."""
    b, a = bilinear(num, den, fs=1.0 / dt)
    b = np.concatenate((np.zeros(len(a) - len(b)), b)) / a[0]
    return b, a / a[0]


class Section:
    """A first- or second-order discrete filter (Tustin of ``num(s) / den(s)``), one sample a call.

    Direct form II transposed on Python floats.

    Parameters
    ----------
    num, den : sequence of float
        Continuous-time numerator and denominator coefficients, highest power first,
        ``len(den)`` 2 or 3, ``len(num) <= len(den)``.
    dt : float
        Sample time [s].
    gain : float
        Constant factor applied to the output.
    """

    __slots__ = ("_a1", "_a2", "_b0", "_b1", "_b2", "_s1", "_s2")

    def __init__(
        self, num: Sequence[float], den: Sequence[float], dt: float, gain: float = 1.0
    ) -> None:
        if len(den) not in (2, 3) or len(num) > len(den):
            raise ValueError(f"expected a first- or second-order section, got {num} / {den}")
        b, a = _tustin(num, den, dt)
        b, a = np.pad(b * gain, (0, 3 - len(b))), np.pad(a, (0, 3 - len(a)))
        self._b0, self._b1, self._b2 = (float(x) for x in b)
        self._a1, self._a2 = float(a[1]), float(a[2])
        self._s1 = self._s2 = 0.0

    def reset(self) -> None:
        """Return to rest (zero state)."""
        self._s1 = self._s2 = 0.0

    def step(self, x: float) -> float:
        """Filter one input sample; return the output sample."""
        y = self._b0 * x + self._s1
        self._s1 = self._b1 * x - self._a1 * y + self._s2
        self._s2 = self._b2 * x - self._a2 * y
        return y


class PositionSection:
    """Last section of a DoF channel: Tustin of ``Q(s)`` → position, velocity, acceleration.

    ``Q(s) = num(s) / den(s)`` maps the channel's input (an acceleration or an angular rate)
    to position; it must be strictly proper with a second-order denominator — the washout
    of eq. 3.12 divided by the integrations: ``W₂(s) / s² = 1 / (s² + 2Dωs + ω²)`` for a
    translation driven by an acceleration, ``W₂(s) / s = s / (s² + 2Dωs + ω²)`` for a
    rotation driven by a rate.

    The Tustin numerator of a strictly proper ``Q`` contains ``(1 + z⁻¹)``: with
    ``Q_d = (1 + z⁻¹) G(z⁻¹) / A(z⁻¹)`` and ``g = G/A · u``, the outputs are::

        p_k = g_k + g_{k-1}                         (= Q_d u, the Tustin position)
        v_k = 2 (g_k - g_{k-1}) / T                 (Tustin derivative of p)
        a_k = 2 (g_k - 2 g_{k-1} + g_{k-2}) / T²    (backward difference of v)

    which satisfy the consistency relations of the module docstring exactly.

    Parameters
    ----------
    num, den : sequence of float
        ``Q(s)``, highest power first; ``len(den) == 3``, ``len(num) <= 2``.
    dt : float
        Sample time T [s].
    gain : float
        Constant input factor (the channel's scaling k).
    """

    __slots__ = ("_a1", "_a2", "_g0", "_g1", "_g2", "_inv_dt", "_m1", "_m2", "_n0", "_n1")

    def __init__(
        self, num: Sequence[float], den: Sequence[float], dt: float, gain: float = 1.0
    ) -> None:
        if len(den) != 3 or len(num) > 2:
            raise ValueError(f"expected a strictly proper second-order Q(s), got {num} / {den}")
        b, a = _tustin(num, den, dt)
        b = b * gain
        # (1 + z⁻¹)(n0 + n1 z⁻¹) = n0 + (n0 + n1) z⁻¹ + n1 z⁻²
        n0, n1 = float(b[0]), float(b[2])
        if abs(b[1] - (n0 + n1)) > _FACTOR_TOLERANCE * max(1e-300, float(np.abs(b).max())):
            raise ValueError(f"Q(s) = {num} / {den} is not strictly proper")
        self._n0, self._n1 = n0, n1
        self._a1, self._a2 = float(a[1]), float(a[2])
        self._inv_dt = 1.0 / dt
        self.reset()

    def reset(self) -> None:
        """Return to rest (zero state)."""
        self._m1 = self._m2 = 0.0
        self._g0 = self._g1 = self._g2 = 0.0

    def step(self, u: float) -> tuple[float, float, float]:
        """Filter one input sample; return (position, velocity, acceleration)."""
        m = u - self._a1 * self._m1 - self._a2 * self._m2
        g = self._n0 * m + self._n1 * self._m1
        self._m2, self._m1 = self._m1, m
        g1, g2 = self._g0, self._g1
        self._g2, self._g1, self._g0 = g2, g1, g
        k = 2.0 * self._inv_dt
        return g + g1, k * (g - g1), k * self._inv_dt * (g - 2.0 * g1 + g2)


def integrate(p: float, v: float, a: float, dt: float) -> tuple[float, float]:
    """One step of the command integration scheme (module docstring): new (position, velocity).

    Parameters
    ----------
    p, v : float
        Position and velocity at ``t_{k-1}``.
    a : float
        Acceleration on ``(t_{k-1}, t_k]``.
    dt : float
        Sample time [s].
    """
    return p + dt * v + 0.5 * dt * dt * a, v + dt * a


class RateLimitedTracker:
    """Follows a target position with hard limits on rate and acceleration.

    Used for the tilt angle (ch. 3.3: tilt rate below the rotational perception threshold)
    and the pre-positioning neutral point (ch. 3.6). The outer loop asks for the velocity
    ``sign(e) · min(rate_max, k |e|, sqrt(acc_max |e|))`` towards the target (the square
    root brakes at half the available deceleration, so the approach does not overshoot);
    the inner loop reaches it with an acceleration clipped to ``±acc_max``. The state is
    integrated with :func:`integrate`, so position, velocity and acceleration are consistent,
    ``|velocity| <= rate_max`` and ``|acceleration| <= acc_max`` hold at every sample (the
    inner gain times T is at most 1, so each new velocity lies between the old one and the
    requested one).

    Parameters
    ----------
    rate_max : float
        Velocity limit [unit/s].
    acc_max : float
        Acceleration limit [unit/s²].
    gain : float
        Outer-loop gain k [1/s] (the linear region near the target).
    dt : float
        Sample time [s].
    """

    __slots__ = ("_acc_max", "_dt", "_gain", "_inner", "_rate_max", "a", "p", "v")

    def __init__(self, rate_max: float, acc_max: float, gain: float, dt: float) -> None:
        if min(rate_max, acc_max, gain) <= 0:
            raise ValueError("rate_max, acc_max and gain must be positive")
        self._rate_max, self._acc_max, self._gain, self._dt = rate_max, acc_max, gain, dt
        self._inner = min(4.0 * gain, 1.0 / dt)  # velocity-loop gain [1/s], ≤ 1/T
        self.reset()

    def reset(self, position: float = 0.0) -> None:
        """Rest at ``position``."""
        self.p, self.v, self.a = position, 0.0, 0.0

    def step(self, target: float) -> tuple[float, float, float]:
        """Advance one sample towards ``target``; return (position, velocity, acceleration)."""
        e = target - self.p
        speed = min(self._rate_max, self._gain * abs(e), math.sqrt(self._acc_max * abs(e)))
        wanted = math.copysign(speed, e)
        a = self._inner * (wanted - self.v)
        a = max(-self._acc_max, min(self._acc_max, a))
        self.p, self.v = integrate(self.p, self.v, a, self._dt)
        self.a = a
        return self.p, self.v, a
