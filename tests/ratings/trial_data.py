"""Deterministic test trials: messages of every topic, with edge cases, in time order."""

from __future__ import annotations

import itertools
import math
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np

from ratings.recording.metadata import TrialMetadata
from ratings.recording.recorder import Recorder
from ratings.scale import KnobCalibration

CALIBRATION = KnobCalibration(100.0, 4000.0)
EDGE_FLOATS = [-0.0, 5e-324, 1.7976931348623157e308, 1e-300, -1e16, 0.1, 1 / 3, 123456.789e-10]
POWERS_OF_TEN = np.array([float(Decimal(10) ** e) for e in range(-8, 8)])
"""10⁻⁸ … 10⁷, each correctly rounded (``10.0 ** array`` is not: numpy's SIMD ``power`` can
differ in the last bit between CPUs, and the golden file must read back equal on every CPU)."""


def trial_messages(seconds: float = 3.0, seed: int = 0) -> list[tuple[str, dict[str, Any]]]:
    """All topics at 100 Hz plus events, ratings and corrections; exact edge-case floats."""
    rng = np.random.default_rng(seed)
    n = round(seconds * 100)
    out: list[tuple[str, dict[str, Any]]] = []
    edges = itertools.cycle(EDGE_FLOATS)

    def floats(k: int) -> list[float]:
        # Only exactly rounded operations (integer → float, ×, /): the same bits on every CPU.
        mantissas = rng.integers(-(2**53), 2**53, k).astype(float) / 2.0**51
        values = (mantissas * POWERS_OF_TEN[rng.integers(0, len(POWERS_OF_TEN), k)]).tolist()
        values[0] = next(edges)
        return values

    for k in range(n):
        t = k / 100
        out.append(
            (
                "/vehicle/motion",
                {
                    "t": t,
                    "f": floats(3),
                    "omega": floats(3),
                    "p": floats(3),
                    "heading": floats(1)[0],
                    "speed": float(rng.uniform(0, 40)),
                    "s": float(k),
                    "section": int(k // 100) % 3,
                },
            )
        )
        out.append(
            (
                "/sim/command",
                {
                    "t": t,
                    "tripod": {"pos": floats(3), "vel": floats(3), "acc": floats(3)},
                    "hexapod": {"pos": floats(6), "vel": floats(6), "acc": floats(6)},
                },
            )
        )
        out.append(("/sim/cues", {"t": t, "f": floats(3), "omega": floats(3)}))
        out.append(
            (
                "/sim/actuators",
                {
                    "t": t,
                    "tripod": {"length": floats(3), "vel": floats(3), "acc": floats(3)},
                    "hexapod": {"length": floats(6), "vel": floats(6), "acc": floats(6)},
                    "in_limits": bool(k % 7),
                },
            )
        )
        raw: float | None = float(rng.uniform(0, 4200))
        if k % 50 == 3:
            raw = [math.nan, math.inf, -math.inf, None][(k // 50) % 4]
        value = CALIBRATION.rating(raw)
        out.append(("/rating/continuous", {"t": t, "value": value, "raw": raw, "seq": k}))
        diagnostics = {
            "t": t,
            "step_ms": float(rng.uniform(0, 1)),
            "iterations": int(k % 9),
            "status": "solved" if k % 11 else "max_iter",
        }
        if k % 13 == 0:
            diagnostics["objective"] = math.nan
        out.append(("/mca/diagnostics", diagnostics))
        if k and k % 100 == 0:
            out.append(
                (
                    "/trial/events",
                    {
                        "t": t,
                        "kind": "section_enter",
                        "detail": {
                            "section": k // 100,
                            "name": "Kurve ü",
                            "nested": {"x": [1, 2.5, None]},
                        },
                    },
                )
            )
            out.append(
                (
                    "/rating/section",
                    {
                        "t": t,
                        "section": k // 100,
                        "value": float(k // 100) * 1.5,
                        "entered_by": "leader ÄB",
                        "wall_time": "2025-03-01T09:15:02.5+00:00",
                        "replaces": None,
                    },
                )
            )
    out.append(
        (
            "/rating/section",
            {
                "t": seconds,
                "section": 1,
                "value": 11.25,
                "entered_by": "leader ÄB",
                "wall_time": "2025-03-01T09:20:00+01:00",
                "replaces": 0,
            },
        )
    )
    out.append(("/trial/events", {"t": seconds, "kind": "trial_end", "detail": {}}))
    out.append(
        (
            "/rating/posthoc",
            {
                "t": seconds,
                "value": 12.5,
                "entered_by": "leader ÄB",
                "wall_time": "2025-03-01T09:20:30Z",
            },
        )
    )
    return out


def record_trial(path: Path, seconds: float = 3.0, seed: int = 0, participant: str = "P1",
                 synthetic: bool = False) -> Path:
    """Record :func:`trial_messages` into ``path`` with the recorder; return ``path``."""
    metadata = TrialMetadata(participant=participant, synthetic=synthetic)
    with Recorder(path, metadata, knob_calibration=CALIBRATION) as rec:
        for topic, message in trial_messages(seconds, seed=seed):
            rec.write(topic, message)
    return path


def by_topic(messages: list[tuple[str, dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """Group messages by topic, in order."""
    grouped: dict[str, list[dict[str, Any]]] = {}
    for topic, message in messages:
        grouped.setdefault(topic, []).append(message)
    return grouped


def sample_columns(topic_name: str, messages: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The block columns (``ratings.recording.samples.SampleLayout.paths``) of a sampled topic's
    messages.

    Null numbers become NaN; a knob ``raw`` of None is not representable in a block.
    """
    from ratings.recording.samples import sample_layout
    from ratings.recording.topics import TOPICS

    layout = sample_layout(TOPICS[topic_name])
    columns = {}
    for path in layout.paths:
        values = []
        for message in messages:
            value: Any = message
            for key in path.split("."):
                value = value[key]
            values.append(math.nan if value is None else value)
        columns[path] = np.array(values)
    return columns
