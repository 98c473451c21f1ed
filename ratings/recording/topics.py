"""The trial recording format: topics, their fields and JSON Schemas, and message builders.

One MCAP file per trial (DESIGN.md "Recording format", docs/recording.md). Every topic's
messages are described once here, by :class:`Field` declarations, from which the encodings of
both format versions are generated:

* format 1: every message a JSON object (message encoding ``json``) with a JSON Schema
  (schema encoding ``jsonschema``, draft-07) named by the topic's ``schema_name``
  (``cuelab.*``, so that Foxglove never mistakes them for its own ``foxglove.*`` schemas);
* format 2 (written today): the topics of fixed layout (:attr:`Topic.fixed_layout`: the 100 Hz
  vehicle motion, command, cues, actuators and knob) as CDR messages with a ``ros2msg``
  schema (:mod:`ratings.recording.cdr`), the other topics JSON as in format 1.

Conventions
-----------
* Every message has ``t``: seconds since trial start on the simulation clock. The MCAP
  ``log_time`` and ``publish_time`` are the same clock in integer nanoseconds
  (:func:`t_to_ns`), and the MCAP ``sequence`` is the record number of the message on its
  topic (0, 1, 2, ... in write order) — section-rating corrections name the record they
  replace by this number.
* SI units and radians; each field's JSON-Schema ``description`` ends with its unit in
  brackets (``[m/s^2]``); vectors list their components.
* Every object has ``additionalProperties: false`` and all fields required, except
  ``/mca/diagnostics`` (extra scalar fields allowed) and the free ``detail`` of events.
* Physical fields must be finite (the recorder refuses anything else). Where a non-finite
  value is real data — the knob's ``raw`` device value, diagnostics, event details — JSON
  spells it as one of the strings :data:`NONFINITE_SPELLINGS` (``"NaN"``, ``"Infinity"``,
  ``"-Infinity"``; JSON has no NaN) and it is read back as the float; CDR stores the float.
* A missing value (a nullable number's or the knob's ``raw`` ``null``) is ``null`` in JSON
  and, in CDR, a flag ``has_<field>`` = false next to the number (then NaN), never a 0.
* DataFrame columns (``ratings.recording.reader``) are the leaf fields flattened: the JSON
  path joined with ``.``, vector components appended with ``_`` and the unit in brackets, e.g.
  ``f_x [m/s^2]``, ``tripod.pos_psi [rad]``, ``hexapod.length_4 [m]``, ``section``
  (see :attr:`Topic.columns`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import msgspec
import numpy as np

from ratings.exceptions import MessageError

__all__ = [
    "ACTUATORS",
    "COMMAND",
    "CONTINUOUS",
    "CUES",
    "DIAGNOSTICS",
    "EVENTS",
    "EVENT_KINDS",
    "NONFINITE_SPELLINGS",
    "POSTHOC",
    "SECTION",
    "TOPICS",
    "VEHICLE",
    "WALL_TIME_PATTERN",
    "Column",
    "Field",
    "Topic",
    "encode_message",
    "field_description",
    "json_schema",
    "nonfinite_paths",
    "nonfinite_to_json",
    "t_to_ns",
]

FieldKind = Literal[
    "number", "integer", "boolean", "string", "vector", "object", "raw", "mapping", "scalar"
]

NONFINITE_SPELLINGS: dict[str, float] = {
    "NaN": math.nan,
    "Infinity": math.inf,
    "-Infinity": -math.inf,
}
"""How non-finite numbers are spelled where a field allows them (JSON has no NaN)."""

WALL_TIME_PATTERN = r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:\d{2})$"
"""ISO 8601 wall-clock time with seconds and a UTC offset, e.g. ``2025-03-01T09:15:02.5+00:00``."""

EVENT_KIND_PATTERN = r"^[a-z][a-z0-9_]*$"

EVENT_KINDS: dict[str, str] = {
    "trial_start": "the trial's motion starts (t = 0); detail: {}",
    "trial_end": "the trial ended normally; detail: {}",
    "section_enter": "the car enters a rated section; detail: {section: id, name}",
    "section_exit": "the car leaves a rated section; detail: {section: id, name}",
    "supervision_stop": "workspace supervision starts a stop trajectory (ch. 3.7.1); "
    "detail: {subsystem: tripod|hexapod, limit, ...}",
    "supervision_hold": "the supervised subsystem is at rest and held for t_hold; detail as stop",
    "supervision_fade": "the supervised subsystem fades back into the MCA motion; detail as stop",
    "deadline_miss": "a 100 Hz step missed its deadline; detail: {step, late_ms, action}",
    "abort": "the trial was aborted; detail: {reason: sickness|technical|other, note}",
    "knob_datagram_gap": "knob datagrams were lost; detail: {first_missing, count}",
    "note": "a free note of the experiment leader; detail: {text}",
}
"""Documented event kinds. The set is open: any ``snake_case`` kind is valid."""


def t_to_ns(t: float) -> int:
    """Convert a trial time [s] to the MCAP log time [ns] (nearest integer, ties to even)."""
    return round(t * 1e9)


@dataclass(frozen=True)
class Field:
    """One field of a topic's messages (the single source of schema, decoder and columns).

    Attributes
    ----------
    name : str
        JSON key.
    kind : str
        ``number`` (finite), ``integer``, ``boolean``, ``string``, ``vector`` (fixed-length
        array of finite numbers), ``object`` (nested :attr:`fields`), ``raw`` (number, null or a
        non-finite spelling), ``mapping`` (free JSON object), ``scalar`` (number, string,
        boolean, null or a non-finite spelling).
    description : str
        What the field is; the unit is appended in the JSON Schema.
    unit : str
        Unit of a number or of every vector component ("" for dimensionless).
    components : tuple of str
        Vector component names (their number is the array length).
    component_units : tuple of str
        Per-component units where they differ (a pose: m, m, rad).
    minimum, maximum : float or None
        Inclusive bounds of a number or integer.
    nullable : bool
        ``null`` is allowed (number and integer fields).
    pattern : str or None
        Regular expression a string must match (``re.search`` semantics, as JSON Schema).
    fields : tuple of Field
        Members of an ``object`` field.
    required : bool
        The key must be present.
    cdr_description : str
        Format 2's wording of :attr:`description` where that speaks of JSON (``null``, the
        non-finite spellings); "" where the description holds for both formats.
    """

    name: str
    kind: FieldKind
    description: str
    unit: str = ""
    components: tuple[str, ...] = ()
    component_units: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    nullable: bool = False
    pattern: str | None = None
    fields: tuple[Field, ...] = ()
    required: bool = True
    cdr_description: str = ""

    def unit_of(self, index: int) -> str:
        """Return the unit of vector component ``index``."""
        return self.component_units[index] if self.component_units else self.unit


@dataclass(frozen=True)
class Column:
    """A flattened DataFrame column: a leaf field or one vector component.

    Attributes
    ----------
    label : str
        Column name, e.g. ``tripod.pos_psi [rad]``.
    path : str
        Dotted JSON path of the field, e.g. ``tripod.pos``.
    field : Field
        The leaf field.
    index : int or None
        Vector component index, None for a scalar leaf.
    """

    label: str
    path: str
    field: Field
    index: int | None = None


@dataclass(frozen=True)
class Topic:
    """A recording topic: name, schema name, fields and nominal rate.

    Attributes
    ----------
    name : str
        MCAP topic, e.g. ``/vehicle/motion``.
    schema_name : str
        JSON Schema title and MCAP schema name, e.g. ``cuelab.VehicleMotion``.
    description : str
        What one message is.
    fields : tuple of Field
        The message fields (``t`` first).
    rate_hz : float or None
        Nominal sample rate [Hz]; None for topics written as things happen.
    extra_fields : bool
        Additional scalar fields are allowed (``/mca/diagnostics``).
    chunk_group : str
        Topics of one group share MCAP chunks, and a chunk holds one group only: ``trial``
        (vehicle motion, cues, ratings, events: what the analysis reads) or ``simulator``
        (command, actuators, diagnostics: 75 % of a trial's bytes), so that a reader of the
        trial topics decompresses only their chunks.
    fixed_layout : bool
        Every message has the same fields of fixed size (numbers, integers, booleans,
        vectors, the knob's ``raw``): format 2 writes it as CDR (:mod:`ratings.recording.cdr`),
        and it can be written a block of samples at a time (:mod:`ratings.recording.samples`).
    """

    name: str
    schema_name: str
    description: str
    fields: tuple[Field, ...]
    rate_hz: float | None = None
    extra_fields: bool = False
    chunk_group: str = "trial"
    fixed_layout: bool = False

    @cached_property
    def columns(self) -> tuple[Column, ...]:
        """The flattened columns of the declared fields, in field order."""
        return tuple(_columns(self.fields, ""))

    @cached_property
    def allows_nonfinite(self) -> bool:
        """Whether some field of this topic may hold non-finite spellings."""
        return self.extra_fields or any(
            c.field.kind in ("raw", "mapping", "scalar") for c in self.columns
        )


def _columns(fields: tuple[Field, ...], prefix: str):
    for leaf in fields:
        path = prefix + leaf.name
        if leaf.kind == "object":
            yield from _columns(leaf.fields, path + ".")
        elif leaf.kind == "vector":
            for i, component in enumerate(leaf.components):
                yield Column(f"{path}_{component} [{leaf.unit_of(i)}]", path, leaf, i)
        else:
            yield Column(f"{path} [{leaf.unit}]" if leaf.unit else path, path, leaf)


# --- field catalogue -----------------------------------------------------------------------

_T = Field("t", "number", "Time since trial start on the simulation clock", "s", minimum=0.0)
_XYZ = ("x", "y", "z")
_TRIPOD_DOF = ("x", "y", "psi")
_HEXAPOD_DOF = ("x", "y", "z", "phi", "theta", "psi")


def _vector(name: str, description: str, components: tuple[str, ...], *units: str) -> Field:
    if len(units) == 1:
        return Field(name, "vector", description, unit=units[0], components=components)
    return Field(name, "vector", description, components=components, component_units=units)


def _dof_block(name: str, description: str, dofs: tuple[str, ...]) -> Field:
    lin = ["m" if d in _XYZ else "rad" for d in dofs]
    vel = [u + "/s" for u in lin]
    acc = [u + "/s^2" for u in lin]
    return Field(
        name,
        "object",
        description,
        fields=(
            _vector("pos", "Position (Cardan angles for rotations)", dofs, *lin),
            _vector("vel", "Velocity: time derivative of pos", dofs, *vel),
            _vector("acc", "Acceleration: time derivative of vel", dofs, *acc),
        ),
    )


def _actuator_block(name: str, n: int) -> Field:
    legs = tuple(str(i) for i in range(1, n + 1))
    return Field(
        name,
        "object",
        f"The {n} {name} actuators in the order of the simulator definition",
        fields=(
            _vector("length", "Actuator lengths", legs, "m"),
            _vector("vel", "Actuator velocities", legs, "m/s"),
            _vector("acc", "Actuator accelerations", legs, "m/s^2"),
        ),
    )


_PROVENANCE = (
    Field("entered_by", "string", "Who entered the rating (experiment leader id)", pattern=r"\S"),
    Field(
        "wall_time",
        "string",
        "Wall-clock time of entry, ISO 8601 with UTC offset",
        pattern=WALL_TIME_PATTERN,
    ),
)

VEHICLE = Topic(
    "/vehicle/motion",
    "cuelab.VehicleMotion",
    "Vehicle reference motion at the driver's head (frame V, ISO 8855, z up)",
    (
        _T,
        _vector(
            "f", "Specific force in frame V, gravity included (f_z = +g at rest)", _XYZ, "m/s^2"
        ),
        _vector("omega", "Angular velocity of frame V relative to I, in V", _XYZ, "rad/s"),
        _vector("p", "Vehicle position in the inertial frame I", _XYZ, "m"),
        Field("heading", "number", "Yaw angle of the vehicle in I (continuous)", "rad"),
        Field("speed", "number", "Longitudinal speed", "m/s"),
        Field("s", "number", "Road station (distance along the course)", "m"),
        Field(
            "section", "integer", "Rated-section id (1-based); 0 outside rated sections", minimum=0
        ),
    ),
    rate_hz=100.0,
    fixed_layout=True,
)

COMMAND = Topic(
    "/sim/command",
    "cuelab.SimCommand",
    "Simulator command: the nine DoFs on position, velocity and acceleration level",
    (
        _T,
        _dof_block("tripod", "Tripod pose in the inertial frame I", _TRIPOD_DOF),
        _dof_block(
            "hexapod", "Hexapod pose relative to the tripod frame T (eq. 2.7-2.8)", _HEXAPOD_DOF
        ),
    ),
    rate_hz=100.0,
    chunk_group="simulator",
    fixed_layout=True,
)

CUES = Topic(
    "/sim/cues",
    "cuelab.SimCues",
    "Cues at the CRP in frame H from the command with the full kinematics (eq. 2.10, 2.17)",
    (
        _T,
        _vector("f", "Specific force at the CRP in frame H, gravity included", _XYZ, "m/s^2"),
        _vector("omega", "Angular velocity of frame H relative to I, in H", _XYZ, "rad/s"),
    ),
    rate_hz=100.0,
    fixed_layout=True,
)

ACTUATORS = Topic(
    "/sim/actuators",
    "cuelab.SimActuators",
    "Actuator lengths, velocities and accelerations (inverse kinematics of the command)",
    (
        _T,
        _actuator_block("tripod", 3),
        _actuator_block("hexapod", 6),
        Field("in_limits", "boolean", "Every actuator and DoF within its limits at this sample"),
    ),
    rate_hz=100.0,
    chunk_group="simulator",
    fixed_layout=True,
)

CONTINUOUS = Topic(
    "/rating/continuous",
    "cuelab.ContinuousRating",
    "Continuous PMI rating with the knob (CR), sampled at 100 Hz",
    (
        _T,
        Field(
            "value",
            "number",
            "Rating on the 0-10 scale (0 no incongruence, 10 large mismatch) from raw by the "
            "knob calibration; null when raw is missing, not finite or outside the calibrated "
            "range (never clipped)",
            minimum=0.0,
            maximum=10.0,
            nullable=True,
            cdr_description="Rating on the 0-10 scale (0 no incongruence, 10 large mismatch) "
            "from raw by the knob calibration; missing when raw is missing, not finite or "
            "outside the calibrated range (never clipped)",
        ),
        Field(
            "raw",
            "raw",
            "Device value as read, in device units; null if the device gave none; "
            "'NaN'/'Infinity'/'-Infinity' for non-finite device values",
            cdr_description="Device value as read, in device units, NaN or Inf where the "
            "device gave them; missing if the device gave none",
        ),
        Field(
            "seq",
            "integer",
            "Sample number on the knob's 100 Hz grid (t = seq * 10 ms); "
            "a jump means missed samples",
            minimum=0,
        ),
    ),
    rate_hz=100.0,
    fixed_layout=True,
)

POSTHOC = Topic(
    "/rating/posthoc",
    "cuelab.PosthocRating",
    "Post-hoc PMI rating of the whole drive (PR); a later record corrects an earlier one",
    (
        _T,
        Field("value", "number", "Rating on the 0-10 scale; may exceed 10", minimum=0.0),
        *_PROVENANCE,
    ),
)

SECTION = Topic(
    "/rating/section",
    "cuelab.SectionRating",
    "Section-wise PMI rating (SPR); corrections are new records naming the one they replace",
    (
        _T,
        Field(
            "section",
            "integer",
            "Rated-section id (1-based, as /vehicle/motion section)",
            minimum=1,
        ),
        Field("value", "number", "Rating on the 0-10 scale; may exceed 10", minimum=0.0),
        *_PROVENANCE,
        Field(
            "replaces",
            "integer",
            "Record number (MCAP sequence on /rating/section) of the rating this record "
            "corrects; null for a first entry",
            minimum=0,
            nullable=True,
        ),
    ),
)

EVENTS = Topic(
    "/trial/events",
    "cuelab.TrialEvent",
    # the schema's description is part of format 1 (the module is now ratings.recording.topics)
    "Things that happen during a trial (open set of kinds, see ratings.topics.EVENT_KINDS)",
    (
        _T,
        Field(
            "kind",
            "string",
            "Event kind, snake_case: " + ", ".join(EVENT_KINDS) + ", ...",
            pattern=EVENT_KIND_PATTERN,
        ),
        Field("detail", "mapping", "Kind-specific details (non-finite numbers as strings)"),
    ),
)

DIAGNOSTICS = Topic(
    "/mca/diagnostics",
    "cuelab.McaDiagnostics",
    "Per-step MCA diagnostics; additional scalar fields are allowed",
    (
        _T,
        Field("step_ms", "number", "Wall time the MCA step took", "ms", minimum=0.0),
        Field("solve_ms", "scalar", "Wall time of the QP solve", "ms", required=False),
        Field("iterations", "scalar", "Solver iterations", required=False),
        Field("status", "scalar", "Solver status", required=False),
        Field("slack", "scalar", "Constraint slack used", required=False),
        Field("objective", "scalar", "Objective value", required=False),
        Field("violation", "scalar", "Largest constraint violation", required=False),
    ),
    rate_hz=100.0,
    extra_fields=True,
    chunk_group="simulator",
)

TOPICS: dict[str, Topic] = {
    topic.name: topic
    for topic in (
        VEHICLE,
        COMMAND,
        CUES,
        ACTUATORS,
        CONTINUOUS,
        POSTHOC,
        SECTION,
        EVENTS,
        DIAGNOSTICS,
    )
}
"""Every topic of the format, by name, in the order the recorder registers them."""


# --- JSON Schema ---------------------------------------------------------------------------

_SCALAR_SCHEMA = {"type": ["number", "string", "boolean", "null"]}
_NONFINITE_SCHEMA = {"enum": list(NONFINITE_SPELLINGS)}


def field_description(field: Field, cdr: bool = False) -> str:
    """Return a field's description with its unit(s) appended (JSON Schema, ros2msg comments).

    ``cdr``: in format 2's wording (:attr:`Field.cdr_description`, where there is one).
    """
    description = (cdr and field.cdr_description) or field.description
    if field.kind == "vector":
        units = [field.unit_of(i) for i in range(len(field.components))]
        if len(set(units)) == 1:
            return f"{description}; [{', '.join(field.components)}] [{units[0]}]"
        parts = ", ".join(f"{c} [{u}]" for c, u in zip(field.components, units, strict=True))
        return f"{description}; [{parts}]"
    if field.unit:
        return f"{description} [{field.unit}]"
    dimensionless = field.kind in ("number", "integer")
    return f"{description} [-]" if dimensionless else description


def _field_schema(field: Field) -> dict[str, Any]:
    schema: dict[str, Any]
    if field.kind in ("number", "integer"):
        schema = {"type": [field.kind, "null"] if field.nullable else field.kind}
        if field.minimum is not None:
            schema["minimum"] = field.minimum
        if field.maximum is not None:
            schema["maximum"] = field.maximum
    elif field.kind == "boolean":
        schema = {"type": "boolean"}
    elif field.kind == "string":
        schema = {"type": "string", "minLength": 1}
        if field.pattern:
            schema["pattern"] = field.pattern
    elif field.kind == "vector":
        n = len(field.components)
        schema = {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}
    elif field.kind == "object":
        schema = _object_schema(field.fields, extra=False)
    elif field.kind == "raw":
        schema = {"anyOf": [{"type": ["number", "null"]}, _NONFINITE_SCHEMA]}
    elif field.kind == "mapping":
        schema = {"type": "object"}
    else:  # scalar
        schema = dict(_SCALAR_SCHEMA)
    return {"description": field_description(field), **schema}


def _object_schema(fields: tuple[Field, ...], extra: bool) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": {f.name: _field_schema(f) for f in fields},
        "required": [f.name for f in fields if f.required],
        "additionalProperties": dict(_SCALAR_SCHEMA) if extra else False,
    }


def json_schema(topic: Topic) -> dict[str, Any]:
    """Return the JSON Schema (draft-07) of a topic's messages, as stored in recordings."""
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": topic.schema_name,
        "description": f"{topic.description} (topic {topic.name})",
        **_object_schema(topic.fields, topic.extra_fields),
    }


# --- encoding ------------------------------------------------------------------------------


def nonfinite_to_json(value: Any) -> Any:
    """Replace non-finite floats, also inside lists and mappings, by their spellings."""
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if isinstance(value, np.generic | np.ndarray):
        return nonfinite_to_json(value.tolist())
    if isinstance(value, Mapping):
        return {k: nonfinite_to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [nonfinite_to_json(v) for v in value]
    return value


def _plain(value: Any) -> Any:
    """``enc_hook``: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


_ENCODER = msgspec.json.Encoder(enc_hook=_plain)


def encode_message(topic: Topic, message: Mapping[str, Any]) -> bytes:
    """Encode a message as compact JSON (UTF-8; floats in shortest round-trip form).

    Where the topic allows them (``raw``, diagnostics, event details), non-finite numbers are
    first replaced by their spellings. Elsewhere a non-finite number is encoded as ``null``,
    which the schema check rejects (``nonfinite_paths`` names the field).

    Raises
    ------
    MessageError
        A value cannot be encoded as JSON.
    """
    if topic.allows_nonfinite:
        message = nonfinite_to_json(message)
    try:
        return _ENCODER.encode(message)
    except (TypeError, msgspec.EncodeError) as error:
        raise MessageError(f"{topic.name}: message is not JSON-serialisable: {error}") from None


def nonfinite_paths(value: Any, path: str = ""):
    """Yield the JSON paths (``tripod.pos[1]``) of non-finite floats in a message."""
    if isinstance(value, float) and not math.isfinite(value):
        yield path
    elif isinstance(value, Mapping):
        for key, item in value.items():
            yield from nonfinite_paths(item, f"{path}.{key}" if path else str(key))
    elif isinstance(value, list | tuple | np.ndarray):
        for i, item in enumerate(value):
            yield from nonfinite_paths(item, f"{path}[{i}]")
