"""Typed reads of a parsed protocol with one ``file:line: key: expected …, found …`` per problem.

:class:`Checker` collects every issue instead of stopping at the first, so a researcher fixes
a broken protocol in one pass; ``raise_if_any`` raises them together as a ProtocolError.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from study.exceptions import ProtocolError
from study.protocol._toml_lines import format_key_path, key_line
from study.protocol.exclusion import MEASURES, ExclusionRules, Override
from study.protocol.randomize import SCHEMES

__all__ = [
    "KNOWN_KEYS",
    "MCA_KINDS",
    "OPEN_LOOP_ONLY",
    "RATING_METHODS",
    "SCHEMES",
    "Checker",
    "read_exclusion",
]

MCA_KINDS = ("filt", "mpc", "opt", "off", "hyb", "external")
"""MCA kinds a condition can use (``external``: precomputed motion from a file)."""
OPEN_LOOP_ONLY = frozenset({"opt", "off", "external"})
"""Kinds that need the whole manoeuvre in advance (ideal prediction, full horizon, precomputed)."""
RATING_METHODS = ("CR", "PR", "SPR")
"""Continuous, post-hoc and section-wise post-hoc rating (ch. 6.4.1, 8.5.1)."""

KNOWN_KEYS: dict[str, tuple[str, ...]] = {
    "top": ("study", "seed", "knob", "conditions", "phases", "policy", "exclusion",
            "section_groups", "session", "link", "quality"),
    "session": ("start",),
    "link": ("vehicle_timeout_ms", "lockstep_timeout_s", "ack_timeout_ms"),
    "quality": ("max_missing_samples_pct", "max_deadline_misses_pct", "max_supervision_stops",
                "max_knob_invalid_pct"),
    "study": ("id", "title", "description"),
    "seed": ("policy", "value"),
    "knob": ("raw_min", "raw_max"),
    "condition": ("name", "code", "mca", "params", "motion_file"),
    "training": ("kind", "name", "manoeuvre", "condition", "loop", "ratings", "sections",
                 "repetitions", "max_extra", "breaks"),
    "block": ("kind", "name", "conditions", "repetitions", "loop", "manoeuvre", "ratings",
              "sections", "randomization", "breaks"),
    "breaks": ("duration_s", "every"),
    "policy": ("interrupted", "technical", "max_attempts"),
    "exclusion": ("measure", "alpha_min", "alpha_borderline", "interitem_r_range",
                  "interitem_r_critical", "interitem_r_inspect", "pearson_r_critical",
                  "overrides"),
    "override": ("participant", "include", "reason"),
}
"""Allowed keys per table; anything else is reported (typos must not be ignored)."""

_MISSING = object()


def _show(value: object) -> str:
    """Render a found value the way it is written in TOML."""
    if value is _MISSING:
        return "nothing (key missing)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "a table {" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return str(value)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Checker:
    """Reads values from a parsed protocol and records what is wrong with them.

    Parameters
    ----------
    path : Path
        The protocol file (named in every message).
    text : str
        Its text, used to find the line of a key.
    """

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.text = text
        self.issues: list[str] = []

    def issue(self, at: Sequence[str | int], expected: str, found: object) -> None:
        """Record that ``at`` should be ``expected`` but is ``found``."""
        line = key_line(self.text, at)
        where = f"{self.path}:{line}" if line else str(self.path)
        self.issues.append(f"{where}: {format_key_path(at)}: expected {expected}, found "
                           f"{_show(found)}")

    def missing(self, at: Sequence[str | int], expected: str) -> None:
        """Record that the required key ``at`` is absent."""
        self.issue(at, expected, _MISSING)

    def raise_if_any(self) -> None:
        """Raise every recorded issue as one ProtocolError."""
        if self.issues:
            raise ProtocolError(self.issues)

    def _get(self, container: dict | None, at: tuple, default: object) -> object:
        """Return the value at ``at[-1]`` in ``container`` (``_MISSING`` reported if required)."""
        if container is None:
            return _MISSING
        value = container.get(at[-1], _MISSING)
        if value is _MISSING and default is _MISSING:
            self.issue(at, "a value", _MISSING)
        return default if value is _MISSING else value

    def known(self, container: dict | None, at: tuple, allowed: tuple[str, ...]) -> None:
        """Report every key of ``container`` that is not in ``allowed``."""
        for key in container or {}:
            if key not in allowed:
                self.issue((*at, key), "one of the keys " + ", ".join(allowed), key)

    def table(self, container: dict | None, at: tuple, *, required: bool = True) -> dict | None:
        """Read a (sub-)table; ``None`` if missing (reported when required) or not a table."""
        value = self._get(container, at, _MISSING if required else None)
        if value is None or value is _MISSING:
            return None
        if not isinstance(value, dict):
            self.issue(at, "a table", value)
            return None
        return value

    def array_of_tables(self, container: dict | None, at: tuple) -> list[dict]:
        """Read a non-empty array of tables (``[[conditions]]``); only the valid elements."""
        value = self._get(container, at, _MISSING)
        if value is _MISSING:
            return []
        if not isinstance(value, list) or not value:
            self.issue(at, f"one or more [[{at[-1]}]] tables", value)
            return []
        good = []
        for i, item in enumerate(value):
            if isinstance(item, dict):
                good.append(item)
            else:
                self.issue((*at, i), "a table", item)
        return good

    def string(
        self,
        container: dict | None,
        at: tuple,
        *,
        required: bool = True,
        pattern: re.Pattern | None = None,
        pattern_text: str = "",
    ) -> str | None:
        """Read a non-empty string, optionally matching ``pattern``."""
        value = self._get(container, at, _MISSING if required else None)
        if value is None or value is _MISSING:
            return None
        if not isinstance(value, str) or not value.strip():
            self.issue(at, "a non-empty string", value)
            return None
        if pattern is not None and not pattern.match(value):
            self.issue(at, pattern_text, value)
            return None
        return value

    def choice(
        self, container: dict | None, at: tuple, choices: Sequence[str], *,
        default: object = _MISSING,
    ) -> str | None:
        """Read one of ``choices``."""
        value = self._get(container, at, default)
        if value is _MISSING:
            return None
        if value not in choices or not isinstance(value, str):
            self.issue(at, "one of " + ", ".join(f'"{c}"' for c in choices), value)
            return None
        return value

    def integer(
        self, container: dict | None, at: tuple, *, minimum: int | None = None,
        maximum: int | None = None, default: object = _MISSING,
    ) -> int | None:
        """Read an integer within [minimum, maximum]."""
        value = self._get(container, at, default)
        if value is _MISSING:
            return None
        if not isinstance(value, int) or isinstance(value, bool):
            self.issue(at, "an integer", value)
            return None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            low = "" if minimum is None else f"≥ {minimum}"
            high = "" if maximum is None else f"≤ {maximum}"
            self.issue(at, "an integer " + " and ".join(s for s in (low, high) if s), value)
            return None
        return value

    def number(
        self, container: dict | None, at: tuple, *, minimum: float | None = None,
        maximum: float | None = None, default: object = _MISSING,
    ) -> float | None:
        """Read a finite number with minimum ≤ number ≤ maximum (either bound optional)."""
        value = self._get(container, at, default)
        if value is _MISSING or value is None:
            return None
        if not _is_number(value) or not math.isfinite(value):
            self.issue(at, "a finite number", value)
            return None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            if maximum is None:
                expected = f"a number ≥ {minimum:g}"
            elif minimum is None:
                expected = f"a number ≤ {maximum:g}"
            else:
                expected = f"a number from {minimum:g} to {maximum:g}"
            self.issue(at, expected, value)
            return None
        return float(value)

    def string_list(
        self, container: dict | None, at: tuple, *, choices: Sequence[str]
    ) -> tuple[str, ...] | None:
        """Read a non-empty list of distinct strings from ``choices``."""
        value = self._get(container, at, _MISSING)
        if value is _MISSING:
            return None
        expected = "a non-empty list of distinct values from " + ", ".join(
            f'"{c}"' for c in choices)
        if (not isinstance(value, list) or not value
                or any(v not in choices or not isinstance(v, str) for v in value)
                or len(set(value)) != len(value)):
            self.issue(at, expected, value)
            return None
        return tuple(value)

    def int_list(
        self, container: dict | None, at: tuple, *, minimum: int
    ) -> tuple[int, ...] | None:
        """Read a non-empty list of distinct integers ≥ minimum."""
        value = self._get(container, at, _MISSING)
        if value is _MISSING:
            return None
        if (not isinstance(value, list) or not value
                or any(not isinstance(v, int) or isinstance(v, bool) or v < minimum
                       for v in value)
                or len(set(value)) != len(value)):
            self.issue(at, f"a non-empty list of distinct integers ≥ {minimum}", value)
            return None
        return tuple(value)

    def number_pair(
        self, container: dict | None, at: tuple, *, required: bool
    ) -> tuple[float, float] | None:
        """Read a ``[low, high]`` pair of finite numbers with low ≤ high."""
        value = self._get(container, at, _MISSING if required else None)
        if value is None or value is _MISSING:
            return None
        if (not isinstance(value, list) or len(value) != 2
                or not all(_is_number(v) and math.isfinite(v) for v in value)
                or value[0] > value[1]):
            self.issue(at, "[low, high] with two numbers, low ≤ high", value)
            return None
        return float(value[0]), float(value[1])


def read_exclusion(check: Checker, data: dict) -> ExclusionRules | None:
    """Read the ``[exclusion]`` table: the inclusion rule of ch. 6.6.1 / 7.5.1 / 8.7.1."""
    at = ("exclusion",)
    table = check.table(data, at)
    if table is None:
        return None
    check.known(table, at, KNOWN_KEYS["exclusion"])
    measure = check.choice(table, (*at, "measure"), MEASURES)
    needed = {
        "alpha": ("alpha_min", "alpha_borderline", "interitem_r_range"),
        "interitem_r": ("interitem_r_critical",),
        "pearson_r": ("pearson_r_critical",),
    }.get(measure, ())
    optional = {"interitem_r": ("interitem_r_inspect",)}.get(measure, ())
    values: dict[str, object] = {}
    for key in KNOWN_KEYS["exclusion"]:
        if key in ("measure", "overrides"):
            continue
        if key not in needed and key not in optional:
            if key in table and measure is not None:
                check.issue((*at, key), f"no {key} with measure = \"{measure}\"", table[key])
            continue
        if key.endswith(("_borderline", "_range", "_inspect")):
            values[key] = check.number_pair(table, (*at, key), required=key in needed)
        else:
            values[key] = check.number(table, (*at, key))
    alpha_min, borderline = values.get("alpha_min"), values.get("alpha_borderline")
    if alpha_min is not None and borderline is not None and borderline[1] > alpha_min:
        check.issue((*at, "alpha_borderline"), f"a range ending at or below alpha_min = "
                    f"{alpha_min}", list(borderline))
    overrides = []
    seen: set[str] = set()
    items = table.get("overrides", [])
    if not isinstance(items, list):
        check.issue((*at, "overrides"), "a list of {participant, include, reason} tables", items)
        items = []
    for i, item in enumerate(items):
        where = (*at, "overrides", i)
        if not isinstance(item, dict):
            check.issue(where, "a table {participant, include, reason}", item)
            continue
        check.known(item, where, KNOWN_KEYS["override"])
        participant = check.string(item, (*where, "participant"))
        include = item.get("include", _MISSING)
        if not isinstance(include, bool):
            check.issue((*where, "include"), "true or false", include)
        reason = check.string(item, (*where, "reason"))
        if participant in seen:
            check.issue((*where, "participant"), "one override per participant", participant)
        seen.add(participant)
        if participant is not None and isinstance(include, bool) and reason is not None:
            overrides.append(Override(participant, include, reason))
    if measure is None:
        return None
    return ExclusionRules(measure=measure, overrides=tuple(overrides),
                          **{k: v for k, v in values.items() if v is not None})
