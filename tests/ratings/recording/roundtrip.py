"""Compare a read recording with the messages that were written (exact values)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ratings.recording.reader import Recording
from ratings.recording.topics import NONFINITE_SPELLINGS, TOPICS
from tests.ratings.trial_data import by_topic


def _value(message: dict[str, Any], path: str, index: int | None) -> Any:
    value: Any = message
    for key in path.split("."):
        value = value[key]
    return value if index is None else value[index]


def _as_float(value: Any) -> float:
    if value is None:
        return math.nan
    return NONFINITE_SPELLINGS.get(value, value) if isinstance(value, str) else float(value)


def _same_floats(got: np.ndarray, want: np.ndarray) -> bool:
    return np.array_equal(got, want, equal_nan=True) and np.array_equal(
        np.signbit(got), np.signbit(want)
    )


def assert_round_trip(recording: Recording, messages: list, topics=None) -> None:
    """Every message of every topic is in the recording, value for value, in order."""
    grouped = by_topic(messages)
    for name in topics or TOPICS:
        frame = recording[name]
        expected = grouped.get(name, [])
        assert len(frame) == len(expected), name
        assert frame.index.tolist() == list(range(len(expected))), name
        if not expected:
            continue
        for column in TOPICS[name].columns:
            if column.label not in frame.columns:
                assert not column.field.required, (name, column.label)
                continue
            got = frame[column.label]
            want = [
                _value(m, column.path, column.index)
                if column.path in m or "." in column.path
                else None
                for m in expected
            ]
            kind = column.field.kind
            if kind in ("number", "vector", "raw", "scalar") and got.dtype == float:
                assert _same_floats(got.to_numpy(), np.array([_as_float(w) for w in want])), (
                    name,
                    column.label,
                )
            elif kind == "integer":
                assert [None if pd.isna(g) else int(g) for g in got] == [
                    None if w is None else int(w) for w in want
                ], (name, column.label)
            else:
                assert list(got) == want, (name, column.label)
