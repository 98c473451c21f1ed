"""Configuration of the MPC motion cueing algorithms (kinds ``mpc`` and ``opt``).

Defaults are shipped in ``protocols/mca/mpc.toml`` (tables ``[mpc]``, ``[opt]``,
``[constraints]``, ``[reference]``, ``[solver]``; the file says where each number comes
from). MCA parameters (strings, ``--param key=value``) override them; :func:`mpc_config`
validates the whole and names the parameter in every error.

Parameters: ``horizons`` (``Hp,Hu,Hc``), ``weights`` (preset), ``normalise`` (yes/no),
``prediction`` (``constant``/``ideal``), ``reference_limits`` (yes/no), ``solver``
(``daqp``/``osqp``), ``time_limit_ms``, ``stroke_margin``, ``velocity_margin``,
``acceleration_margin``, ``dof_margin``, ``slack_weight``, ``slack_max``,
``tilt_rate_max_deg_s`` and ``angular_acceleration_max_deg_s2`` (a number, or ``off`` for
the Table 2.2 limit), and single weights ``Q.f_x``, ``R.hexapod_phi``, ``S.…``, ``T.…``
replacing the preset's (:func:`~mca_runtime.mpc.weights.load_weights`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

import protocols
from mca_runtime.exceptions import McaConfigError
from mca_runtime.mpc.backends import BACKENDS
from mca_runtime.mpc.qp import ConstraintSettings, Horizons
from mca_runtime.mpc.weights import override_keys

__all__ = ["DEFAULTS_FILE", "PARAMETERS", "MpcConfig", "mpc_config"]

DEFAULTS_FILE = "mpc.toml"
"""The shipped defaults, in ``protocols/mca``."""
PREDICTIONS = ("constant", "ideal")
PARAMETERS = (
    "horizons", "weights", "normalise", "prediction", "reference_limits", "solver",
    "time_limit_ms", "stroke_margin", "velocity_margin", "acceleration_margin", "dof_margin",
    "slack_weight", "slack_max", "tilt_rate_max_deg_s", "angular_acceleration_max_deg_s2",
)
"""MCA parameters the MPC kinds accept (besides the single weights ``Q.f_x``, …)."""
_MARGINS = ("stroke_margin", "velocity_margin", "acceleration_margin", "dof_margin")


@dataclass(frozen=True)
class MpcConfig:
    """Everything an MPC MCA is built from.

    Attributes
    ----------
    kind : str
        ``mpc`` or ``opt``.
    horizons : Horizons
    weights : str
        Preset of ``mpc-weights.toml``.
    weight_overrides : tuple of (str, float)
        Single weights replacing the preset's (``("R.hexapod_phi", 0.05)``), sorted by name.
    normalise : bool or None
        Apply eq. 5.39-5.40 (``None``: as the preset says).
    prediction : str
        ``constant`` or ``ideal``.
    reference_limits : tuple of float or None
        ``(specific force [m/s²], yaw rate [rad/s])`` of ch. 7.2.3, or ``None`` (off).
    constraints : ConstraintSettings
    solver : str
        QP backend (``daqp``, ``osqp``).
    time_limit : float
        Solver time limit [s].
    """

    kind: str
    horizons: Horizons
    weights: str
    weight_overrides: tuple[tuple[str, float], ...]
    normalise: bool | None
    prediction: str
    reference_limits: tuple[float, float] | None
    constraints: ConstraintSettings
    solver: str
    time_limit: float


def _defaults() -> dict:
    path = protocols.data_path("mca", DEFAULTS_FILE)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as error:
        raise McaConfigError(f"{path}: invalid TOML: {error}") from None


def _flag(name: str, value: object) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("yes", "true", "on", "1"):
        return True
    if text in ("no", "false", "off", "0"):
        return False
    raise McaConfigError(f"parameter {name}: expected yes or no, got {value!r}")


def _number(name: str, value: object, low: float = 0.0) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and number >= low):
        raise McaConfigError(f"parameter {name}: expected a number >= {low:g}, got {value!r}")
    return number


def _optional_degrees(name: str, value: object) -> float | None:
    """Convert a bound in degrees [°/s, °/s²] to radians; ``None`` for ``off``/``false``."""
    if value is False or str(value).strip().lower() in ("off", "false", "no"):
        return None
    degrees = _number(name, value)
    if degrees <= 0:
        raise McaConfigError(f"parameter {name}: expected a number > 0 or off, got {value!r}")
    return math.radians(degrees)


def _horizons(value: object) -> Horizons:
    parts = value if isinstance(value, list) else str(value).split(",")
    try:
        numbers = [int(str(p).strip()) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) != 3:
        raise McaConfigError(
            f"parameter horizons: expected three integers Hp,Hu,Hc (e.g. 150,10,30), "
            f"got {value!r}"
        )
    try:
        return Horizons(*numbers)
    except McaConfigError as error:
        raise McaConfigError(f"parameter {error}") from None


def mpc_config(kind: str, params: Mapping[str, str] | None = None) -> MpcConfig:
    """Return the configuration of kind ``mpc`` or ``opt``: defaults overridden by ``params``.

    Raises
    ------
    McaConfigError
        For an unknown parameter or a malformed value (names the parameter and what was
        expected).
    """
    params = dict(params or {})
    unknown = sorted(set(params) - set(PARAMETERS) - set(override_keys()))
    if unknown:
        raise McaConfigError(
            f"MCA {kind}: unknown parameter(s) {', '.join(unknown)}; "
            f"accepted: {', '.join(PARAMETERS)} and single weights TABLE.key (Q.f_x, "
            f"R.hexapod_phi, S.hexapod_phi_dot, T.tripod_x_ddot, ...)"
        )
    defaults = _defaults()
    if kind not in ("mpc", "opt") or kind not in defaults:
        raise McaConfigError(f"{DEFAULTS_FILE}: no defaults for MPC kind {kind!r}")
    values: dict[str, object] = {
        **defaults["constraints"],
        **defaults[kind],
        "solver": defaults["solver"]["name"],
        "time_limit_ms": defaults["solver"]["time_limit_ms"],
        "normalise": None,
    }
    values.update(params)
    prediction = str(values["prediction"])
    if prediction not in PREDICTIONS:
        raise McaConfigError(
            f"parameter prediction: expected one of {', '.join(PREDICTIONS)}, got {prediction!r}"
        )
    solver = str(values["solver"])
    if solver not in BACKENDS:
        raise McaConfigError(
            f"parameter solver: expected one of {', '.join(BACKENDS)}, got {solver!r}"
        )
    limits = None
    if _flag("reference_limits", values["reference_limits"]):
        reference = defaults["reference"]
        limits = (float(reference["specific_force"]), math.radians(reference["yaw_rate"]))
    margins = {name: _number(name, values[name]) for name in _MARGINS}
    try:
        constraints = ConstraintSettings(
            **margins,
            slack_weight=_number("slack_weight", values["slack_weight"]),
            slack_max=_number("slack_max", values["slack_max"]),
            translational_change=np.asarray(values["translational_change"], dtype=float),
            tilt_rate_max=_optional_degrees("tilt_rate_max_deg_s",
                                            values["tilt_rate_max_deg_s"]),
            angular_acceleration_max=_optional_degrees(
                "angular_acceleration_max_deg_s2", values["angular_acceleration_max_deg_s2"]),
        )
    except McaConfigError as error:
        raise McaConfigError(f"parameter {error}") from None
    return MpcConfig(
        kind=kind,
        horizons=_horizons(values["horizons"]),
        weights=str(values["weights"]),
        weight_overrides=tuple(sorted(
            (key, _number(key, value)) for key, value in params.items()
            if key in override_keys())),
        normalise=None if values["normalise"] is None else _flag("normalise", values["normalise"]),
        prediction=prediction,
        reference_limits=limits,
        constraints=constraints,
        solver=solver,
        time_limit=_number("time_limit_ms", values["time_limit_ms"]) / 1e3,
    )


def check_mpc_params(definition: object, params: Mapping[str, str]) -> None:
    """Check kind ``mpc``'s parameters (:data:`mca_runtime.mca.MCA_CHECKS`)."""
    mpc_config("mpc", params)


def check_opt_params(definition: object, params: Mapping[str, str]) -> None:
    """Check kind ``opt``'s parameters (:data:`mca_runtime.mca.MCA_CHECKS`)."""
    mpc_config("opt", params)
