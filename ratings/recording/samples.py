"""Sampled topics a block at a time: arrays in, validated CDR messages out.

The 100 Hz topics of fixed layout (``/vehicle/motion``, ``/sim/command``, ``/sim/cues``,
``/sim/actuators``, ``/rating/continuous``) can be written n samples at a time
(:meth:`ratings.recording.recorder.Recorder.write_block`). Their :class:`SampleLayout`, generated
from the topic's :class:`~ratings.recording.topics.Field` declarations like the schema, flattens
the leaf fields into the columns of a float64 matrix (n, m), in field order: ``t``, then e.g. ``f``
(3 columns), ``omega``, …; integers and booleans as their float value; a nullable number's
missing value as NaN; the knob's ``raw`` as its float (NaN and ±Inf are device values: a
missing ``raw``, ``None``, cannot be given in a block).

:meth:`SampleLayout.check` applies the schema to the matrix (finite numbers, bounds,
integral integers) and names the first bad sample and field; :meth:`SampleLayout.encode`
writes the block as format 2's CDR messages (:meth:`ratings.recording.cdr.CdrLayout.encode_rows`)
— the same bytes as :meth:`~ratings.recording.cdr.CdrLayout.encode_message` gives each message
(``tests/ratings/recording/test_samples.py``).

:class:`EncodedSamples` holds the messages of a whole drive encoded once (the precomputed
motion of an open-loop condition); :meth:`EncodedSamples.take` hands out a block of them
only when the values given are bit for bit the ones encoded, so a cached message is written
only for exactly the data it encodes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import ArrayLike

from ratings.exceptions import MessageError
from ratings.recording.cdr import cdr_layout
from ratings.recording.topics import TOPICS, Field, Topic

__all__ = ["SAMPLED_TOPICS", "EncodedSamples", "SampleLayout", "sample_layout"]

SAMPLED_TOPICS = tuple(topic for topic in TOPICS.values() if topic.fixed_layout)
"""The topics that can be written a block at a time (those of fixed layout)."""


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
    """The columns of one sampled topic as a float64 matrix (see the module docstring).

    Parameters
    ----------
    topic : Topic
        One of :data:`SAMPLED_TOPICS`.
    """

    def __init__(self, topic: Topic) -> None:
        self.topic = topic
        self.leaves: list[_Leaf] = []
        self._add_leaves(topic.fields, "")
        self.width = sum(max(leaf.width, 1) for leaf in self.leaves)

    def _add_leaves(self, fields: tuple[Field, ...], prefix: str) -> None:
        for leaf in fields:
            if leaf.kind == "object":
                self._add_leaves(leaf.fields, f"{prefix}{leaf.name}.")
                continue
            width = len(leaf.components) if leaf.kind == "vector" else 0
            start = sum(max(x.width, 1) for x in self.leaves)
            self.leaves.append(_Leaf(prefix + leaf.name, leaf, start, width))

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
        """Encode a checked block as CDR messages (:meth:`CdrLayout.encode_rows`).

        Returns the n messages joined, and each one's end offset in them (int64).
        """
        return cdr_layout(self.topic).encode_rows(values)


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
