"""Sampled topics a block at a time: arrays in, validated JSON messages out.

The 100 Hz topics without free-form fields (``/vehicle/motion``, ``/sim/command``,
``/sim/cues``, ``/sim/actuators``, ``/rating/continuous``) can be written n samples at a time
(:meth:`ratings.recording.recorder.Recorder.write_block`). Their :class:`SampleLayout`, generated
from the topic's :class:`~ratings.recording.topics.Field` declarations like the schema, flattens
the leaf fields into the columns of a float64 matrix (n, m), in field order: ``t``, then e.g. ``f``
(3 columns), ``omega``, …; integers and booleans as their float value; a nullable number's
``null`` as NaN; the knob's ``raw`` as its float (non-finite values spelled ``"NaN"``, …,
as in the per-message path — ``None`` cannot be given in a block).

:meth:`SampleLayout.check` applies the schema to the matrix (finite numbers, bounds,
integral integers) and names the first bad sample and field; :meth:`SampleLayout.encode`
formats every number of the block in one ``msgspec`` call — the same shortest round-trip
text as :func:`ratings.recording.topics.encode_message` gives one message, byte for byte
(``tests/ratings/recording/test_samples.py``) — and puts them into the messages with one ``bytes
%``.

:class:`EncodedSamples` holds the messages of a whole drive encoded once (the precomputed
motion of an open-loop condition); :meth:`EncodedSamples.take` hands out a block of them
only when the values given are bit for bit the ones encoded, so a cached message is written
only for exactly the data it encodes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import msgspec
import numpy as np
from numpy.typing import ArrayLike

from ratings.exceptions import MessageError
from ratings.recording.topics import ACTUATORS, COMMAND, CONTINUOUS, CUES, VEHICLE, Field, Topic

__all__ = ["SAMPLED_TOPICS", "EncodedSamples", "SampleLayout", "sample_layout"]

SAMPLED_TOPICS = (VEHICLE, COMMAND, CUES, ACTUATORS, CONTINUOUS)
"""The topics that can be written a block at a time."""

_ENCODER = msgspec.json.Encoder()
_PIECE = 2048  # messages formatted per bytes-% call (bounds the temporary format string)
_SPELLED = {np.inf: "Infinity", -np.inf: "-Infinity"}


@dataclass(frozen=True)
class _Leaf:
    path: str
    field: Field
    start: int
    width: int  # 0: a scalar leaf (array shape (n,)); else the vector length (n, width)

    @property
    def stop(self) -> int:
        return self.start + max(self.width, 1)


class SampleLayout:
    """The columns of one sampled topic and its message template (see the module docstring).

    Parameters
    ----------
    topic : Topic
        One of :data:`SAMPLED_TOPICS`.
    """

    def __init__(self, topic: Topic) -> None:
        self.topic = topic
        self.leaves: list[_Leaf] = []
        template = self._template(topic.fields, "")
        self.template = template.encode()
        self.width = sum(max(leaf.width, 1) for leaf in self.leaves)
        self._fixed = len(self.template) - 2 * self.width
        kinds = {leaf.field.kind for leaf in self.leaves}
        self._floats_only = kinds <= {"number", "vector"} and not any(
            leaf.field.nullable for leaf in self.leaves)

    def _template(self, fields: tuple[Field, ...], prefix: str) -> str:
        parts = []
        for leaf in fields:
            if leaf.kind == "object":
                inner = self._template(leaf.fields, f"{prefix}{leaf.name}.")
                parts.append(f'"{leaf.name}":{inner}')
                continue
            if leaf.kind not in ("number", "integer", "boolean", "vector", "raw"):
                raise MessageError(f"{self.topic.name}: field {prefix}{leaf.name} ({leaf.kind}) "
                                   "cannot be written a block at a time")
            width = len(leaf.components) if leaf.kind == "vector" else 0
            self.leaves.append(_Leaf(prefix + leaf.name, leaf, sum(
                max(x.width, 1) for x in self.leaves), width))
            value = "[" + ",".join(["%s"] * width) + "]" if width else "%s"
            parts.append(f'"{leaf.name}":{value}')
        return "{" + ",".join(parts) + "}"

    @property
    def paths(self) -> tuple[str, ...]:
        """The keys :meth:`matrix` expects (``t``, ``f``, ``tripod.pos``, ``in_limits`` …)."""
        return tuple(leaf.path for leaf in self.leaves)

    def matrix(self, columns: Mapping[str, ArrayLike]) -> np.ndarray:
        """Stack the columns of n samples into the (n, m) float64 matrix.

        Raises
        ------
        MessageError
            A field is missing or unknown, or an array has the wrong shape.
        """
        unknown = set(columns) - set(self.paths)
        missing = [p for p in self.paths if p not in columns]
        if unknown or missing:
            raise MessageError(f"{self.topic.name}: block columns: expected {list(self.paths)}, "
                               f"missing {missing}, unknown {sorted(unknown)}")
        t = np.asarray(columns["t"])
        if t.ndim != 1:
            raise MessageError(f"{self.topic.name}: block field t: expected shape (n,), got "
                               f"{t.shape}")
        n = t.shape[0]
        out = np.empty((n, self.width))
        for leaf in self.leaves:
            value = np.asarray(columns[leaf.path])
            shape = (n, leaf.width) if leaf.width else (n,)
            if value.shape != shape:
                raise MessageError(f"{self.topic.name}: block field {leaf.path}: expected shape "
                                   f"{shape}, got {value.shape}")
            out[:, leaf.start:leaf.stop] = value.reshape(n, -1)
        return out

    def check(self, values: np.ndarray) -> None:
        """Apply the topic's schema to a block (the check the per-message path makes).

        Raises
        ------
        MessageError
            Names the first sample and field that is not finite, out of bounds or not an
            integer where one is required.
        """
        for leaf in self.leaves:
            block = values[:, leaf.start:leaf.stop]
            kind, f = leaf.field.kind, leaf.field
            if kind == "boolean":
                self._refuse(values, leaf, (block != 0) & (block != 1), "is not a boolean")
            if kind in ("raw", "boolean"):
                continue
            allowed = np.isnan(block) if f.nullable else np.zeros(block.shape, bool)
            self._refuse(values, leaf, ~np.isfinite(block) & ~allowed,
                         "is not finite; NaN/Infinity are allowed only in the knob's raw "
                         "value, diagnostics and event details")
            with np.errstate(invalid="ignore"):
                if f.minimum is not None:
                    self._refuse(values, leaf, block < f.minimum, f"is below {f.minimum:g}")
                if f.maximum is not None:
                    self._refuse(values, leaf, block > f.maximum, f"is above {f.maximum:g}")
                if kind == "integer":
                    self._refuse(values, leaf, (block != np.round(block)) & ~allowed,
                                 "is not an integer")

    def _refuse(self, values: np.ndarray, leaf: _Leaf, bad: np.ndarray, why: str) -> None:
        if not bad.any():
            return
        row, column = np.argwhere(bad)[0]
        where = f"{leaf.path}[{column}]" if leaf.width else leaf.path
        raise MessageError(f"{self.topic.name}: sample {row} of the block (t = "
                           f"{float(values[row, 0])!r} s): field {where} = "
                           f"{float(values[row, leaf.start + column])!r} {why}")

    def encode(self, values: np.ndarray) -> tuple[bytes, np.ndarray]:
        """Encode a checked block; return the joined messages and each one's end offset.

        Returns
        -------
        payloads : bytes
            The n JSON messages, concatenated.
        ends : numpy.ndarray
            Shape (n,), int64: end offset of message i in ``payloads``.
        """
        blobs, ends, offset = [], [], 0
        for start in range(0, values.shape[0], _PIECE):
            blob, piece_ends = self._encode_piece(values[start:start + _PIECE])
            blobs.append(blob)
            ends.append(piece_ends + offset)
            offset += len(blob)
        if not blobs:
            return b"", np.zeros(0, np.int64)
        return b"".join(blobs), np.concatenate(ends)

    def _encode_piece(self, values: np.ndarray) -> tuple[bytes, np.ndarray]:
        n = values.shape[0]
        if self._floats_only:
            scalars = values.ravel().tolist()
        else:
            objects = np.empty(values.shape, object)
            for leaf in self.leaves:
                block = values[:, leaf.start:leaf.stop]
                kind = leaf.field.kind
                if kind == "integer":
                    block = block.astype(np.int64)
                elif kind == "boolean":
                    block = block.astype(bool)
                objects[:, leaf.start:leaf.stop] = block
                if kind == "raw":  # non-finite device values are spelled, as encode_message
                    column = objects[:, leaf.start]
                    column[np.isnan(block[:, 0])] = "NaN"
                    for value, text in _SPELLED.items():
                        column[block[:, 0] == value] = text
            scalars = objects.ravel().tolist()
        numbers = _ENCODER.encode(scalars)[1:-1].split(b",")
        payloads = (self.template * n) % tuple(numbers)
        lengths = np.fromiter(map(len, numbers), np.int64, len(numbers))
        return payloads, np.cumsum(lengths.reshape(n, -1).sum(axis=1) + self._fixed)


@cache
def sample_layout(topic: Topic) -> SampleLayout:
    """Return the layout of a sampled topic (:data:`SAMPLED_TOPICS`)."""
    if topic not in SAMPLED_TOPICS:
        names = ", ".join(t.name for t in SAMPLED_TOPICS)
        raise MessageError(f"{topic.name}: not written in blocks; expected one of {names}")
    return SampleLayout(topic)


class EncodedSamples:
    """The messages of one sampled topic for a whole drive, encoded once (a cache).

    Parameters
    ----------
    topic : Topic
        One of :data:`SAMPLED_TOPICS`.
    columns : Mapping
        The drive's columns (:meth:`SampleLayout.matrix`), N samples; checked here.

    Raises
    ------
    MessageError
        The columns do not fit the layout or the schema.
    """

    def __init__(self, topic: Topic, columns: Mapping[str, ArrayLike]) -> None:
        layout = sample_layout(topic)
        self.topic = topic
        self.values = layout.matrix(columns)
        layout.check(self.values)
        self.payloads, ends = layout.encode(self.values)
        self._view = memoryview(self.payloads)
        self._ends = np.concatenate(([0], ends))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.values.shape[0])

    def take(self, start: int, values: np.ndarray) -> tuple[memoryview, np.ndarray] | None:
        """Return the messages of samples ``start`` … if they encode exactly ``values``.

        Parameters
        ----------
        start : int
            Index of the block's first sample in the drive.
        values : numpy.ndarray
            The block as a :meth:`SampleLayout.matrix` (n, m).

        Returns
        -------
        (memoryview, numpy.ndarray) or None
            The joined messages and each one's end offset (as :meth:`SampleLayout.encode`),
            or None when the block is not bit for bit the cached samples.
        """
        stop = start + values.shape[0]
        if start < 0 or stop > self.n or values.shape[1] != self.values.shape[1]:
            return None
        if np.ascontiguousarray(values).tobytes() != self.values[start:stop].tobytes():
            return None
        first = self._ends[start]
        return self._view[first:self._ends[stop]], self._ends[start + 1:stop + 1] - first
