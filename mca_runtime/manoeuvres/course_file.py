"""Course files: the TOML format of courses, read into a validated course.

File format (``protocols/manoeuvres/<name>.toml``)
--------------------------------------------------
Top level::

    description = "what the course is and where it comes from"
    rated_sections = ["Acceleration procedure", "Roundabout"]  # ids 1, 2, … in this order

    [driver]                 # the nominal driver (all keys optional; defaults shown)
    accel_mps2 = 2.0         # acceleration to a higher speed target [m/s²]
    decel_mps2 = 2.5         # braking for curves, stops and the end of the course [m/s²]
    lateral_mps2 = 4.0       # comfort limit of the lateral acceleration v²κ [m/s²]
    jerk_mps3 = 3.0          # bound of the longitudinal jerk [m/s³]

    [vehicle]                # first-order roll model (defaults shown)
    roll_gain_deg_per_mps2 = 0.5
    roll_time_constant_s = 0.2

Then one ``[[section]]`` table per section, in driving order, each with a ``kind``:

==============  ==========================================================================
kind            keys (required, then optional)
==============  ==========================================================================
``straight``    ``length_m``
``curve``       ``radius_m``, ``angle_deg`` (> 0), ``direction`` (``"left"``/``"right"``);
                ``transition_m``: clothoid length at entry and at exit (curvature ramps
                linearly), default ``min(radius/2, radius·angle/2)``
``roundabout``  ``radius_m`` (circulating path), ``exit_angle_deg`` (angle from the entry
                arm to the exit arm around the island, in the direction of circulation;
                90 = first exit of a four-arm roundabout; heading change = exit angle −
                180°); ``entry_radius_m``, ``exit_radius_m`` (default 1.5 × radius),
                ``deflection_deg`` (heading change of the entry and of the exit curve,
                default 45), ``circulation`` (``"counterclockwise"``, right-hand traffic,
                default, or ``"clockwise"``)
``lane_change`` ``length_m`` (longitudinal), ``offset_m`` (lateral, + = to the left)
``crest``       ``length_m``, ``radius_m`` (vertical radius at the top); the road rises and
``sag``         falls back to its height (sag: falls and rises), grade 0 at both ends
``speed``       ``speed_kmh``; ``accel_mps2`` (to speed up to it after this point),
                ``decel_mps2`` (to slow down to it before this point)
``stop``        ``dwell_s`` (standstill time; ≥ 0)
==============  ==========================================================================

Geometric sections (all but ``speed`` and ``stop``) may carry ``name`` (unique within the
course) and ``rated`` (a name from ``rated_sections``; omitted = id 0, not in any rated
section). A rated section covers one contiguous run of geometric sections. ``speed`` and
``stop`` are points between geometric sections. The course starts at rest; the first
geometric section must be preceded by a ``speed`` target; the course ends at rest.

Derived course (same geometry, other rated sections)::

    description = "…"
    base = "thesis-urban"            # a shipped course (or a path relative to this file)
    rated_sections = ["Acc. procedure", "Roundabout"]
    [relabel]                        # base section name -> rated section here; others 0
    "acceleration" = "Acc. procedure"

Units: lengths m, angles degrees, speeds km/h in the file (the key suffix says which);
everything is SI and radians once loaded. Angles and directions follow ISO 8855 (z up,
positive yaw = to the left).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import protocols
from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.course import (
    GEOMETRIC,
    KMH,
    Course,
    Curve,
    DriverParameters,
    LaneChange,
    Section,
    SpeedTarget,
    Stop,
    Straight,
    VehicleParameters,
    VerticalCurve,
)

__all__ = ["course_path", "load_course", "read_toml"]


_GEOMETRIC_KEYS = {"name", "rated"}
_KIND_KEYS: dict[str, tuple[set[str], set[str]]] = {
    "straight": ({"length_m"}, _GEOMETRIC_KEYS),
    "curve": ({"radius_m", "angle_deg", "direction"}, {"transition_m"} | _GEOMETRIC_KEYS),
    "roundabout": (
        {"radius_m", "exit_angle_deg"},
        {"entry_radius_m", "exit_radius_m", "deflection_deg", "circulation", "transition_m"}
        | _GEOMETRIC_KEYS,
    ),
    "lane_change": ({"length_m", "offset_m"}, _GEOMETRIC_KEYS),
    "crest": ({"length_m", "radius_m"}, _GEOMETRIC_KEYS),
    "sag": ({"length_m", "radius_m"}, _GEOMETRIC_KEYS),
    "speed": ({"speed_kmh"}, {"accel_mps2", "decel_mps2"}),
    "stop": ({"dwell_s"}, set()),
}
_TOP_KEYS = {"description", "rated_sections", "driver", "vehicle", "section"}
_DERIVED_KEYS = {"description", "rated_sections", "base", "relabel"}
_DRIVER_KEYS = {"accel_mps2": "accel", "decel_mps2": "decel", "lateral_mps2": "lateral",
                "jerk_mps3": "jerk"}


class _Table:
    """Typed access to one TOML table with messages naming file, table and key."""

    def __init__(self, data: dict, where: str) -> None:
        self.data = data
        self.where = where

    def fail(self, key: str, expected: str, found: object) -> ManoeuvreError:
        return ManoeuvreError(f"{self.where} key {key!r}: expected {expected}, found {found!r}")

    def check_keys(self, required: set[str], optional: set[str]) -> None:
        missing = sorted(required - self.data.keys())
        if missing:
            raise ManoeuvreError(f"{self.where}: missing key {missing[0]!r}")
        unknown = sorted(self.data.keys() - required - optional)
        if unknown:
            allowed = ", ".join(sorted(required | optional))
            raise ManoeuvreError(
                f"{self.where}: unknown key {unknown[0]!r} (expected one of: {allowed})"
            )

    def number(self, key: str, *, minimum: float = 0.0, inclusive: bool = False,
               default: float | None = None, below: float | None = None) -> float:
        value = self.data.get(key, default)
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if not numeric or not math.isfinite(value):
            raise self.fail(key, "a number", value)
        low_ok = value >= minimum if inclusive else value > minimum
        if not low_ok or (below is not None and value >= below):
            relation = ">=" if inclusive else ">"
            bound = f"{relation} {minimum:g}" + (f" and < {below:g}" if below is not None else "")
            raise self.fail(key, f"a number {bound}", value)
        return float(value)

    def optional_number(self, key: str, **kwargs: object) -> float | None:
        return self.number(key, **kwargs) if key in self.data else None

    def text(self, key: str, choices: tuple[str, ...] | None = None, default: str = "") -> str:
        value = self.data.get(key, default)
        if not isinstance(value, str) or (choices is not None and value not in choices):
            expected = "one of " + ", ".join(repr(c) for c in choices) if choices else "a string"
            raise self.fail(key, expected, value)
        return value


def course_path(name: str) -> Path:
    """Return the definition file of the shipped course or manoeuvre ``name``.

    Raises
    ------
    ManoeuvreError
        If no such file is shipped (the message lists the shipped names).
    """
    try:
        return protocols.data_path("manoeuvres", f"{name}.toml")
    except FileNotFoundError:
        shipped = ", ".join(p.removesuffix(".toml") for p in protocols.list_names("manoeuvres",
                                                                                ".toml"))
        raise ManoeuvreError(
            f"unknown manoeuvre {name!r} (shipped: {shipped or 'none'})"
        ) from None


def read_toml(path: Path) -> dict:
    """Read a TOML file; errors name the file (and TOML's line and column)."""
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ManoeuvreError(f"{path}: no such course file") from None
    except tomllib.TOMLDecodeError as error:
        raise ManoeuvreError(f"{path}: invalid TOML: {error}") from None


def load_course(name_or_path: str | Path) -> Course:
    """Load and validate a course definition (shipped name or path to a ``.toml`` file).

    Raises
    ------
    ManoeuvreError
        With one line naming the file, the section number and key, what was expected and
        what was found.
    """
    return _load(name_or_path, ())


def _load(name_or_path: str | Path, chain: tuple[Path, ...]) -> Course:
    text = str(name_or_path)
    path = Path(text) if text.endswith(".toml") else course_path(text)
    if path.resolve() in chain:
        raise ManoeuvreError(f"{path}: key 'base': derived courses form a cycle")
    data = read_toml(path)
    if "recorded" in data:
        raise ManoeuvreError(f"{path}: is a recorded drive, not a course definition")
    if "base" in data:
        return _load_derived(path, data, (*chain, path.resolve()))
    _Table(data, str(path)).check_keys(set(), _TOP_KEYS)
    driver = _driver(data.get("driver", {}), path)
    vehicle = _vehicle(data.get("vehicle", {}), path)
    rated_names = _rated_names(data, path)
    sections: list[Section] = []
    used_names: set[str] = set()
    raw_sections = data.get("section", [])
    if not isinstance(raw_sections, list):
        raise ManoeuvreError(f"{path}: key 'section': expected [[section]] tables")
    for index, raw in enumerate(raw_sections, start=1):
        if not isinstance(raw, dict):
            raise ManoeuvreError(f"{path}: [[section]] {index}: expected a table, found {raw!r}")
        sections.extend(_section(_Table(raw, f"{path}: [[section]] {index}"), rated_names,
                                 used_names))
    return Course(
        name=path.stem,
        sections=tuple(sections),
        rated_sections=rated_names,
        driver=driver,
        vehicle=vehicle,
        description=_Table(data, str(path)).text("description"),
        source=str(path),
    )


def _rated_names(data: dict, path: Path) -> tuple[str, ...]:
    names = data.get("rated_sections", [])
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise ManoeuvreError(
            f"{path}: key 'rated_sections': expected a list of non-empty names, found {names!r}"
        )
    if len(set(names)) != len(names):
        raise ManoeuvreError(f"{path}: key 'rated_sections': names must be unique")
    return tuple(names)


def _rated_id(table: _Table, rated_names: tuple[str, ...]) -> int:
    if "rated" not in table.data:
        return 0
    label = table.data["rated"]
    if label not in rated_names:
        raise table.fail("rated", "a name from rated_sections " + repr(list(rated_names)), label)
    return rated_names.index(label) + 1


def _section(table: _Table, rated_names: tuple[str, ...], used_names: set[str]) -> list[Section]:
    kind = table.data.get("kind")
    if kind not in _KIND_KEYS:
        raise table.fail("kind", "one of " + ", ".join(_KIND_KEYS), kind)
    table.where += f" ({kind})"
    required, optional = _KIND_KEYS[kind]
    table.check_keys(required | {"kind"}, optional)
    if kind == "speed":
        return [SpeedTarget(
            speed=table.number("speed_kmh") * KMH,
            accel=table.optional_number("accel_mps2"),
            decel=table.optional_number("decel_mps2"),
        )]
    if kind == "stop":
        return [Stop(dwell=table.number("dwell_s", inclusive=True))]
    name = table.text("name")
    if name and name in used_names:
        raise table.fail("name", "a name unique in the course", name)
    used_names.add(name)
    rated = _rated_id(table, rated_names)
    if kind == "straight":
        return [Straight(table.number("length_m"), name, rated)]
    if kind == "lane_change":
        offset = table.data.get("offset_m")
        length = table.number("length_m")
        if isinstance(offset, bool) or not isinstance(offset, int | float) or offset == 0:
            raise table.fail("offset_m", "a non-zero number", offset)
        if abs(offset) >= length:
            raise table.fail("offset_m", f"|offset| < length_m = {length:g}", offset)
        return [LaneChange(length, float(offset), name, rated)]
    if kind in ("crest", "sag"):
        length, radius = table.number("length_m"), table.number("radius_m")
        if length >= 2.0 * radius:
            raise table.fail("length_m", f"< 2 × radius_m = {2 * radius:g} (grade < 45°)", length)
        return [VerticalCurve(length, radius, kind == "crest", name, rated)]
    if kind == "curve":
        sign = 1.0 if table.text("direction", ("left", "right")) == "left" else -1.0
        return [_curve(table, table.number("radius_m"),
                       sign * math.radians(table.number("angle_deg", below=360.0)), name, rated)]
    return _roundabout(table, name, rated)


def _curve(table: _Table, radius: float, angle: float, name: str, rated: int) -> Curve:
    arc = radius * abs(angle)
    default = min(0.5 * radius, 0.5 * arc)
    transition = table.number("transition_m", inclusive=True, default=default)
    if transition > arc:
        raise table.fail("transition_m", f"<= radius × angle = {arc:.3g} m", transition)
    return Curve(radius, angle, transition, name, rated)


def _roundabout(table: _Table, name: str, rated: int) -> list[Section]:
    radius = table.number("radius_m")
    exit_angle = math.radians(table.number("exit_angle_deg", below=360.0))
    entry_radius = table.number("entry_radius_m", default=1.5 * radius)
    exit_radius = table.number("exit_radius_m", default=1.5 * radius)
    deflection = math.radians(table.number("deflection_deg", default=45.0, below=90.0))
    ccw = table.text("circulation", ("counterclockwise", "clockwise"),
                     default="counterclockwise") == "counterclockwise"
    circulate = exit_angle - math.pi + 2.0 * deflection
    if circulate <= 0:
        raise table.fail(
            "exit_angle_deg",
            f"> {180 - 2 * math.degrees(deflection):.0f} (= 180 − 2 × deflection_deg), so "
            "that the path circulates",
            math.degrees(exit_angle),
        )
    sign = 1.0 if ccw else -1.0
    parts = ((entry_radius, -sign * deflection, "entry"), (radius, sign * circulate, "circulate"),
             (exit_radius, -sign * deflection, "exit"))
    return [_curve(table, r, angle, f"{name}/{part}" if name else "", rated)
            for r, angle, part in parts]


def _subtable(data: object, path: Path, key: str, keys: set[str]) -> _Table:
    if not isinstance(data, dict):
        raise ManoeuvreError(f"{path}: key {key!r}: expected a table, found {data!r}")
    table = _Table(data, f"{path}: [{key}]")
    table.check_keys(set(), keys)
    return table


def _driver(data: object, path: Path) -> DriverParameters:
    table = _subtable(data, path, "driver", set(_DRIVER_KEYS))
    defaults = DriverParameters()
    return DriverParameters(**{
        attr: table.number(key, default=getattr(defaults, attr))
        for key, attr in _DRIVER_KEYS.items()
    })


def _vehicle(data: object, path: Path) -> VehicleParameters:
    table = _subtable(data, path, "vehicle", {"roll_gain_deg_per_mps2", "roll_time_constant_s"})
    defaults = VehicleParameters()
    gain = table.number("roll_gain_deg_per_mps2", inclusive=True,
                        default=math.degrees(defaults.roll_gain))
    return VehicleParameters(
        roll_gain=math.radians(gain),
        roll_time_constant=table.number("roll_time_constant_s",
                                        default=defaults.roll_time_constant),
    )


def _load_derived(path: Path, data: dict, chain: tuple[Path, ...]) -> Course:
    top = _Table(data, str(path))
    top.check_keys({"base"}, _DERIVED_KEYS)
    base_name = top.text("base")
    base_ref = str(path.parent / base_name) if base_name.endswith(".toml") else base_name
    base = _load(base_ref, chain)
    rated_names = _rated_names(data, path)
    relabel = data.get("relabel", {})
    if not isinstance(relabel, dict):
        raise ManoeuvreError(f"{path}: key 'relabel': expected a table, found {relabel!r}")
    known = {s.name.split("/")[0] for s in base.geometric_sections if s.name}
    relabel_table = _Table(relabel, f"{path}: [relabel]")
    for key, label in relabel.items():
        if key not in known:
            raise ManoeuvreError(
                f"{path}: [relabel] key {key!r}: expected a section name of {base.name!r} "
                f"({', '.join(sorted(known))})"
            )
        if label not in rated_names:
            raise relabel_table.fail(key, "a name from rated_sections " + repr(list(rated_names)),
                                     label)
    sections = tuple(
        _with_rated(s, rated_names, relabel) if isinstance(s, GEOMETRIC) else s
        for s in base.sections
    )
    return Course(
        name=path.stem,
        sections=sections,
        rated_sections=rated_names,
        driver=base.driver,
        vehicle=base.vehicle,
        description=top.text("description"),
        geometry_name=base.geometry_name,
        source=str(path),
    )


def _with_rated(section, rated_names: tuple[str, ...], relabel: dict[str, str]):
    label = relabel.get(section.name.split("/")[0]) if section.name else None
    return replace(section, rated=rated_names.index(label) + 1 if label else 0)
