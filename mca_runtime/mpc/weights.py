"""Weights of the MPC objective (thesis eq. 5.37, 5.39-5.40; Appendix D, Tables D.1-D.3).

The presets live in ``protocols/mca/mpc-weights.toml`` (``d1``, ``d2``, ``d3``); that file
says where each table comes from and how its numbers are read. :func:`load_weights` returns
the diagonal weights as arrays in the order of the model vectors (:mod:`mca_runtime.mpc.model`):
``Q`` on ``ŷ = [ω̂; f̂]``, ``R`` on ``d_S`` (eq. 5.8), ``S`` and ``T`` on ``u_S`` (eq. 5.3).

Normalisation (eq. 5.39-5.40): ``Q_ii = κ_ii / τ²`` with the perception thresholds τ
(0.17 m/s², 3 °/s, :class:`~mca_runtime.vestibular.models.PerceptionThresholds`), and
``R_ii, S_ii = ξ_ii / w_max²`` with the simulator's Table 2.2 limit of that quantity
(position for positions, velocity for velocities and Cardan rates, acceleration for
accelerations).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

import protocols
from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import DOF_NAMES
from mca_runtime.mpc.model import INPUT_NAMES, PERCEIVED_NAMES, STATE_NAMES
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.vestibular.models import PerceptionThresholds

__all__ = ["WEIGHTS_FILE", "MpcWeights", "as_tables", "load_weights", "override_keys",
           "preset_names"]

WEIGHTS_FILE = "mpc-weights.toml"
"""The shipped presets, in ``protocols/mca``."""

_Q_KEYS = PERCEIVED_NAMES
_R_KEYS = STATE_NAMES
_S_KEYS = INPUT_NAMES
_TABLE_KEYS = {"Q": _Q_KEYS, "R": _R_KEYS, "S": _S_KEYS, "T": _S_KEYS}


def override_keys() -> tuple[str, ...]:
    """Names of the single-weight overrides: ``Q.f_x``, ``R.hexapod_phi``, ``S.…``, ``T.…``."""
    return tuple(f"{table}.{key}" for table, keys in _TABLE_KEYS.items() for key in keys)


@dataclass(frozen=True, eq=False)
class MpcWeights:
    """Diagonal weights of eq. 5.37 in SI units.

    Attributes
    ----------
    name : str
        Preset name (``d3``) and whether it was normalised.
    q : numpy.ndarray
        (6,) on ``[ω̂_x, ω̂_y, ω̂_z, f̂_x, f̂_y, f̂_z]`` [1/(rad/s)², 1/(m/s²)²].
    r : numpy.ndarray
        (14,) on ``d_S`` (eq. 5.8).
    s, t : numpy.ndarray
        (9,) on ``u_S`` and ``Δu_S`` (eq. 5.3).
    """

    name: str
    q: np.ndarray
    r: np.ndarray
    s: np.ndarray
    t: np.ndarray


def _read() -> dict:
    path = protocols.data_path("mca", WEIGHTS_FILE)
    with path.open("rb") as handle:
        try:
            return tomllib.load(handle).get("presets", {})
        except tomllib.TOMLDecodeError as error:
            raise McaConfigError(f"{path}: invalid TOML: {error}") from None


def preset_names() -> tuple[str, ...]:
    """Return the shipped preset names."""
    return tuple(sorted(_read()))


def _table(preset: dict, name: str, table: str, keys: tuple[str, ...]) -> np.ndarray:
    values = preset.get(table)
    where = f"{WEIGHTS_FILE}: presets.{name}.{table}"
    if not isinstance(values, dict):
        raise McaConfigError(f"{where}: missing (expected a table with {', '.join(keys)})")
    unknown = sorted(set(values) - set(keys))
    missing = [k for k in keys if k not in values]
    if unknown or missing:
        raise McaConfigError(
            f"{where}: expected the keys {', '.join(keys)}; "
            f"missing {missing or 'none'}, unknown {unknown or 'none'}"
        )
    array = np.array([values[k] for k in keys], dtype=float)
    if not np.all(np.isfinite(array) & (array >= 0)):
        raise McaConfigError(f"{where}: weights must be finite and >= 0, got {array}")
    return array


def load_weights(
    name: str,
    definition: SimulatorDefinition,
    normalise: bool | None = None,
    overrides: Mapping[str, float] | None = None,
) -> MpcWeights:
    """Load preset ``name`` and return the weights of eq. 5.37.

    Parameters
    ----------
    name : str
        ``d1``, ``d2`` or ``d3`` (see :func:`preset_names`).
    definition : SimulatorDefinition
        Its Table 2.2 limits normalise R and S (eq. 5.40).
    normalise : bool, optional
        Apply eq. 5.39-5.40 (treat the numbers as factors κ, ξ). Default: as the preset's
        ``values`` key says (``"factors"`` → normalise, ``"weights"`` → use as printed).
    overrides : mapping, optional
        Single numbers replacing the preset's, keyed ``TABLE.key`` (:func:`override_keys`),
        in the preset's units (before any normalisation); a ``T`` override replaces
        ``t_over_s · S`` for that input.

    Raises
    ------
    McaConfigError
        Unknown preset or a malformed table (names the file, the table and the key).
    """
    presets = _read()
    if name not in presets:
        raise McaConfigError(
            f"weights: unknown preset {name!r}; shipped in {WEIGHTS_FILE}: "
            f"{', '.join(sorted(presets))}"
        )
    preset = presets[name]
    values = preset.get("values")
    if values not in ("weights", "factors"):
        raise McaConfigError(
            f"{WEIGHTS_FILE}: presets.{name}.values: expected 'weights' or 'factors', "
            f"got {values!r}"
        )
    t_over_s = preset.get("t_over_s")
    if not isinstance(t_over_s, int | float) or not math.isfinite(t_over_s) or t_over_s < 0:
        raise McaConfigError(
            f"{WEIGHTS_FILE}: presets.{name}.t_over_s: expected a number >= 0, got {t_over_s!r}"
        )
    q = _table(preset, name, "Q", _Q_KEYS)
    r = _table(preset, name, "R", _R_KEYS)
    s = _table(preset, name, "S", _S_KEYS)
    t = _table(preset, name, "T", _S_KEYS) if "T" in preset else float(t_over_s) * s
    arrays = {"Q": q, "R": r, "S": s, "T": t}
    for key, value in (overrides or {}).items():
        table, _, entry = key.partition(".")
        if table not in arrays or entry not in _TABLE_KEYS[table]:
            raise McaConfigError(f"weights: unknown weight {key!r}; expected TABLE.key with "
                                 f"TABLE one of Q, R, S, T and a key of that table")
        if not (math.isfinite(value) and value >= 0):
            raise McaConfigError(f"weight {key}: expected a number >= 0, got {value!r}")
        if table == "S" and "T" not in preset and f"T.{entry}" not in (overrides or {}):
            arrays["T"][_TABLE_KEYS["T"].index(entry)] = float(t_over_s) * value
        arrays[table][_TABLE_KEYS[table].index(entry)] = value
    if normalise is None:
        normalise = values == "factors"
    if normalise:
        q, r, s, t = _normalised(q, r, s, t, definition)
    label = (f"{name}{f' with {len(overrides)} weight(s) overridden' if overrides else ''}"
             f"{' (normalised, eq. 5.39-5.40)' if normalise else ''}")
    return MpcWeights(label, q, r, s, t)


def _normalised(q, r, s, t, definition: SimulatorDefinition):
    thresholds = PerceptionThresholds()  # Reid and Nahon: 0.17 m/s², 3 °/s
    tau = np.concatenate((thresholds.angular_velocity, thresholds.specific_force))
    limits = definition.dof_limits
    maximum = {}
    for index, dof in enumerate(DOF_NAMES):
        maximum[dof] = limits.position[index]
        maximum[f"{dof}_dot"] = limits.velocity[index]
        maximum[f"{dof}_ddot"] = limits.acceleration[index]
    r_max = np.array([maximum[k] for k in _R_KEYS])
    s_max = np.array([maximum[k] for k in _S_KEYS])
    return q / tau**2, r / r_max**2, s / s_max**2, t / s_max**2



def as_tables(weights: MpcWeights) -> dict[str, dict[str, float]]:
    """Return the final weights by table and key (SI units), e.g. for provenance."""
    return {
        table: dict(zip(keys, getattr(weights, table.lower()).tolist(), strict=True))
        for table, keys in _TABLE_KEYS.items()
    }
