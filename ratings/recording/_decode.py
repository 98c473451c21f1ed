"""Decode all JSON messages of a topic into typed columns, with a check equivalent to its schema.

JSON messages are every message of format 1 and, in format 2, those of the topics without a
fixed layout (events, ratings entered by hand, diagnostics); the CDR messages of format 2 are
decoded by :mod:`ratings.recording.cdr`, into the same :class:`DecodedTopic`. The JSON Schema
of a topic (:func:`ratings.recording.topics.json_schema`) and the msgspec types
here are both generated from the same :class:`ratings.recording.topics.Field` declarations. Every
message is decoded by ``msgspec`` straight into a struct, which checks keys (required, no unknown
ones), types (a JSON ``true`` is not a number), vector lengths, bounds and string patterns;
numpy then checks integrality of integer fields. A bad message is named by its index with
msgspec's reason (field path included). Deviations from a JSON-Schema validator, all
stricter: numbers must be finite doubles (``1e999`` is rejected).

Speed (``benchmarks/reader_bench.py``): messages are decoded in batches of :data:`BATCH`
and each batch is turned into columns at once, so only one batch's Python objects are alive
at a time (their memory is reused instead of growing to a whole topic's millions of floats).
The required numbers and vectors of a batch go into two float blocks with one
``numpy.fromiter`` each (``attrgetter`` of all their paths per message), not one list per
column. Decoding every message with its own call costs no more than one call on the joined
JSON array, which needed a copy of all messages.

Columns are :attr:`ratings.recording.topics.Topic.columns`: float64 arrays for numbers (NaN for
null), int64 (pandas ``Int64`` where nullable) for integers, bool arrays, and lists for strings and
mappings. ``raw`` values spelled ``"NaN"``/``"Infinity"``/``"-Infinity"`` become the floats.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from itertools import chain
from keyword import iskeyword
from operator import attrgetter, itemgetter
from typing import Annotated, Any, Literal, Union

import msgspec
import numpy as np
import pandas as pd

from mca_runtime.process_tuning import paused_gc
from ratings.recording._scan import Payloads
from ratings.recording.topics import NONFINITE_SPELLINGS, Column, Field, Topic

__all__ = ["BATCH", "DecodedTopic", "check_message", "decode_topic"]

_Scalar = Union[float, str, bool, None]  # noqa: UP007  (msgspec needs a typing.Union here)

BATCH = 2048
"""Messages decoded and turned into columns at a time."""


@dataclass
class DecodedTopic:
    """The decoded messages of one topic.

    Attributes
    ----------
    columns : dict
        Column label → values of the kept messages (see the module docstring).
    rows : numpy.ndarray
        Indices (into the input sequence) of the messages kept, increasing.
    errors : list of (int, str)
        Index and reason of every message that does not match the schema (not kept).
    nulls : dict
        Column label → boolean mask of JSON ``null`` values, for nullable and ``raw`` fields.
    """

    columns: dict[str, Any]
    rows: np.ndarray
    errors: list[tuple[int, str]] = field(default_factory=list)
    nulls: dict[str, np.ndarray] = field(default_factory=dict)


def _number_type(leaf: Field) -> Any:
    meta = {}
    if leaf.minimum is not None:
        meta["ge"] = leaf.minimum
    if leaf.maximum is not None:
        meta["le"] = leaf.maximum
    base = Annotated[float, msgspec.Meta(**meta)] if meta else float
    return base | None if leaf.nullable else base


def _field_type(leaf: Field, owner: str) -> Any:
    if leaf.kind in ("number", "integer"):  # integers: float here, integrality checked later
        return _number_type(leaf)
    if leaf.kind == "boolean":
        return bool
    if leaf.kind == "string":
        return Annotated[str, msgspec.Meta(min_length=1, pattern=leaf.pattern)]
    if leaf.kind == "vector":
        return tuple[(float,) * len(leaf.components)]
    if leaf.kind == "object":
        return _struct(f"{owner}.{leaf.name}", leaf.fields)
    if leaf.kind == "raw":
        return Union[float, None, Literal[tuple(NONFINITE_SPELLINGS)]]  # noqa: UP007
    if leaf.kind == "mapping":
        return dict[str, Any]
    return _Scalar


def _struct(name: str, fields: tuple[Field, ...]) -> type[msgspec.Struct]:
    return msgspec.defstruct(
        name.replace("/", "_").strip("_") or "Message",
        [(f.name, _field_type(f, name)) for f in fields],
        forbid_unknown_fields=True,
        gc=False,
    )


class _Codec:
    """How one topic is decoded: the msgspec decoder and the layout of its float blocks.

    Attributes
    ----------
    decode : callable
        Decodes one message (bytes-like) into a struct (a dict for topics with extra fields).
    scalars : tuple of Column
        Required (non-nullable) number and integer leaves, in block order.
    vectors : tuple of str
        Paths of the vector fields, in block order.
    vector_width : int
        Components of all vectors together.
    """

    def __init__(self, topic: Topic) -> None:
        if topic.extra_fields:
            message_type: Any = dict[str, _Scalar]
        else:
            message_type = _struct(topic.schema_name, topic.fields)
        self.decode = msgspec.json.Decoder(message_type).decode
        self.scalars = tuple(
            c
            for c in topic.columns
            if c.field.kind in ("number", "integer") and not c.field.nullable
        )
        self.vectors = tuple(dict.fromkeys(c.path for c in topic.columns if c.index is not None))
        self.vector_width = sum(1 for c in topic.columns if c.index is not None)
        self._scalars = attrgetter(*(c.path for c in self.scalars)) if self.scalars else None
        self._vectors = attrgetter(*self.vectors) if self.vectors else None

    def scalar_block(self, decoded: list) -> np.ndarray:
        """(N, len(scalars)) floats of the required numbers of decoded structs."""
        values = map(self._scalars, decoded) if self._scalars else iter(())
        if len(self.scalars) > 1:
            values = chain.from_iterable(values)  # attrgetter of several paths gives tuples
        width = len(self.scalars)
        return np.fromiter(values, float, len(decoded) * width).reshape(len(decoded), width)

    def vector_block(self, decoded: list) -> np.ndarray:
        """(N, vector_width) floats of all vector components of decoded structs."""
        values = chain.from_iterable(map(self._vectors, decoded)) if self._vectors else iter(())
        if len(self.vectors) > 1:
            values = chain.from_iterable(values)
        width = self.vector_width
        return np.fromiter(values, float, len(decoded) * width).reshape(len(decoded), width)


_CODECS: dict[str, _Codec] = {}


def _codec(topic: Topic) -> _Codec:
    if topic.name not in _CODECS:
        _CODECS[topic.name] = _Codec(topic)
    return _CODECS[topic.name]


def _decode_all(topic: Topic, datas: Sequence) -> tuple[list, np.ndarray, list]:
    """Decode every message; return the decoded ones, their indices and the errors."""
    decode = _codec(topic).decode
    try:
        return list(map(decode, datas)), np.arange(len(datas)), []
    except (msgspec.ValidationError, msgspec.DecodeError):
        pass
    decoded, rows, errors = [], [], []
    for i, data in enumerate(datas):
        try:
            decoded.append(decode(data))
            rows.append(i)
        except (msgspec.ValidationError, msgspec.DecodeError) as error:
            errors.append((i, str(error)))
    return decoded, np.array(rows, dtype=np.int64), errors


def _spelled_floats(values: list) -> tuple[np.ndarray, np.ndarray]:
    """Float array of numbers/None/non-finite spellings, and the mask of JSON nulls."""
    nulls = np.fromiter((v is None for v in values), bool, len(values))
    if str in set(map(type, values)):
        values = [NONFINITE_SPELLINGS[v] if isinstance(v, str) else v for v in values]
    return np.array(values, dtype=float), nulls


def _struct_columns(topic: Topic, decoded: list) -> tuple[dict[str, Any], dict]:
    """Columns of decoded structs (integer fields still as floats), and the null masks."""
    codec = _codec(topic)
    columns: dict[str, Any] = {}
    nulls: dict[str, np.ndarray] = {}
    scalars = codec.scalar_block(decoded)
    for k, column in enumerate(codec.scalars):
        columns[column.label] = scalars[:, k]
    vectors = codec.vector_block(decoded)
    for k, column in enumerate(c for c in topic.columns if c.index is not None):
        columns[column.label] = vectors[:, k]
    for column in topic.columns:
        leaf = column.field
        if column.label in columns:
            continue
        values = list(map(attrgetter(column.path), decoded))
        if leaf.kind == "raw":
            columns[column.label], nulls[column.label] = _spelled_floats(values)
        elif leaf.kind in ("number", "integer"):  # nullable: None becomes NaN
            columns[column.label] = np.array(values, dtype=float)
            nulls[column.label] = np.isnan(columns[column.label])
        elif leaf.kind == "boolean":
            columns[column.label] = np.array(values, dtype=bool)
        else:
            columns[column.label] = values
    return {c.label: columns[c.label] for c in topic.columns}, nulls


def _batched_columns(topic: Topic, datas: Sequence):
    """Decode in batches of :data:`BATCH`; return columns, nulls, kept rows and errors."""
    parts: list[tuple[dict, dict]] = []
    rows: list[np.ndarray] = [np.zeros(0, np.int64)]
    errors: list[tuple[int, str]] = []
    for start in range(0, len(datas), BATCH):
        decoded, kept, failed = _decode_all(topic, datas[start : start + BATCH])
        parts.append(_struct_columns(topic, decoded))
        del decoded  # free the batch's objects now, while their memory is in the caches
        rows.append(start + kept)
        errors.extend((start + i, reason) for i, reason in failed)
    if not parts:
        parts.append(_struct_columns(topic, []))
    columns = {label: _concatenate([p[0][label] for p in parts]) for label in parts[0][0]}
    nulls = {label: np.concatenate([p[1][label] for p in parts]) for label in parts[0][1]}
    bad: list[tuple[int, str]] = []
    for column in _integer_columns(topic):
        columns[column.label], reasons = _integers(column, columns[column.label], nulls)
        bad.extend(reasons)
    return columns, nulls, np.concatenate(rows), errors, bad


def _concatenate(parts: list) -> Any:
    if isinstance(parts[0], list):
        return list(chain.from_iterable(parts))
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


def _integers(column: Column, array: np.ndarray, nulls: dict[str, np.ndarray]):
    """Check integrality; return int64 (nullable ``Int64`` if nullable) and bad positions."""
    null = nulls.get(column.label)
    safe = np.where(null, 0.0, array) if null is not None else array
    reasons = [
        (int(k), f"Expected `int`, got `float` {float(array[k])!r} - at `$.{column.path}`")
        for k in np.flatnonzero(safe != np.floor(safe))
    ]
    integers = safe.astype(np.int64)
    if null is not None:
        return pd.arrays.IntegerArray(integers, null.copy()), reasons
    return integers, reasons


def _mapping_columns(topic: Topic, decoded: list, keys: list[str], values_of: Any,
                     absent: object) -> tuple[dict[str, Any], list]:
    """Columns of a topic with extra fields, from each key's values; also the bad messages.

    ``values_of(key)`` gives the key's value in every message (``absent`` where missing).
    """
    declared = {c.path: c for c in topic.columns}
    required = [c.path for c in topic.columns if c.field.required]
    bad: list[tuple[int, str]] = []
    columns: dict[str, Any] = {}
    for key in required + [k for k in keys if k not in required]:
        column = declared.get(key)
        values = values_of(key) if key in keys else [absent] * len(decoded)
        if key in required:
            bad.extend(_required_number_errors(column, values, absent))
        columns[column.label if column is not None else key] = _scalar_column(values, absent)
    return columns, bad


def _extra_field_columns(topic: Topic, datas: Sequence) -> tuple[dict, np.ndarray, list, list]:
    """Decode a topic with extra fields; return columns, kept rows, errors, bad messages.

    Where every message has the first one's keys (an MCA writes the same diagnostics every
    step), messages are decoded into structs of that layout (twice as fast as dicts);
    otherwise, or if one fails, into dicts.
    """
    absent = object()
    layout = _first_layout(datas)
    if layout is not None:
        decode = msgspec.json.Decoder(_layout_struct(layout)).decode
        try:
            decoded = list(map(decode, datas))
        except (msgspec.ValidationError, msgspec.DecodeError):
            pass
        else:
            columns, bad = _mapping_columns(topic, decoded, list(layout),
                                            lambda key: list(map(attrgetter(key), decoded)),
                                            absent)
            return columns, np.arange(len(datas)), [], bad
    decoded, rows, errors = _decode_all(topic, datas)
    layouts = set(map(tuple, decoded))
    if len(layouts) == 1:  # every valid message has the same keys: itemgetter
        keys = list(next(iter(layouts)))
        values_of = lambda key: list(map(itemgetter(key), decoded))  # noqa: E731
    else:
        keys = list(dict.fromkeys(chain.from_iterable(decoded)))
        values_of = lambda key: [m.get(key, absent) for m in decoded]  # noqa: E731
    columns, bad = _mapping_columns(topic, decoded, keys, values_of, absent)
    return columns, rows, errors, bad


def _first_layout(datas: Sequence) -> tuple[str, ...] | None:
    """Return the keys of the first message if they can name struct fields, else None."""
    try:
        first = msgspec.json.decode(datas[0]) if len(datas) else None
    except msgspec.DecodeError:
        return None
    if not isinstance(first, dict) or not all(
            k.isidentifier() and not iskeyword(k) and not k.startswith("_") for k in first):
        return None
    return tuple(first)


@cache
def _layout_struct(keys: tuple[str, ...]) -> type[msgspec.Struct]:
    return msgspec.defstruct("Layout", [(k, _Scalar) for k in keys], forbid_unknown_fields=True,
                             gc=False)


def _scalar_column(values: list, absent: object) -> Any:
    """float64 if every present value is a number (or a non-finite spelling), else a list."""
    types = set(map(type, values))
    if types <= {float}:
        return np.array(values, dtype=float)
    present = [v for v in values if v is not absent and v is not None]
    if all(type(v) is float or v in NONFINITE_SPELLINGS for v in present):
        return np.array(
            [np.nan if v is absent or v is None else NONFINITE_SPELLINGS.get(v, v) for v in values],
            dtype=float,
        )
    return [None if v is absent else v for v in values]


def _required_number_errors(column: Column, values: list, absent: object) -> list:
    """(position, reason) of values that are not a required number within its bounds."""
    low = column.field.minimum
    if set(map(type, values)) <= {float}:
        if low is None:
            return []
        array = np.array(values, dtype=float)
        return [
            (int(k), _number_error(column, values[k], absent)) for k in np.flatnonzero(array < low)
        ]
    return [
        (k, reason)
        for k, value in enumerate(values)
        if (reason := _number_error(column, value, absent)) is not None
    ]


def _number_error(column: Column, value: Any, absent: object) -> str | None:
    if value is absent:
        return f"Object missing required field `{column.path}`"
    if type(value) is not float:
        return f"Expected `float`, got `{type(value).__name__}` - at `$.{column.path}`"
    if column.field.minimum is not None and value < column.field.minimum:
        return f"Expected `float` >= {column.field.minimum} - at `$.{column.path}`"
    return None


def decode_topic(topic: Topic, datas: Sequence[bytes]) -> DecodedTopic:
    """Decode and check all messages of one topic (JSON bytes, in file order).

    Parameters
    ----------
    topic : Topic
        The topic the messages belong to.
    datas : sequence of bytes
        The encoded messages (a list, or :class:`ratings.recording._scan.Payloads`: sliced a
        batch at a time).

    Returns
    -------
    DecodedTopic
        Columns of the messages that match the schema; indices and reasons of the others.
    """
    with paused_gc():  # the decoded objects are freed before the collector runs again
        if topic.extra_fields:
            views = datas.views() if isinstance(datas, Payloads) else datas
            columns, rows, errors, bad = _extra_field_columns(topic, views)
            nulls: dict[str, np.ndarray] = {}
        else:
            columns, nulls, rows, errors, bad = _batched_columns(topic, datas)
    rows_array = np.asarray(rows, dtype=np.int64)
    if bad:
        drop = np.zeros(len(rows_array), bool)
        drop[[position for position, _ in bad]] = True
        errors = sorted(errors + [(int(rows_array[p]), reason) for p, reason in bad])
        rows_array = rows_array[~drop]
        columns = {k: _take(v, ~drop) for k, v in columns.items()}
        nulls = {k: v[~drop] for k, v in nulls.items()}
    return DecodedTopic(columns, rows_array, errors, nulls)


def _take(values: Any, keep: np.ndarray) -> Any:
    if isinstance(values, list):
        return [v for v, k in zip(values, keep, strict=True) if k]
    return values[keep]


def check_message(topic: Topic, data: bytes) -> str | None:
    """Check one encoded message against its topic; return the reason it fails, or None.

    The same check as :func:`decode_topic` (the recorder calls it on every write), without
    building columns.
    """
    try:
        decoded = _codec(topic).decode(data)
    except (msgspec.ValidationError, msgspec.DecodeError) as error:
        return str(error)
    if topic.extra_fields:
        absent = object()
        for column in topic.columns:
            if column.field.required:
                reason = _number_error(column, decoded.get(column.path, absent), absent)
                if reason is not None:
                    return reason
        return None
    for column in _integer_columns(topic):
        value = attrgetter(column.path)(decoded)
        if value is not None and not value.is_integer():
            return f"Expected `int`, got `float` {value!r} - at `$.{column.path}`"
    return None


def _integer_columns(topic: Topic) -> list[Column]:
    return [c for c in topic.columns if c.field.kind == "integer"]
