"""Simulator definitions: DoF limits, CRP, gravity and actuator geometry, loaded from TOML.

A simulator is described by a data file, never by code (``protocols/simulators/dim.toml`` is
the BMW DiM of the thesis): the DoF limits of Table 2.2, the cockpit reference point of
eq. 2.18, g, and the two parallel mechanisms of ch. 2.5 — the tripod (linear actuators
between I and T, eq. 2.20 / 4.3) and the hexapod (legs between T and H, eq. 2.19 / 4.2).
:func:`load_simulator` validates the file as a whole and reports every problem in one line
naming the file, the key and what was expected.

File layout (see ``dim.toml`` for a commented example)::

    name = "dim"
    description = "..."
    gravity = 9.81                       # m/s²
    crp = [x, y, z]                      # H r_H,CRP [m]
    [dof_limits]                         # all nine DoFs of DOF_NAMES
    tripod_x = { position = 0.8, velocity = 1.7, acceleration = 12 }   # m, m/s, m/s²
    tripod_psi = { position = 25, velocity = 165, acceleration = 900 } # deg, deg/s, deg/s²
    ...
    [tripod]
    limits = { length_min = ..., length_max = ..., velocity_max = ..., acceleration_max = ... }
    actuators = [ { lower = [x, y, z], upper = [x, y, z] }, ... ]       # 3 entries
    [hexapod]
    neutral_position = [x, y, z]         # T r_TH at the neutral pose [m]
    limits = { ... }
    legs = [ { lower = [x, y, z], upper = [x, y, z] }, ... ]            # 6 entries

Tripod lower joints are given in I, upper joints in T; hexapod lower joints in T, upper joints
in H. I is placed at the neutral position of T, so the tripod's neutral pose is the origin.
DoF limits are symmetric (± position) as in Table 2.2; all actuators of one mechanism share
their limits (identical actuators).
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import protocols
from mca_runtime.exceptions import SimulatorDefinitionError
from mca_runtime.motion import DOF_NAMES

__all__ = [
    "ActuatorSet",
    "DofLimits",
    "SimulatorDefinition",
    "load_simulator",
]

ANGULAR_DOFS = frozenset({"tripod_psi", "hexapod_phi", "hexapod_theta", "hexapod_psi"})
"""DoFs whose limits are given in degrees in the file (rad inside)."""

_LEVELS = ("position", "velocity", "acceleration")
_ACTUATOR_LIMIT_KEYS = ("length_min", "length_max", "velocity_max", "acceleration_max")
_MECHANISMS = {
    # mechanism: (list key, number of actuators, allowed keys of the table)
    "tripod": ("actuators", 3, ("limits", "actuators")),
    "hexapod": ("legs", 6, ("neutral_position", "limits", "legs")),
}
_TOP_KEYS = ("name", "description", "gravity", "crp", "dof_limits", "tripod", "hexapod")
_MID_STROKE_NOTE = "the neutral pose must lie within the stroke"


@dataclass(frozen=True, eq=False)
class DofLimits:
    """Symmetric limits of the nine DoFs (Table 2.2), order :data:`~mca_runtime.motion.DOF_NAMES`.

    Attributes
    ----------
    position : numpy.ndarray
        Shape (9,): ``|pos| <= position`` [m, rad].
    velocity : numpy.ndarray
        Shape (9,): ``|vel| <= velocity`` [m/s, rad/s] (Cardan-angle rates for angles).
    acceleration : numpy.ndarray
        Shape (9,): ``|acc| <= acceleration`` [m/s², rad/s²].
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def level(self, index: int) -> np.ndarray:
        """Limits of level ``index`` (0 position, 1 velocity, 2 acceleration), shape (9,)."""
        return (self.position, self.velocity, self.acceleration)[index]


@dataclass(frozen=True, eq=False)
class ActuatorSet:
    """The linear actuators of one parallel mechanism (tripod or hexapod), ch. 2.5.1.

    Attributes
    ----------
    mechanism : str
        ``"tripod"`` or ``"hexapod"``.
    labels : tuple of str
        One name per actuator, the file key of its entry (``"hexapod.legs[3]"``).
    lower : numpy.ndarray
        Shape (n, 3): lower joints in the base frame (I for the tripod, T for the hexapod) [m].
    upper : numpy.ndarray
        Shape (n, 3): upper joints in the platform frame (T for the tripod, H for the hexapod)
        [m].
    neutral_position : numpy.ndarray
        Shape (3,): platform origin in the base frame at the neutral pose [m]
        (``T r_TH`` for the hexapod; zero for the tripod).
    length_min, length_max : float
        Stroke limits: joint-to-joint length of every actuator, eq. 2.22 [m].
    velocity_max : float
        Maximum ``|dq/dt|`` of every actuator [m/s].
    acceleration_max : float
        Maximum ``|d²q/dt²|`` of every actuator [m/s²].
    """

    mechanism: str
    labels: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    neutral_position: np.ndarray
    length_min: float
    length_max: float
    velocity_max: float
    acceleration_max: float

    @property
    def n(self) -> int:
        """Number of actuators."""
        return len(self.labels)

    @property
    def neutral_lengths(self) -> np.ndarray:
        """Actuator lengths at the neutral pose, shape (n,) [m] (eq. 2.22 with identity R)."""
        return np.linalg.norm(self.upper + self.neutral_position - self.lower, axis=1)

    @property
    def mid_stroke(self) -> float:
        """Middle of the stroke [m]."""
        return 0.5 * (self.length_min + self.length_max)

    @property
    def half_stroke(self) -> float:
        """Half the stroke range [m]."""
        return 0.5 * (self.length_max - self.length_min)


@dataclass(frozen=True, eq=False)
class SimulatorDefinition:
    """A validated simulator definition (build it with :func:`load_simulator`).

    Attributes
    ----------
    name : str
        Short name (``"dim"``).
    description : str
        One line for humans.
    source : pathlib.Path
        The file it was loaded from.
    sha256 : str
        Hex SHA-256 of the file's bytes (stored with every recording).
    gravity : float
        g [m/s²]; the inertial gravity vector is ``I g = [0, 0, +g]`` (eq. 2.15).
    crp : numpy.ndarray
        ``H r_H,CRP``, shape (3,): cockpit reference point in H [m] (eq. 2.18).
    dof_limits : DofLimits
        Table 2.2.
    tripod : ActuatorSet
        Tripod actuators (lower joints in I, upper in T).
    hexapod : ActuatorSet
        Hexapod legs (lower joints in T, upper in H).
    """

    name: str
    description: str
    source: Path
    sha256: str
    gravity: float
    crp: np.ndarray
    dof_limits: DofLimits
    tripod: ActuatorSet
    hexapod: ActuatorSet

    @property
    def actuator_labels(self) -> tuple[str, ...]:
        """The nine actuator names: three tripod actuators, then six hexapod legs."""
        return self.tripod.labels + self.hexapod.labels


def load_simulator(name_or_path: str | Path = "dim") -> SimulatorDefinition:
    """Load and validate a simulator definition.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        The name of a shipped definition (``"dim"`` → ``protocols/simulators/dim.toml``) or
        the path of a TOML file.

    Returns
    -------
    SimulatorDefinition

    Raises
    ------
    SimulatorDefinitionError
        If the file is missing, is not valid TOML, or any key is missing, mistyped or
        physically inconsistent; one line per problem, each naming the file and the key.
    """
    path, shown = _resolve(name_or_path)
    raw_bytes = path.read_bytes()
    try:
        document = tomllib.loads(raw_bytes.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise SimulatorDefinitionError(f"{shown}: invalid TOML: {error}") from None
    parser = _Parser(shown)
    definition = parser.build(document, path, hashlib.sha256(raw_bytes).hexdigest())
    if parser.errors:
        raise SimulatorDefinitionError("\n".join(parser.errors))
    return definition


def _resolve(name_or_path: str | Path) -> tuple[Path, str]:
    text = str(name_or_path)
    looks_like_path = isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text
    if looks_like_path:
        path = Path(text)
        if not path.is_file():
            raise SimulatorDefinitionError(f"{text}: no such simulator definition file")
        return path, text
    try:
        return protocols.data_path("simulators", text + ".toml"), text + ".toml"
    except FileNotFoundError:
        shipped = ", ".join(n.removesuffix(".toml") for n in protocols.list_names("simulators"))
        raise SimulatorDefinitionError(
            f"{text}: no shipped simulator definition of that name (shipped: {shipped or 'none'});"
            " give a name or the path of a .toml file"
        ) from None


class _Parser:
    """Reads one definition document, collecting one message per problem."""

    def __init__(self, shown: str) -> None:
        self.shown = shown
        self.errors: list[str] = []

    def error(self, key: str, message: str) -> None:
        self.errors.append(f"{self.shown}: {key}: {message}")

    def table(self, parent: dict, key: str, path: str, allowed: tuple[str, ...]) -> dict:
        value = parent.get(key)
        if value is None:
            self.error(path, f"missing (expected a table with {', '.join(allowed)})")
            return {}
        if not isinstance(value, dict):
            self.error(path, f"expected a table, got {_kind(value)}")
            return {}
        for extra in sorted(set(value) - set(allowed)):
            self.error(f"{path}.{extra}", f"unknown key (expected one of: {', '.join(allowed)})")
        return value

    def number(self, parent: dict, key: str, path: str, positive: bool = False) -> float:
        value = parent.get(key)
        if value is None:
            self.error(path, "missing (expected a number)")
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.error(path, f"expected a number, got {_kind(value)}")
            return math.nan
        if not math.isfinite(value):
            self.error(path, f"expected a finite number, got {value}")
            return math.nan
        if positive and value <= 0:
            self.error(path, f"expected a positive number, got {value}")
        return float(value)

    def vector(self, parent: dict, key: str, path: str) -> np.ndarray:
        value = parent.get(key)
        if value is None:
            self.error(path, "missing (expected 3 numbers [m])")
            return np.full(3, np.nan)
        if not isinstance(value, list):
            self.error(path, f"expected 3 numbers [m], got {_kind(value)}")
            return np.full(3, np.nan)
        if len(value) != 3:
            self.error(path, f"expected 3 numbers [m], got {len(value)}")
            return np.full(3, np.nan)
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            self.error(path, f"expected 3 numbers [m], got {value!r}")
            return np.full(3, np.nan)
        if not all(math.isfinite(v) for v in value):
            self.error(path, f"expected 3 finite numbers [m], got {value!r}")
        return np.array(value, dtype=float)

    def text(self, parent: dict, key: str, required: bool = True) -> str:
        value = parent.get(key, None if required else "")
        if not isinstance(value, str) or (required and not value):
            self.error(key, f"expected a non-empty string, got {_kind(value)}")
            return ""
        return value

    def build(self, document: dict, path: Path, sha256: str) -> SimulatorDefinition:
        for extra in sorted(set(document) - set(_TOP_KEYS)):
            self.error(extra, f"unknown key (expected one of: {', '.join(_TOP_KEYS)})")
        return SimulatorDefinition(
            name=self.text(document, "name"),
            description=self.text(document, "description", required=False),
            source=path,
            sha256=sha256,
            gravity=self.number(document, "gravity", "gravity", positive=True),
            crp=self.vector(document, "crp", "crp"),
            dof_limits=self.dof_limits(document),
            tripod=self.mechanism(document, "tripod"),
            hexapod=self.mechanism(document, "hexapod"),
        )

    def dof_limits(self, document: dict) -> DofLimits:
        table = self.table(document, "dof_limits", "dof_limits", DOF_NAMES)
        limits = np.full((3, len(DOF_NAMES)), np.nan)
        for k, dof in enumerate(DOF_NAMES):
            entry = self.table(table, dof, f"dof_limits.{dof}", _LEVELS) if table else {}
            for level, name in enumerate(_LEVELS):
                if entry:
                    path = f"dof_limits.{dof}.{name}"
                    limits[level, k] = self.number(entry, name, path, positive=True)
        limits[:, [DOF_NAMES.index(d) for d in sorted(ANGULAR_DOFS)]] *= math.pi / 180.0
        return DofLimits(*limits)

    def mechanism(self, document: dict, mechanism: str) -> ActuatorSet:
        list_key, count, allowed = _MECHANISMS[mechanism]
        table = self.table(document, mechanism, mechanism, allowed)
        neutral = np.zeros(3)
        if table and mechanism == "hexapod":
            neutral = self.vector(table, "neutral_position", "hexapod.neutral_position")
        limits = self.actuator_limits(table, mechanism) if table else [math.nan] * 4
        lower, upper = np.full((count, 3), np.nan), np.full((count, 3), np.nan)
        labels = tuple(f"{mechanism}.{list_key}[{i}]" for i in range(count))
        entries = table.get(list_key) if table else None
        if table and not isinstance(entries, list):
            self.error(
                f"{mechanism}.{list_key}",
                f"expected a list of {count} tables with lower and upper, got {_kind(entries)}",
            )
        elif table and len(entries) != count:
            self.error(f"{mechanism}.{list_key}", f"expected {count} entries, got {len(entries)}")
        elif table:
            for i, entry in enumerate(entries):
                if not isinstance(entry, dict):
                    self.error(
                        labels[i], f"expected a table with lower and upper, got {_kind(entry)}"
                    )
                    continue
                for extra in sorted(set(entry) - {"lower", "upper"}):
                    self.error(f"{labels[i]}.{extra}", "unknown key (expected lower, upper)")
                lower[i] = self.vector(entry, "lower", f"{labels[i]}.lower")
                upper[i] = self.vector(entry, "upper", f"{labels[i]}.upper")
        actuators = ActuatorSet(mechanism, labels, lower, upper, neutral, *limits)
        self.check_neutral(actuators)
        return actuators

    def actuator_limits(self, table: dict, mechanism: str) -> list[float]:
        path = f"{mechanism}.limits"
        limits_table = self.table(table, "limits", path, _ACTUATOR_LIMIT_KEYS)
        if not limits_table:
            return [math.nan] * 4
        values = [
            self.number(limits_table, key, f"{path}.{key}", positive=True)
            for key in _ACTUATOR_LIMIT_KEYS
        ]
        if values[0] >= values[1]:
            self.error(
                f"{path}.length_min",
                f"expected length_min < length_max, got {values[0]} >= {values[1]}",
            )
        return values

    def check_neutral(self, actuators: ActuatorSet) -> None:
        lengths = actuators.neutral_lengths
        if not (np.all(np.isfinite(lengths)) and math.isfinite(actuators.mid_stroke)):
            return  # an error about the missing inputs was already reported
        if actuators.length_min >= actuators.length_max:
            return
        outside = [
            i
            for i, length in enumerate(lengths)
            if not actuators.length_min <= length <= actuators.length_max
        ]
        stroke = f"the stroke [{actuators.length_min}, {actuators.length_max}] m"
        if len(outside) == 1:
            self.error(
                actuators.labels[outside[0]],
                f"neutral length {lengths[outside[0]]:.4f} m is outside {stroke} "
                f"({_MID_STROKE_NOTE})",
            )
        elif outside:
            list_key = actuators.labels[0].split("[")[0]
            self.error(
                list_key,
                f"entries {', '.join(map(str, outside))}: neutral lengths "
                f"{lengths[outside].min():.4f}-{lengths[outside].max():.4f} m are outside "
                f"{stroke} ({_MID_STROKE_NOTE})",
            )


def _kind(value: object) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"{type(value).__name__} {value!r}"
