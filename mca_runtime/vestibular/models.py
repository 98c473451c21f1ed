"""Vestibular perception models: semicircular canals and otoliths (thesis ch. 2.7, 5.3.2).

Each model is a linear transfer function per head axis x, y, z (roll, pitch, yaw for the
semicircular canals), mapping a physical signal onto its perceived value:

* semicircular canals, angular velocity ω [rad/s] → perceived ω̂ [rad/s]::

      H_semi(s) = τ_L τ_A s² / ((1 + τ_L s)(1 + τ_A s)(1 + τ_S s))      (eq. 2.46, 2.48, 2.49)

  with the factor ``(1 + τ_S s)`` absent where τ_S = 0 (H_semi,2, H_semi,3);
* otoliths, specific force f [m/s²] → perceived f̂ [m/s²]::

      H_oto(s) = κ (1 + τ_A s) / ((1 + τ_L s)(1 + τ_S s))               (eq. 2.51-2.53)

  with ``(1 + τ_S s)`` absent where τ_S = 0 (H_oto,3).

The MPC of ch. 5 uses H_semi,2 and H_oto,2 (eq. 5.10): :data:`MPC_SEMICIRCULAR`,
:data:`MPC_OTOLITH`. Eq. 5.10a writes the semicircular constants as τ_S = 5.73 s and
τ_L = 80 s, i.e. with the labels swapped relative to eq. 2.48 (τ_L = 5.73 s, τ_A = 80 s).
The transfer function ``τ1 τ2 s² / ((1 + τ1 s)(1 + τ2 s))`` is symmetric in its two time
constants, so both readings are the same model; this module uses the labels of eq. 2.48.

State space, discretisation, whole-signal responses and the real-time filter of these models
are in :mod:`mca_runtime.vestibular.dynamics`.

Perception thresholds (ch. 2.7.2): 0.17 m/s² and 3 °/s after Reid and Nahon [141], applied
as a dead zone on the perceived signal (structure of Fig. 2.9 / 2.11). The MPC does not use
them (ch. 5.3.2: they make the model nonlinear); :func:`dead_zone` is for analysis only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.exceptions import VestibularModelError

__all__ = [
    "AXES",
    "MODELS",
    "MPC_OTOLITH",
    "MPC_SEMICIRCULAR",
    "OTO_1",
    "OTO_2",
    "OTO_3",
    "SEMI_1",
    "SEMI_2",
    "SEMI_3",
    "PerceptionThresholds",
    "VestibularModel",
    "dead_zone",
    "otolith_model",
    "semicircular_model",
]

AXES: tuple[str, str, str] = ("x", "y", "z")
"""Head axes, in the order of every (..., 3) array (x = roll, y = pitch, z = yaw axis)."""

Organ = Literal["semicircular", "otolith"]
"""Which organ a model describes."""


@dataclass(frozen=True)
class VestibularModel:
    """Linear model of one vestibular organ on the three head axes.

    Build it with :func:`semicircular_model` or :func:`otolith_model`.

    Attributes
    ----------
    name : str
        Short identifier, e.g. ``"semi2"``.
    organ : {"semicircular", "otolith"}
        Input is angular velocity [rad/s] (semicircular) or specific force [m/s²] (otolith);
        the output is the perceived value in the same unit.
    num, den : tuple of tuple of float
        Per axis (x, y, z): numerator and denominator coefficients in descending powers of s.
        The transfer function must be proper and its poles in the open left half-plane.
    source : str
        Equation, table and reference the constants come from.
    """

    name: str
    organ: Organ
    num: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
    den: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
    source: str

    def __post_init__(self) -> None:
        if self.organ not in ("semicircular", "otolith"):
            raise VestibularModelError(
                f"model {self.name!r}: organ must be 'semicircular' or 'otolith', "
                f"got {self.organ!r}"
            )
        if len(self.num) != 3 or len(self.den) != 3:
            raise VestibularModelError(
                f"model {self.name!r}: need num and den for 3 axes, "
                f"got {len(self.num)} and {len(self.den)}"
            )
        for axis, num, den in zip(AXES, self.num, self.den, strict=True):
            num_a = np.trim_zeros(np.asarray(num, dtype=float), "f")
            den_a = np.trim_zeros(np.asarray(den, dtype=float), "f")
            where = f"model {self.name!r}, axis {axis}"
            if den_a.size < 2 or not np.all(np.isfinite(den_a)) or not np.all(np.isfinite(num_a)):
                raise VestibularModelError(
                    f"{where}: expected finite coefficients and a denominator of order ≥ 1, "
                    f"got num={num!r}, den={den!r}"
                )
            if num_a.size > den_a.size:
                raise VestibularModelError(
                    f"{where}: transfer function is improper (numerator order "
                    f"{num_a.size - 1} > denominator order {den_a.size - 1})"
                )
            poles = np.roots(den_a)
            if np.any(poles.real >= 0):
                raise VestibularModelError(
                    f"{where}: expected all poles in the open left half-plane, got {poles}"
                )
        orders = [np.trim_zeros(np.asarray(d, dtype=float), "f").size - 1 for d in self.den]
        if len(set(orders)) != 1:
            raise VestibularModelError(
                f"model {self.name!r}: all axes need the same order, got {orders} (x, y, z)"
            )

    def transfer_function(self, axis: int) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(num, den)`` of one axis, normalised to a monic denominator.

        Parameters
        ----------
        axis : int
            0, 1, 2 for x (roll), y (pitch), z (yaw).

        Returns
        -------
        num : numpy.ndarray
            Numerator coefficients, descending powers of s, padded to the length of ``den``.
        den : numpy.ndarray
            Monic denominator coefficients, descending powers of s.
        """
        if axis not in (0, 1, 2):
            raise VestibularModelError(f"model {self.name!r}: axis must be 0, 1 or 2, got {axis}")
        den = np.trim_zeros(np.asarray(self.den[axis], dtype=float), "f")
        num = np.trim_zeros(np.asarray(self.num[axis], dtype=float), "f")
        num = np.concatenate([np.zeros(den.size - num.size), num])
        return num / den[0], den / den[0]

    @property
    def order(self) -> int:
        """Number of states per axis."""
        return int(np.trim_zeros(np.asarray(self.den[0], dtype=float), "f").size - 1)


def _time_constant(name: str, value: object, model: str) -> float:
    try:
        tau = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        tau = math.nan
    if not (math.isfinite(tau) and tau >= 0):
        raise VestibularModelError(
            f"model {model!r}: {name} must be a finite time constant ≥ 0 [s], got {value!r}"
        )
    return tau


def _per_axis(name: str, value: float | Sequence[float], model: str) -> tuple[float, ...]:
    values = (value,) * 3 if np.isscalar(value) else tuple(value)  # type: ignore[arg-type]
    if len(values) != 3:
        raise VestibularModelError(
            f"model {model!r}: {name} must be one time constant [s] or three (x, y, z), "
            f"got {value!r}"
        )
    return tuple(_time_constant(name, v, model) for v in values)


def _lag(tau: float) -> np.ndarray:
    """Coefficients of (1 + τ s); the constant 1 where τ = 0 (factor absent)."""
    return np.array([tau, 1.0]) if tau > 0 else np.array([1.0])


def semicircular_model(
    name: str,
    tau_L: float | Sequence[float],
    tau_A: float | Sequence[float],
    tau_S: float | Sequence[float] = 0.0,
    *,
    source: str = "",
) -> VestibularModel:
    """Semicircular-canal model ``τ_L τ_A s² / ((1+τ_L s)(1+τ_A s)(1+τ_S s))``.

    Eq. 2.46 (with adaptation and short time constant), eq. 2.48 and 2.49 (τ_S = 0). Each
    time constant is one value for all axes or three values (x/roll, y/pitch, z/yaw) [s].
    τ_L and τ_A enter symmetrically (see the module note on eq. 5.10a).
    """
    taus = [_per_axis(label, v, name) for label, v in (("tau_L", tau_L), ("tau_A", tau_A),
                                                       ("tau_S", tau_S))]
    num, den = [], []
    for t_l, t_a, t_s in zip(*taus, strict=True):
        if t_l <= 0 or t_a <= 0:
            raise VestibularModelError(
                f"model {name!r}: tau_L and tau_A must be > 0 [s], got {t_l} and {t_a}"
            )
        num.append((t_l * t_a, 0.0, 0.0))
        den.append(tuple(np.polymul(np.polymul(_lag(t_l), _lag(t_a)), _lag(t_s))))
    return VestibularModel(name, "semicircular", tuple(num), tuple(den), source)


def otolith_model(
    name: str,
    kappa: float,
    tau_A: float,
    tau_L: float,
    tau_S: float = 0.0,
    *,
    source: str = "",
) -> VestibularModel:
    """Otolith model ``κ (1+τ_A s) / ((1+τ_L s)(1+τ_S s))``, the same on all axes.

    Eq. 2.51, 2.52 and 2.53 (τ_S = 0). κ is the static gain [-], time constants in [s].
    """
    tau_A, tau_L, tau_S = (_time_constant(k, v, name) for k, v in
                           (("tau_A", tau_A), ("tau_L", tau_L), ("tau_S", tau_S)))
    if not (math.isfinite(kappa) and kappa > 0) or tau_L <= 0:
        raise VestibularModelError(
            f"model {name!r}: expected kappa > 0 and tau_L > 0 [s], got {kappa} and {tau_L}"
        )
    num = tuple(kappa * _lag(tau_A))
    den = tuple(np.polymul(_lag(tau_L), _lag(tau_S)))
    return VestibularModel(name, "otolith", (num,) * 3, (den,) * 3, source)


SEMI_1 = semicircular_model(
    "semi1", tau_L=(6.1, 5.3, 10.2), tau_A=30.0, tau_S=0.1,
    source="eq. 2.46, Table 2.5 (Reid and Nahon [141]): roll τ_L 6.1 s, pitch 5.3 s, "
           "yaw 10.2 s; τ_S 0.1 s, τ_A 30 s on all axes",
)
"""H_semi,1: Zacharias' model with adaptation, per-axis constants of Table 2.5."""
SEMI_2 = semicircular_model(
    "semi2", tau_L=5.73, tau_A=80.0,
    source="eq. 2.48 (Telban et al. [168]): τ_L 5.73 s, τ_A 80 s; = eq. 5.10a",
)
"""H_semi,2: reduced Telban model, the MPC default (eq. 5.10a)."""
SEMI_3 = semicircular_model(
    "semi3", tau_L=18.0, tau_A=30.0, source="eq. 2.49 ([130]): τ_L 18 s, τ_A 30 s",
)
"""H_semi,3."""
OTO_1 = otolith_model(
    "oto1", kappa=0.4, tau_A=13.16, tau_L=5.26, tau_S=0.67,
    source="eq. 2.51 ([112]): τ_A 13.16 s, τ_L 5.26 s, τ_S 0.67 s, κ 0.4",
)
"""H_oto,1."""
OTO_2 = otolith_model(
    "oto2", kappa=0.4, tau_A=10.0, tau_L=5.0, tau_S=0.016,
    source="eq. 2.52 (Telban et al. [168]): τ_A 10 s, τ_L 5 s, τ_S 0.016 s, κ 0.4; = eq. 5.10b",
)
"""H_oto,2: Telban model, the MPC default (eq. 5.10b)."""
OTO_3 = otolith_model(
    "oto3", kappa=0.4, tau_A=20.0, tau_L=7.5,
    source="eq. 2.53 ([72]): τ_A 20 s, τ_L 7.5 s, κ 0.4",
)
"""H_oto,3."""

MODELS: dict[str, VestibularModel] = {m.name: m for m in
                                      (SEMI_1, SEMI_2, SEMI_3, OTO_1, OTO_2, OTO_3)}
"""All thesis models by name."""
MPC_SEMICIRCULAR = SEMI_2
"""Semicircular model of the MPC prediction model (eq. 5.10a)."""
MPC_OTOLITH = OTO_2
"""Otolith model of the MPC prediction model (eq. 5.10b)."""

def _thresholds(name: str, value: float | Sequence[float]) -> tuple[float, float, float]:
    values = (value,) * 3 if np.isscalar(value) else tuple(value)  # type: ignore[arg-type]
    if len(values) != 3 or not all(math.isfinite(v) and v > 0 for v in values):
        raise VestibularModelError(
            f"PerceptionThresholds.{name}: expected one or three finite values > 0, got {value!r}"
        )
    return tuple(float(v) for v in values)  # type: ignore[return-value]


@dataclass(frozen=True)
class PerceptionThresholds:
    """Perception thresholds of the vestibular organs (ch. 2.7.2, after [141]).

    One value per organ applies to all three axes; three values give x, y, z separately.
    The thesis uses 0.17 m/s² (stated for x and y; also used for z here, where Reid and
    Nahon report 0.28 m/s²) and 3 °/s on every rotational axis.

    Attributes
    ----------
    specific_force : float or tuple of 3 floats
        Otolith threshold τ_oto [m/s²].
    angular_velocity : float or tuple of 3 floats
        Semicircular threshold τ_semi [rad/s] (default 3 °/s = 0.05236 rad/s).
    """

    specific_force: float | tuple[float, float, float] = 0.17
    angular_velocity: float | tuple[float, float, float] = math.radians(3.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "specific_force",
                           _thresholds("specific_force", self.specific_force))
        object.__setattr__(self, "angular_velocity",
                           _thresholds("angular_velocity", self.angular_velocity))

    def as_vector(self) -> np.ndarray:
        """Thresholds of the six cue channels f_x, f_y, f_z, ω_x, ω_y, ω_z (eq. 2.43 order)."""
        return np.array([*self.specific_force, *self.angular_velocity])


def dead_zone(perceived: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Apply a perception threshold as a dead zone (Fig. 2.9, 2.11; optional, not in the MPC).

    ``y = 0`` for ``|x| ≤ τ`` and ``y = sign(x) (|x| - τ)`` beyond: a signal is perceived only
    by the amount it exceeds the threshold, and the output is continuous in the input (the
    thesis does not print the nonlinearity; this is the usual dead-zone block).

    Parameters
    ----------
    perceived : array_like, shape (..., C)
        Perceived signal(s).
    threshold : array_like
        Threshold(s) > 0 broadcasting against ``perceived`` (one per channel, e.g.
        ``PerceptionThresholds().specific_force`` for an (N, 3) otolith output).

    Returns
    -------
    numpy.ndarray
        Same shape as ``perceived``.
    """
    x = np.asarray(perceived, dtype=float)
    tau = np.asarray(threshold, dtype=float)
    if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
        raise VestibularModelError(f"threshold: expected values > 0, got {threshold!r}")
    try:
        return np.sign(x) * np.maximum(np.abs(x) - tau, 0.0)
    except ValueError as exc:
        raise VestibularModelError(
            f"threshold: shape {tau.shape} does not broadcast against signal shape {x.shape}"
        ) from exc
