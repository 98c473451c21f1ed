"""Configuration of MCA_FILT: defaults from ``protocols/mca/filter-defaults.toml`` plus parameters.

The data file holds every number of the filter MCA (scaling, divider and washout break
frequencies, tilt limits, pre-positioning, supervision); see its comments for the sources
and the choices made where the thesis is silent. :func:`load_filter_config` reads it,
applies the parameters of one run (strings, as given by ``--param NAME=VALUE`` or a
protocol's ``params`` table) and validates the result as a whole.

Parameter names are the file's keys: the bare name for the ``[scaling]`` keys (``k_x``) and
``section.key`` for the others (``tilt.rate_max_deg_s``). Two more names exist:
``preset=NAME`` applies a ``[presets.NAME]`` table (before the other parameters) and
``scaling=K`` sets all six scalings (after the preset, before the single ``k_*``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import protocols
from mca_runtime.exceptions import McaConfigError
from mca_runtime.filter.prepositioning import PREPOSITIONING_MODES, PrepositioningConfig
from mca_runtime.filter.supervision import SupervisionConfig
from mca_runtime.filter.tilt import TiltConfig
from mca_runtime.vestibular.models import PerceptionThresholds

__all__ = [
    "DEFAULTS_FILE",
    "DividerConfig",
    "FilterMcaConfig",
    "Scaling",
    "Washout",
    "WashoutConfig",
    "load_filter_config",
    "parameter_names",
]

DEFAULTS_FILE = "filter-defaults.toml"
"""Name of the defaults file in ``protocols/mca``."""

_KMH = 1.0 / 3.6
_DEG = math.pi / 180.0
_SCALING_KEYS = ("k_x", "k_y", "k_z", "k_phi", "k_theta", "k_psi")
_WASHOUTS = ("tripod_x", "tripod_y", "tripod_yaw", "hexapod_x", "hexapod_y", "heave", "roll",
             "pitch", "hexapod_yaw")  # one per DoF, in DOF_NAMES order


@dataclass(frozen=True)
class Scaling:
    """Scaling of the six input channels (ch. 3.1; Table 8.3), each in [0, 1].

    Attributes
    ----------
    k_x, k_y, k_z : float
        Translational accelerations (x, y, and z without gravity).
    k_phi, k_theta, k_psi : float
        Roll, pitch and yaw rates.
    """

    k_x: float
    k_y: float
    k_z: float
    k_phi: float
    k_theta: float
    k_psi: float


@dataclass(frozen=True)
class DividerConfig:
    """Break frequencies of the complementary frequency divider (eq. 3.1-3.2) [rad/s].

    Attributes
    ----------
    tilt_x, tilt_y : float
        Low-pass (tilt coordination) | rest.
    hexapod_x, hexapod_y : float
        Band (tripod) | high (hexapod), applied to the rest; above ``tilt_*``.
    yaw : float
        Low (tripod) | high (hexapod) split of the yaw rate.
    """

    tilt_x: float
    tilt_y: float
    hexapod_x: float
    hexapod_y: float
    yaw: float


@dataclass(frozen=True)
class Washout:
    """One second-order washout ``s² / (s² + 2Dωs + ω²)`` (eq. 3.12).

    Attributes
    ----------
    frequency : float
        Break frequency ω [rad/s].
    damping : float
        Damping coefficient D.
    """

    frequency: float
    damping: float

    def denominator(self) -> list[float]:
        """``[1, 2Dω, ω²]``."""
        return [1.0, 2.0 * self.damping * self.frequency, self.frequency**2]


@dataclass(frozen=True)
class WashoutConfig:
    """The washout filters of the DoF channels (ch. 3.4).

    Attributes
    ----------
    channels : tuple of Washout
        One per DoF in ``DOF_NAMES`` order: tripod x, y, ψ; hexapod x, y, z (heave), φ
        (roll), θ (pitch), ψ.
    heave_high_pass : float
        Break frequency of the first-order high-pass before the heave washout [rad/s].
    """

    channels: tuple[Washout, ...]
    heave_high_pass: float


@dataclass(frozen=True)
class FilterMcaConfig:
    """Everything MCA_FILT needs (built by :func:`load_filter_config`).

    Attributes
    ----------
    scaling : Scaling
    divider : DividerConfig
    washout : WashoutConfig
    tilt : TiltConfig
    prepositioning : PrepositioningConfig
    supervision : SupervisionConfig
    """

    scaling: Scaling
    divider: DividerConfig
    washout: WashoutConfig
    tilt: TiltConfig
    prepositioning: PrepositioningConfig
    supervision: SupervisionConfig


# name → (kind, check); kinds: number, text, list; checks name the allowed range
_SPECS: dict[str, tuple[str, str]] = {
    **{k: ("number", "fraction") for k in _SCALING_KEYS},
    **{f"divider.{k}": ("number", "positive")
       for k in ("tilt_x", "tilt_y", "hexapod_x", "hexapod_y", "yaw")},
    **{f"washout.{dof}_{what}": ("number", "positive")
       for dof in _WASHOUTS
       for what in ("frequency", "damping")},
    "washout.heave_high_pass": ("number", "positive"),
    **{f"tilt.{k}": ("number", "positive")
       for k in ("rate_max_deg_s", "acc_max_deg_s2", "angle_max_deg", "gain_per_s")},
    "prepositioning.mode": ("text", "mode"),
    **{f"prepositioning.{k}": ("number", "positive")
       for k in ("velocity_max", "acceleration_max", "gain_per_s", "rear_m", "front_m",
                 "v1_kmh", "v2_kmh", "vmax_kmh", "max_offset_m")},
    "prepositioning.a_neg_max": ("number", "negative"),
    "prepositioning.a_pos_speeds_kmh": ("list", "increasing"),
    "prepositioning.a_pos_max": ("list", "positive"),
    **{f"supervision.{k}": ("number", "positive")
       for k in ("hold_s", "fade_s", "tracking_frequency")},
    **{f"supervision.{k}_margin": ("number", "margin")
       for k in ("position", "velocity", "acceleration")},
}
_EXPECTED = {
    "fraction": "a number in [0, 1]",
    "positive": "a positive number",
    "negative": "a negative number",
    "margin": "a number in [0, 0.5)",
    "mode": f"one of {', '.join(PREPOSITIONING_MODES)}",
    "increasing": "a list of increasing numbers ≥ 0",
}


def parameter_names() -> list[str]:
    """Every parameter name MCA_FILT accepts (besides ``preset`` and ``scaling``)."""
    return sorted(_SPECS)


def _flatten(document: dict, shown: str) -> tuple[dict[str, object], dict[str, dict]]:
    values: dict[str, object] = {}
    for section, table in document.items():
        if section == "presets":
            continue
        if not isinstance(table, dict):
            raise McaConfigError(f"{shown}: {section}: expected a table, got {table!r}")
        for key, value in table.items():
            values[key if section == "scaling" else f"{section}.{key}"] = value
    presets = document.get("presets", {})
    if not isinstance(presets, dict):
        raise McaConfigError(f"{shown}: presets: expected tables of parameters")
    return values, presets


def _check(name: str, value: object, where: str) -> object:
    """Validate one value (file value or parsed parameter); return it in file units."""
    kind, check = _SPECS[name]
    expected = _EXPECTED[check]
    if kind == "text":
        if value not in PREPOSITIONING_MODES:
            raise McaConfigError(f"{where}: expected {expected}, got {value!r}")
        return value
    if kind == "list":
        ok = isinstance(value, list) and value and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in value
        )
        numbers = [float(x) for x in value] if ok else []
        if check == "increasing":
            ok = ok and numbers[0] >= 0 and all(b > a for a, b in pairwise(numbers))
        else:
            ok = ok and all(x > 0 for x in numbers)
        if not ok:
            raise McaConfigError(f"{where}: expected {expected}, got {value!r}")
        return numbers
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    x = float(value) if ok else math.nan
    ok = ok and {
        "fraction": 0.0 <= x <= 1.0,
        "positive": x > 0.0,
        "negative": x < 0.0,
        "margin": 0.0 <= x < 0.5,
    }[check]
    if not ok:
        raise McaConfigError(f"{where}: expected {expected}, got {value!r}")
    return x


def _parse(name: str, text: str) -> object:
    """Convert a parameter string to the type of its spec (checked afterwards)."""
    kind = _SPECS[name][0]
    where = f"MCA filt parameter {name!r}"
    if kind == "text":
        return text
    try:
        if kind == "list":
            return [float(x) for x in text.replace("[", "").replace("]", "").split(",")]
        return float(text)
    except ValueError:
        expected = _EXPECTED[_SPECS[name][1]]
        raise McaConfigError(f"{where}: expected {expected}, got {text!r}") from None


def _unknown(name: str, where: str | None) -> McaConfigError:
    known = ", ".join(["preset", "scaling", *parameter_names()])
    prefix = f"{where}: " if where else ""
    return McaConfigError(f"{prefix}unknown MCA filt parameter {name!r}; known: {known}")


def load_filter_config(
    params: Mapping[str, str] | None = None, path: str | Path | None = None
) -> FilterMcaConfig:
    """Read the defaults file, apply ``params`` and validate everything.

    Parameters
    ----------
    params : mapping of str to str, optional
        Parameter overrides (module docstring), values as strings.
    path : str or pathlib.Path, optional
        Defaults file; by default the shipped ``protocols/mca/filter-defaults.toml``.

    Returns
    -------
    FilterMcaConfig

    Raises
    ------
    McaConfigError
        Naming the file and key, or the parameter, that is unknown, missing or out of range.
    """
    file = Path(path) if path is not None else protocols.data_path("mca", DEFAULTS_FILE)
    shown = str(file)
    try:
        document = tomllib.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise McaConfigError(f"{shown}: cannot read the MCA filt defaults: {error}") from None
    file_values, presets = _flatten(document, shown)
    for name in file_values:
        if name not in _SPECS:
            raise _unknown(name, shown)
    for name in _SPECS:
        if name not in file_values:
            raise McaConfigError(f"{shown}: {name}: missing")
    values = {name: _check(name, v, f"{shown}: {name}") for name, v in file_values.items()}

    params = dict(params or {})
    preset = params.pop("preset", None)
    if preset is not None:
        if preset not in presets:
            shipped = ", ".join(sorted(presets)) or "none"
            raise McaConfigError(
                f"MCA filt parameter 'preset': unknown preset {preset!r}; presets: {shipped}"
            )
        for name, value in presets[preset].items():
            if name not in _SPECS:
                raise _unknown(name, f"{shown}: presets.{preset}")
            values[name] = _check(name, value, f"{shown}: presets.{preset}.{name}")
    scaling = params.pop("scaling", None)
    if scaling is not None:
        value = _check("k_x", _parse("k_x", scaling), "MCA filt parameter 'scaling'")
        values.update(dict.fromkeys(_SCALING_KEYS, value))
    for name, text in params.items():
        if name not in _SPECS:
            raise _unknown(name, None)
        values[name] = _check(name, _parse(name, str(text)), f"MCA filt parameter {name!r}")
    return _build(values)


def _washout(values: dict, dof: str) -> Washout:
    return Washout(values[f"washout.{dof}_frequency"], values[f"washout.{dof}_damping"])


def _build(values: dict) -> FilterMcaConfig:
    for axis in ("x", "y"):
        tilt, hexapod = values[f"divider.tilt_{axis}"], values[f"divider.hexapod_{axis}"]
        if not tilt < hexapod:
            raise McaConfigError(
                f"divider.tilt_{axis} ({tilt} rad/s) must be below divider.hexapod_{axis} "
                f"({hexapod} rad/s): the tripod gets the band between them"
            )
    if values["tilt.angle_max_deg"] >= 90.0:
        raise McaConfigError(
            f"tilt.angle_max_deg: expected less than 90°, got {values['tilt.angle_max_deg']}"
        )
    speeds = (values["prepositioning.v1_kmh"], values["prepositioning.v2_kmh"],
              values["prepositioning.vmax_kmh"])
    if not speeds[0] <= speeds[1] < speeds[2]:
        raise McaConfigError(
            "prepositioning: expected v1_kmh <= v2_kmh < vmax_kmh, got "
            f"{speeds[0]}, {speeds[1]}, {speeds[2]}"
        )
    if len(values["prepositioning.a_pos_speeds_kmh"]) != len(values["prepositioning.a_pos_max"]):
        raise McaConfigError(
            "prepositioning.a_pos_max: expected one value per entry of "
            f"prepositioning.a_pos_speeds_kmh ({len(values['prepositioning.a_pos_speeds_kmh'])})"
            f", got {len(values['prepositioning.a_pos_max'])}"
        )
    threshold = PerceptionThresholds().specific_force[0]
    if values["prepositioning.acceleration_max"] >= threshold:
        raise McaConfigError(
            "prepositioning.acceleration_max: expected below the translational perception "
            f"threshold {threshold} m/s², got {values['prepositioning.acceleration_max']}"
        )
    return FilterMcaConfig(
        scaling=Scaling(*(values[k] for k in _SCALING_KEYS)),
        divider=DividerConfig(*(values[f"divider.{k}"] for k in (
            "tilt_x", "tilt_y", "hexapod_x", "hexapod_y", "yaw"))),
        washout=WashoutConfig(
            channels=tuple(_washout(values, dof) for dof in _WASHOUTS),
            heave_high_pass=values["washout.heave_high_pass"],
        ),
        tilt=TiltConfig(
            rate_max=values["tilt.rate_max_deg_s"] * _DEG,
            acc_max=values["tilt.acc_max_deg_s2"] * _DEG,
            angle_max=values["tilt.angle_max_deg"] * _DEG,
            gain=values["tilt.gain_per_s"],
        ),
        prepositioning=PrepositioningConfig(
            mode=values["prepositioning.mode"],
            velocity_max=values["prepositioning.velocity_max"],
            acceleration_max=values["prepositioning.acceleration_max"],
            gain=values["prepositioning.gain_per_s"],
            rear=values["prepositioning.rear_m"],
            front=values["prepositioning.front_m"],
            v1=speeds[0] * _KMH,
            v2=speeds[1] * _KMH,
            v_max=speeds[2] * _KMH,
            max_offset=values["prepositioning.max_offset_m"],
            a_neg_max=values["prepositioning.a_neg_max"],
            a_pos_speeds=tuple(v * _KMH for v in values["prepositioning.a_pos_speeds_kmh"]),
            a_pos_max=tuple(values["prepositioning.a_pos_max"]),
        ),
        supervision=SupervisionConfig(
            hold_time=values["supervision.hold_s"],
            fade_time=values["supervision.fade_s"],
            position_margin=values["supervision.position_margin"],
            velocity_margin=values["supervision.velocity_margin"],
            acceleration_margin=values["supervision.acceleration_margin"],
            tracking_frequency=values["supervision.tracking_frequency"],
        ),
    )
