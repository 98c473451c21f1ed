"""A read trial recording: its DataFrames per topic, metadata, problems and what was lost.

Produced by :func:`ratings.recording.reader.read_recording` (the DataFrame convention is described
there); the types are re-exported by :mod:`ratings.recording.reader`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ratings.recording._checks import Problem
from ratings.recording.metadata import Attachment, TrialMetadata
from ratings.recording.topics import POSTHOC, SECTION, TOPICS

__all__ = ["Loss", "Recording", "RecoveredRecordingWarning", "TopicStats"]


class RecoveredRecordingWarning(UserWarning):
    """A recording was damaged or unfinished; what could be read was recovered."""


@dataclass(frozen=True)
class Loss:
    """How much of an unfinished or truncated recording could not be recovered.

    Attributes
    ----------
    stopped_at : float or None
        Time of the last recovered message [s].
    unreadable_bytes : int
        Bytes at the end (or in damaged chunks) that could not be used.
    unreadable_seconds : float or None
        Simulation time spanned by unreadable chunks [s], when their headers say.
    """

    stopped_at: float | None
    unreadable_bytes: int
    unreadable_seconds: float | None

    def describe(self) -> str:
        """Say how much was lost, e.g. ``trial stopped at t = 183.2 s; last 0.4 s ...``."""
        where = (
            f"trial stopped at t = {self.stopped_at:.2f} s"
            if self.stopped_at is not None
            else "no message recovered"
        )
        if self.unreadable_seconds is not None:
            return (
                f"{where}; {self.unreadable_seconds:.2f} s of chunk data unreadable "
                f"({_kilobytes(self.unreadable_bytes)})"
            )
        if self.unreadable_bytes:
            return f"{where}; {_kilobytes(self.unreadable_bytes)} unreadable"
        return (
            f"{where}; the file was not finished, data still in memory at that point "
            "(at most one chunk, 1 s) was never written"
        )


def _kilobytes(n: int) -> str:
    return f"{n / 1000:.1f} kB" if n >= 100 else f"{n} bytes"


@dataclass(frozen=True)
class TopicStats:
    """Counts of one topic.

    Attributes
    ----------
    messages : int
        Messages read (valid ones are in the DataFrame).
    invalid : int
        Messages that do not match the schema (not in the DataFrame).
    gaps : int
        Gaps in a 100 Hz topic (for the knob: jumps of ``seq``).
    missing : int
        Samples missing in those gaps.
    """

    messages: int = 0
    invalid: int = 0
    gaps: int = 0
    missing: int = 0


@dataclass(frozen=True)
class Recording:
    """A read recording.

    Attributes
    ----------
    path : Path
        The file.
    topics : Mapping of str to DataFrame
        One DataFrame per topic read (all of the format unless ``topics`` was given; empty if
        it has no message); see :mod:`ratings.recording.reader` for the columns.
    metadata : TrialMetadata or None
        The ``trial`` metadata record (None if missing or malformed: see problems).
    attachments : tuple of Attachment
        Files stored in the recording.
    problems : tuple of Problem
        Everything found wrong; empty for a clean file.
    finished : bool
        The file was closed properly (summary and footer present).
    loss : Loss or None
        What was lost, for unfinished or damaged files.
    channel_metadata : Mapping of str to Mapping
        MCAP channel metadata per topic (``rate_hz``, knob calibration).
    other_topics : Mapping of str to int
        Messages on topics that are not part of the format, per topic (not decoded).
    stats : Mapping of str to TopicStats
        Message, invalid-message and gap counts per topic.
    chunks : int
        Chunks in the file (each holds at most 1 s of data).
    format_version : str or None
        ``format_version`` of the ``trial`` record (``"1"``, ``"2"``), None without one.
    """

    path: Path
    topics: Mapping[str, pd.DataFrame]
    metadata: TrialMetadata | None
    attachments: tuple[Attachment, ...]
    problems: tuple[Problem, ...]
    finished: bool
    loss: Loss | None
    channel_metadata: Mapping[str, Mapping[str, str]]
    other_topics: Mapping[str, int]
    stats: Mapping[str, TopicStats]
    chunks: int
    format_version: str | None = None

    def __getitem__(self, topic: str) -> pd.DataFrame:
        """Return the DataFrame of a topic (``rec["/sim/cues"]``)."""
        return self.topics[topic]

    @property
    def clean(self) -> bool:
        """No problem found."""
        return not self.problems

    @property
    def duration(self) -> float:
        """Largest message time over all topics [s] (0 without messages)."""
        ends = [df["t [s]"].max() for df in self.topics.values() if len(df)]
        return float(max(ends)) if ends else 0.0

    def array(self, topic: str, field: str) -> np.ndarray:
        """Return a field as an array: (N,) for scalars, (N, k) for vectors.

        ``field`` is the dotted JSON path, e.g. ``"f"``, ``"tripod.pos"``, ``"value"``.
        """
        frame = self.topics[topic]
        fields = frame.attrs["fields"]
        if field not in fields:
            raise KeyError(f"{topic}: no field {field!r}; fields: {', '.join(fields)}")
        vector = any(c.path == field and c.index is not None for c in TOPICS[topic].columns)
        if vector:
            return frame[fields[field]].to_numpy(dtype=float)
        return frame[fields[field][0]].to_numpy()

    def effective_posthoc_rating(self) -> float | None:
        """Return the post-hoc rating of the trial (the last one entered), None if none."""
        frame = self.topics[POSTHOC.name]
        return float(frame["value"].iloc[-1]) if len(frame) else None

    def effective_section_ratings(self) -> pd.DataFrame:
        """Return the current rating of every section (last record of each correction chain)."""
        frame = self.topics[SECTION.name]
        superseded = set(frame["replaces"].dropna().astype(int))
        return frame[~frame.index.isin(superseded)].set_index("section").sort_index()
