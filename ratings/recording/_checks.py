"""Consistency checks of decoded recordings, and the problems they find.

Every check reports precisely — file, topic, record number, what — through a
:class:`ProblemLog`, which lists the first few problems of a kind per topic one by one and
summarises the rest.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ratings.recording._scan import ChannelMessages
from ratings.recording.corrections import chain_problems
from ratings.recording.topics import CONTINUOUS, SECTION, Topic
from ratings.scale import KnobCalibration

__all__ = [
    "Problem",
    "ProblemLog",
    "check_knob",
    "check_records",
    "check_sections",
    "check_times",
    "validate_fully",
]

_MAX_PER_KIND = 10  # problems of one kind and topic listed one by one; the rest summarised


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a recording.

    Attributes
    ----------
    path : str
        The file.
    kind : str
        ``unfinished``, ``truncated``, ``corrupt_chunk``, ``bad_record``, ``bad_index``,
        ``schema``, ``time``, ``gap``, ``sequence``, ``knob_seq``, ``calibration``,
        ``section_chain``, ``metadata``, ``summary``, ``channel``.
    message : str
        What is wrong, in words.
    topic : str or None
        Topic concerned, if any.
    index : int or None
        Record number (MCAP sequence) or message position concerned, if any.
    """

    path: str
    kind: str
    message: str
    topic: str | None = None
    index: int | None = None

    def __str__(self) -> str:
        where = self.path + (f": {self.topic}" if self.topic else "")
        where += f" record {self.index}" if self.index is not None else ""
        return f"{where}: {self.message}"


class ProblemLog:
    """Collects problems; lists the first few of a kind per topic, then summarises.

    Parameters
    ----------
    path : str
        The file the problems are about.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.items: list[Problem] = []
        self._counts: dict[tuple, int] = {}

    def add(self, kind: str, message: str, topic: str | None = None, index: int | None = None):
        """Record one problem."""
        key = (kind, topic)
        self._counts[key] = self._counts.get(key, 0) + 1
        if self._counts[key] <= _MAX_PER_KIND:
            self.items.append(Problem(self.path, kind, message, topic, index))

    def extend(self, other: ProblemLog) -> None:
        """Add the problems of another log as if they had been added here, in order."""
        room = {key: max(0, _MAX_PER_KIND - self._counts.get(key, 0)) for key in other._counts}
        for problem in other.items:
            key = (problem.kind, problem.topic)
            if room[key]:
                self.items.append(problem)
                room[key] -= 1
        for key, count in other._counts.items():
            self._counts[key] = self._counts.get(key, 0) + count

    def summarise(self) -> tuple[Problem, ...]:
        """Return the listed problems plus one summary per kind with more than the limit."""
        extra = [
            Problem(self.path, kind, f"... and {count - _MAX_PER_KIND} more {kind} problems", topic)
            for (kind, topic), count in self._counts.items()
            if count > _MAX_PER_KIND
        ]
        return tuple(self.items + extra)


def check_times(
    topic: Topic, frame: pd.DataFrame, log_time: np.ndarray, problems: ProblemLog
) -> tuple[int, int]:
    """Check time stamps; return (gaps, missing samples) of a sampled topic."""
    if not len(frame):
        return 0, 0
    t = frame["t [s]"].to_numpy()
    record = frame.index.to_numpy()
    times = t.tolist()
    mismatch = np.flatnonzero(np.rint(t * 1e9).astype(np.int64) != log_time)
    for k in mismatch:
        problems.add(
            "time",
            f"log_time {log_time[k]} ns does not match t = {times[k]!r} s",
            topic.name,
            int(record[k]),
        )
    steps = np.diff(t)
    for k in np.flatnonzero(steps < 0):
        problems.add(
            "time",
            f"time runs backwards from t = {times[k]!r} s to {times[k + 1]!r} s",
            topic.name,
            int(record[k + 1]),
        )
    if not topic.rate_hz or topic is CONTINUOUS:
        return 0, 0
    dt = 1.0 / topic.rate_hz
    for k in np.flatnonzero(steps == 0):
        problems.add("time", f"two samples at t = {times[k]!r} s", topic.name, int(record[k + 1]))
    gaps = np.flatnonzero(steps > 1.5 * dt)
    missing = np.rint(steps[gaps] / dt).astype(np.int64) - 1
    for k, count in zip(gaps.tolist(), missing.tolist(), strict=True):
        problems.add(
            "gap",
            f"{count} samples missing between t = {t[k]:.2f} s and {t[k + 1]:.2f} s",
            topic.name,
            int(record[k + 1]),
        )
    return len(gaps), int(missing.sum())


def check_records(topic: Topic, sequence: np.ndarray, problems: ProblemLog) -> None:
    """Check that record numbers (MCAP sequence) run 0, 1, 2, ... without gaps."""
    if not len(sequence):
        return
    if sequence[0] != 0:
        problems.add(
            "sequence",
            f"records 0-{sequence[0] - 1} missing (first record is {sequence[0]})",
            topic.name,
            int(sequence[0]),
        )
    jumps = np.flatnonzero(np.diff(sequence) != 1)
    for k in jumps:
        a, b = int(sequence[k]), int(sequence[k + 1])
        what = f"records {a + 1}-{b - 1} missing" if b > a + 1 else f"record {b} follows {a}"
        problems.add("sequence", what, topic.name, b)


def check_knob(
    frame: pd.DataFrame, metadata: Mapping[str, str], problems: ProblemLog
) -> tuple[int, int]:
    """Check knob sample numbers and calibration; return (gaps, missing samples)."""
    name = CONTINUOUS.name
    if not len(frame):
        return 0, 0
    seq = frame["seq"].to_numpy()
    record = frame.index.to_numpy()
    t = frame["t [s]"].to_numpy()
    jumps = np.diff(seq)
    gaps = (int(np.sum(jumps > 1)), int(np.sum(jumps[jumps > 1] - 1)))
    for k in np.flatnonzero(jumps != 1):
        a, b = int(seq[k]), int(seq[k + 1])
        what = (
            f"knob samples {a + 1}-{b - 1} missing ({b - a - 1} samples) between "
            f"t = {t[k]:.2f} s and {t[k + 1]:.2f} s"
            if b > a + 1
            else f"knob sample {b} follows sample {a}"
        )
        problems.add("knob_seq", what, name, int(record[k + 1]))
    try:
        calibration = KnobCalibration.from_channel_metadata(metadata)
    except ValueError as error:
        problems.add("calibration", str(error), name)
        return gaps
    if calibration is None:
        return gaps
    expected = calibration.ratings(frame["raw"].to_numpy(dtype=float))
    value = frame["value"].to_numpy(dtype=float)
    for k in np.flatnonzero(~((expected == value) | (np.isnan(expected) & np.isnan(value)))):
        problems.add(
            "calibration",
            f"value {float(value[k])!r} does not match raw {float(frame['raw'].iat[k])!r}"
            f" (calibration gives {float(expected[k])!r})",
            name,
            int(record[k]),
        )
    return gaps


def check_sections(frame: pd.DataFrame, problems: ProblemLog) -> None:
    """Check the correction chains of the section ratings."""
    replaces = [None if pd.isna(r) else int(r) for r in frame["replaces"]]
    ids = frame.index.tolist()
    for record, reason in chain_problems(frame["section"].tolist(), replaces, ids):
        problems.add("section_chain", reason, SECTION.name, record)


def validate_fully(
    topic: Topic, schema: Any, messages: ChannelMessages, problems: ProblemLog
) -> None:
    """Validate every message with the JSON Schema stored in the file (fastjsonschema)."""
    import fastjsonschema

    try:
        validate = fastjsonschema.compile(json.loads(schema.data))
    except Exception as error:  # a broken schema in the file: say so, do not crash
        problems.add("schema", f"stored JSON Schema unusable: {error}", topic.name)
        return
    for data, record in zip(messages.data, messages.sequence.tolist(), strict=True):
        try:
            validate(json.loads(data))
        except (ValueError, fastjsonschema.JsonSchemaException) as error:
            problems.add("schema", f"JSON Schema: {error}", topic.name, record)

