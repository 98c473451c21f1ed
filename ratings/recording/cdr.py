"""Format 2's encoding of the fixed-layout topics: ``ros2msg`` schemas and CDR messages.

The topics of fixed layout (:attr:`ratings.recording.topics.Topic.fixed_layout`: the 100 Hz
vehicle motion, command, cues, actuators and knob) are written as CDR messages (message
encoding ``cdr``) with a ``ros2msg`` schema named ``cuelab/msg/<Name>`` (schema encoding
``ros2msg``): the ROS 2 message definition generated from the topic's
:class:`~ratings.recording.topics.Field` declarations, each field commented with its
description and unit, nested objects appended as further definitions after a line of ``=``
(``MSG: cuelab/<Name>``), as ROS 2 bags store them. Foxglove decodes and plots them without
ROS; ``mcap-ros2-support`` reads them in Python (the tests compare every message).

Layout (:class:`CdrLayout`): the 4-byte encapsulation header ``00 01 00 00`` (CDR,
little-endian, no options), then the leaf fields in field order, objects inline, fixed-size
arrays without a length, each value aligned to its size counted from the end of the header
(CDR): numbers and vector components ``float64``, integers ``uint32``, booleans ``bool``
(one byte, 0 or 1). A value that may be missing — a nullable number, the knob's ``raw`` — is
followed by ``bool has_<name>``: false means missing, and the number is then NaN, never a 0.
Every message of a topic therefore has the same size, and the reader takes all of a topic's
messages out of the decompressed chunks with one numpy gather into a structured array
(:meth:`CdrLayout.decode`), then checks them column by column: size and header, finite
numbers, the bounds of the field catalogue, booleans 0/1, flags and numbers agreeing (a
missing value is NaN, a present one is a number).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any

import numpy as np

from ratings.exceptions import MessageError
from ratings.recording._decode import DecodedTopic
from ratings.recording._layout import records_at
from ratings.recording.topics import NONFINITE_SPELLINGS, Column, Field, Topic, field_description

__all__ = ["HEADER", "ROS2_PACKAGE", "CdrLayout", "cdr_layout", "definitions"]

HEADER = b"\x00\x01\x00\x00"
"""CDR encapsulation header of every message: CDR, little-endian, no options."""
ROS2_PACKAGE = "cuelab"
"""Package part of the ros2msg type names (``cuelab/msg/VehicleMotion``)."""
UINT32_MAX = 2**32 - 1
_SEPARATOR = "=" * 80
_TYPES = {"number": "float64", "raw": "float64", "vector": "float64", "integer": "uint32",
          "boolean": "bool"}
_CODES = {"float64": ("<f8", "d", 8), "uint32": ("<u4", "I", 4), "bool": ("u1", "?", 1)}
_NOT_FINITE = ("is not finite; NaN/Infinity are allowed only in the knob's raw value, "
               "diagnostics and event details")


@dataclass(frozen=True)
class _Slot:
    """One value of the message: a column, or the presence flag of the column before it."""

    name: str  # numpy field name: the column label, or the flag's path (``has_raw``)
    where: str  # the field as messages name it: ``f[1]``, ``tripod.pos[2]``, ``has_raw``
    ros_type: str  # float64, uint32, bool
    offset: int  # [bytes] from the start of the message (header included)
    column: Column | None  # None for a flag
    flag: str | None = None  # the name of this column's presence flag, if it has one


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _missing(field: Field) -> bool:
    """Whether the field may be missing (then a ``has_<name>`` flag follows it)."""
    return field.nullable or field.kind == "raw"


class CdrLayout:
    """The CDR layout, ros2msg schema, encoder and decoder of one fixed-layout topic.

    Parameters
    ----------
    topic : Topic
        A topic with :attr:`~ratings.recording.topics.Topic.fixed_layout`.

    Attributes
    ----------
    schema_name : str
        The ros2msg type name, e.g. ``cuelab/msg/VehicleMotion``.
    size : int
        Bytes of every message, the header included.
    dtype : numpy.dtype
        Structured dtype of one message: ``header`` (u4) and every slot (column labels
        such as ``f_x [m/s^2]``, flags such as ``has_raw``) at its offset.
    """

    def __init__(self, topic: Topic) -> None:
        if not topic.fixed_layout:
            raise MessageError(f"{topic.name}: not a topic of fixed layout; it stays JSON")
        self.topic = topic
        self.schema_name = f"{ROS2_PACKAGE}/msg/{topic.schema_name.split('.')[-1]}"
        self.slots: list[_Slot] = []
        end = len(HEADER)
        for column in topic.columns:
            where = column.path if column.index is None else f"{column.path}[{column.index}]"
            flag = None
            if _missing(column.field):
                flag = column.path.rpartition(".")[0] + "." * ("." in column.path)
                flag += f"has_{column.field.name}"
            end = self._add(_Slot(column.label, where, _TYPES[column.field.kind], end, column,
                                  flag), end)
            if flag is not None:
                end = self._add(_Slot(flag, flag, "bool", end, None), end)
        self.size = end
        self.dtype = np.dtype({
            "names": ["header", *(s.name for s in self.slots)],
            "formats": ["<u4", *(_CODES[s.ros_type][0] for s in self.slots)],
            "offsets": [0, *(s.offset for s in self.slots)],
            "itemsize": self.size,
        })
        self._float_runs = self._runs()
        codes, at = ["<4s"], len(HEADER)
        for slot in self.slots:
            codes.append("x" * (slot.offset - at) + _CODES[slot.ros_type][1])
            at = slot.offset + _CODES[slot.ros_type][2]
        self._struct = struct.Struct("".join(codes))
        self._header = int.from_bytes(HEADER, "little")

    def _runs(self) -> list[tuple[int, list[str]]]:
        """Return the runs of consecutive float64 slots that must be finite (offset, names)."""
        runs: list[tuple[int, list[str]]] = []
        for slot in self.slots:
            plain = (slot.ros_type == "float64" and slot.flag is None
                     and slot.column is not None and slot.column.field.kind != "raw")
            if not plain:
                continue
            if runs and runs[-1][0] + 8 * len(runs[-1][1]) == slot.offset:
                runs[-1][1].append(slot.name)
            else:
                runs.append((slot.offset, [slot.name]))
        return runs

    def _add(self, slot: _Slot, end: int) -> int:
        size = _CODES[slot.ros_type][2]
        body = end - len(HEADER)  # CDR aligns relative to the end of the header
        offset = end + (-body % size)
        self.slots.append(_Slot(slot.name, slot.where, slot.ros_type, offset, slot.column,
                                slot.flag))
        return offset + size

    # --- schema ------------------------------------------------------------------------

    @cached_property
    def schema_text(self) -> str:
        """The ros2msg definition of the message (with its nested types), as stored."""
        name = self.schema_name.rsplit("/", 1)[-1]
        header = [f"# {self.topic.description} (topic {self.topic.name}, cuelab recording "
                  "format 2: docs/recording.md)"]
        pending = [(name, header, self.topic.fields)]
        parts = []
        while pending:
            type_name, lines, fields = pending.pop(0)
            lines = list(lines)
            for field in fields:
                if field.kind == "object":
                    nested = type_name + _camel(field.name)
                    lines.append(f"{nested} {field.name}  # {field.description}")
                    pending.append((nested, [f"# {field.description}"], field.fields))
                    continue
                ros_type = _TYPES[field.kind]
                if field.kind == "vector":
                    ros_type += f"[{len(field.components)}]"
                lines.append(f"{ros_type} {field.name}  # {self._comment(field)}")
                if _missing(field):
                    lines.append(f"bool has_{field.name}  # false: {field.name} is missing "
                                 "(then NaN, never 0)")
            if parts:
                lines = [_SEPARATOR, f"MSG: {ROS2_PACKAGE}/{type_name}", *lines]
            parts.append("\n".join(lines))
        return "\n".join(parts) + "\n"

    def matches(self, schema_data: bytes) -> bool:
        """Whether a stored ros2msg definition has this layout (comments may differ)."""
        try:
            text = bytes(schema_data).decode()
        except UnicodeDecodeError:
            return False
        return definitions(text) == definitions(self.schema_text)

    @staticmethod
    def _comment(field: Field) -> str:
        text = field_description(field, cdr=True)
        bounds = [f">= {field.minimum:g}" if field.minimum is not None else "",
                  f"<= {field.maximum:g}" if field.maximum is not None else ""]
        if any(bounds):
            text += "; " + ", ".join(b for b in bounds if b)
        return text

    # --- encoding ----------------------------------------------------------------------

    def encode_message(self, message: Mapping[str, Any]) -> bytes:
        """Encode one message (the JSON object of the topic: nested dicts, lists of numbers).

        ``None`` in a nullable number or ``raw`` is written as missing (flag false, NaN);
        ``raw`` also takes the non-finite spellings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``.

        Raises
        ------
        MessageError
            A field is missing or unknown, or a value is not of its field's kind, not
            finite, or out of its bounds (names the field).
        """
        values: list[Any] = []
        self._flatten(self.topic.fields, message, "", values)
        return self._struct.pack(HEADER, *values)

    def _flatten(self, fields: tuple[Field, ...], obj: Any, prefix: str, out: list) -> None:
        if not isinstance(obj, Mapping):
            if not prefix:
                raise MessageError(f"{self.topic.name}: expected a message (an object), got "
                                   f"{obj!r}")
            raise self._error(prefix[:-1], f": expected an object, got {obj!r}")
        if len(obj) != len(fields) or any(f.name not in obj for f in fields):
            names = [f.name for f in fields]
            missing = [prefix + n for n in names if n not in obj]
            unknown = [prefix + str(k) for k in obj if k not in names]
            raise MessageError(f"{self.topic.name}: missing fields {missing}, unknown fields "
                               f"{unknown}")
        for field in fields:
            value, where = obj[field.name], prefix + field.name
            kind = field.kind
            if kind == "object":
                self._flatten(field.fields, value, where + ".", out)
            elif kind == "vector":
                self._vector(field, value, where, out)
            elif kind == "boolean":
                if not isinstance(value, bool | np.bool_):
                    raise self._error(where, f": expected true or false, got {value!r}")
                out.append(bool(value))
            elif kind == "raw":
                if value is None:
                    out += (math.nan, False)
                else:
                    spelled = NONFINITE_SPELLINGS.get(value) if isinstance(value, str) else None
                    out += (self._real(value, where) if spelled is None else spelled, True)
            elif value is None and field.nullable:
                out += (math.nan, False)
            else:
                number = self._real(value, where)
                self._check(field, number, where)
                out.append(int(number) if kind == "integer" else number)
                if field.nullable:
                    out.append(True)

    def _vector(self, field: Field, value: Any, where: str, out: list) -> None:
        items = value.tolist() if isinstance(value, np.ndarray) else value
        n = len(field.components)
        if not isinstance(items, list | tuple) or len(items) != n:
            raise self._error(where, f": expected {n} numbers, got {value!r}")
        if not all(type(x) is float for x in items):
            items = [self._real(x, f"{where}[{i}]") for i, x in enumerate(items)]
        if not all(map(math.isfinite, items)):
            i = next(i for i, x in enumerate(items) if not math.isfinite(x))
            raise self._error(f"{where}[{i}]", " " + _NOT_FINITE)
        out.extend(items)

    def _real(self, value: Any, where: str) -> float:
        if type(value) is float:
            return value
        if isinstance(value, int | float | np.integer | np.floating) and not isinstance(
                value, bool | np.bool_):
            return float(value)
        raise self._error(where, f": expected a number, got {value!r}")

    def _check(self, field: Field, number: float, where: str) -> None:
        if not math.isfinite(number):
            raise self._error(where, " " + _NOT_FINITE)
        integer = field.kind == "integer"
        shown = int(number) if integer and number.is_integer() else number
        if field.minimum is not None and number < field.minimum:
            raise self._error(where, f" = {shown!r} is below {field.minimum:g}")
        if field.maximum is not None and number > field.maximum:
            raise self._error(where, f" = {shown!r} is above {field.maximum:g}")
        if integer and not number.is_integer():
            raise self._error(where, f" = {shown!r} is not an integer")
        if integer and number > UINT32_MAX:
            raise self._error(where, f" = {shown!r} does not fit format 2's uint32")

    def _error(self, where: str, why: str) -> MessageError:
        return MessageError(f"{self.topic.name}: field {where}{why}")

    def encode_rows(self, values: np.ndarray) -> tuple[bytes, np.ndarray]:
        """Encode n checked samples (:meth:`ratings.recording.samples.SampleLayout.matrix`).

        The matrix has one float64 column per :attr:`Topic.columns` entry; NaN in a nullable
        number is a missing value; a block's ``raw`` is always present (NaN, ±Inf are device
        values).

        Returns
        -------
        payloads : bytes
            The n messages, concatenated.
        ends : numpy.ndarray
            Shape (n,), int64: end offset of message i in ``payloads``.

        Raises
        ------
        MessageError
            An integer does not fit uint32 (the rest is checked by ``SampleLayout.check``).
        """
        n = values.shape[0]
        rows = np.zeros(n, self.dtype)
        rows["header"] = self._header
        columns = (slot for slot in self.slots if slot.column is not None)
        for k, slot in enumerate(columns):
            column = values[:, k]
            if slot.ros_type == "uint32" and n and column.max() > UINT32_MAX:
                row = int(np.argmax(column > UINT32_MAX))
                raise self._error(slot.where, f" = {column[row]!r} (sample {row} of the block) "
                                  "does not fit format 2's uint32")
            rows[slot.name] = column
            if slot.flag is not None:  # a block's raw is always a device value
                rows[slot.flag] = slot.column.field.kind == "raw" or ~np.isnan(column)
        return rows.tobytes(), np.arange(1, n + 1, dtype=np.int64) * self.size

    # --- decoding ----------------------------------------------------------------------

    def decode(self, arena: np.ndarray, starts: np.ndarray, stops: np.ndarray) -> DecodedTopic:
        """Decode and check the messages at ``arena[starts[i]:stops[i]]`` (in file order).

        Parameters
        ----------
        arena : numpy.ndarray
            uint8, the decompressed chunks joined
            (:meth:`ratings.recording._scan.Payloads.located`).
        starts, stops : numpy.ndarray
            int64, where each message's data starts and ends in ``arena``.

        Returns
        -------
        DecodedTopic
            The columns of the messages that pass every check; index and reason of the others.
        """
        n = len(starts)
        reasons = np.full(n, -1, np.int64)  # first failed check of each message
        texts: list[Any] = []

        def refuse(bad: np.ndarray, text: Any) -> None:
            if not bad.any():
                return
            new = bad & (reasons < 0)
            if new.any():
                reasons[new] = len(texts)
                texts.append(text)

        sizes = stops - starts
        refuse(sizes != self.size, lambda i: f"message of {sizes[i]} bytes; format 2's "
               f"{self.schema_name} has {self.size}")
        fits = (sizes == self.size) & (starts >= 0) & (starts <= len(arena) - self.size)
        rows = (records_at(arena, np.where(fits, starts, 0), self.dtype) if fits.any()
                else np.zeros(n, self.dtype))
        refuse(rows["header"] != self._header, lambda i: "CDR encapsulation header "
               f"{int(rows['header'][i]).to_bytes(4, 'little').hex(' ')}; expected "
               f"{HEADER.hex(' ')} (CDR, little-endian)")
        finite = set()  # numbers checked as finite in blocks of consecutive float64 slots
        for offset, names in self._float_runs if n else ():
            block = np.ndarray((n, len(names)), "<f8", rows, offset, (self.size, 8))
            if np.isfinite(block).all():
                finite.update(names)
        columns: dict[str, Any] = {}
        nulls: dict[str, np.ndarray] = {}
        for slot in self.slots:
            if slot.column is None:
                continue
            values = rows[slot.name]
            field = slot.column.field
            present = None
            if slot.flag is not None:
                flag = rows[slot.flag]
                refuse(flag > 1, self._value_text(rows, slot.flag, slot.flag,
                                                  "is not a boolean (0 or 1)"))
                present = flag == 1
                refuse(~present & ~np.isnan(values), self._value_text(
                    rows, slot.name, slot.where, f"is given, but {slot.flag} is false"))
                nulls[slot.name] = ~present
            if slot.ros_type == "bool":
                refuse(values > 1, self._value_text(rows, slot.name, slot.where,
                                                    "is not a boolean (0 or 1)"))
                columns[slot.name] = values == 1
                continue
            checked = present if present is not None else True
            if field.kind != "raw":
                with np.errstate(invalid="ignore"):
                    if slot.name not in finite:
                        refuse(checked & ~np.isfinite(values), self._value_text(
                            rows, slot.name, slot.where, "is not finite"))
                    if field.minimum is not None:
                        refuse(checked & (values < field.minimum), self._value_text(
                            rows, slot.name, slot.where, f"is below {field.minimum:g}"))
                    if field.maximum is not None:
                        refuse(checked & (values > field.maximum), self._value_text(
                            rows, slot.name, slot.where, f"is above {field.maximum:g}"))
            columns[slot.name] = values.astype(np.int64) if field.kind == "integer" else values
        bad = np.flatnonzero(reasons >= 0)
        errors = [(int(i), texts[reasons[i]](i)) for i in bad.tolist()]
        if not errors:
            return DecodedTopic(columns, np.arange(n, dtype=np.int64), [], nulls)
        keep = reasons < 0
        return DecodedTopic({k: v[keep] for k, v in columns.items()},
                            np.flatnonzero(keep).astype(np.int64), errors,
                            {k: v[keep] for k, v in nulls.items()})

    @staticmethod
    def _value_text(rows: np.ndarray, name: str, where: str, why: str):
        return lambda i: f"field {where} = {rows[name][i].item()!r} {why}"


@cache
def cdr_layout(topic: Topic) -> CdrLayout:
    """Return the CDR layout of a fixed-layout topic (built once)."""
    return CdrLayout(topic)


def definitions(schema_text: str) -> list[list[str]]:
    """Return the types and fields of a ros2msg text, comments and blank lines left out.

    One list per message definition (the main one, then each ``MSG:`` part), of its lines
    with whitespace normalised: ``["float64 t", "float64[3] f", ...]``.
    """
    parts: list[list[str]] = [[]]
    for line in schema_text.splitlines():
        text = " ".join(line.split("#", 1)[0].split())
        if set(text) == {"="} and len(text) >= 3:
            parts.append([])
        elif text:
            parts[-1].append(text)
    return parts
