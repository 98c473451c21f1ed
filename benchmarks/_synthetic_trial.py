"""A synthetic 100 Hz trial on every topic, for the recorder and reader benchmarks.

Smooth signals (sums of sines) plus sensor-like noise at full float64 precision, so that
message sizes and compression are like those of a computed run; a knob on a 12-bit device
scale, section events every 30 s, seven section ratings and a post-hoc rating.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from mca_runtime.motion import SimCommand, VehicleSample
from ratings.inputs.knob.sampler import Knob
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.inputs.leader_ratings import PosthocRating, SectionRating
from ratings.recording.messages import (
    actuators_message,
    command_message,
    cues_message,
    diagnostics_message,
    event_message,
    vehicle_message,
)
from ratings.scale import KnobCalibration

CALIBRATION = KnobCalibration(0.0, 4095.0)


def _smooth(rng: np.random.Generator, n: int, width: int, scale: float) -> np.ndarray:
    t = np.arange(n)[:, None] * 0.01
    freqs = rng.uniform(0.02, 1.5, (4, width))
    phases = rng.uniform(0, 2 * np.pi, (4, width))
    signal = sum(np.sin(2 * np.pi * freqs[i] * t + phases[i]) for i in range(4))
    return scale * (signal + 0.01 * rng.standard_normal((n, width)))


def trial_messages(seconds: float, seed: int = 0) -> Iterator[tuple[str, dict[str, Any]]]:
    """Yield (topic, message) of a trial in time order; 6 messages per 10 ms step."""
    rng = np.random.default_rng(seed)
    n = round(seconds * 100)
    t = np.arange(n) * 0.01
    f, omega, p = _smooth(rng, n, 3, 1.5), _smooth(rng, n, 3, 0.2), _smooth(rng, n, 3, 50.0)
    f[:, 2] += 9.81
    pos, vel, acc = _smooth(rng, n, 9, 0.3), _smooth(rng, n, 9, 0.5), _smooth(rng, n, 9, 1.0)
    legs = [_smooth(rng, n, w, s) for w in (3, 3, 3, 6, 6, 6) for s in (0.2,)]
    cue_f, cue_w = f + 0.1 * rng.standard_normal((n, 3)), omega * 0.8
    rating = np.clip(5 + 3 * _smooth(rng, n, 1, 0.4)[:, 0], 0, 10)
    raw = np.round(CALIBRATION.raw(1.0) * rating)  # a 12-bit knob
    knob = Knob(SyntheticKnobSource(lambda time: raw[round(time * 100)]), CALIBRATION)
    section = (t // 30).astype(int) % 8
    step_ms = np.abs(0.2 + 0.05 * rng.standard_normal(n))
    for k in range(n):
        tk = float(t[k])
        if k and section[k] != section[k - 1]:
            if section[k - 1]:
                yield (
                    "/trial/events",
                    event_message(tk, "section_exit", {"section": int(section[k - 1])}),
                )
                yield (
                    "/rating/section",
                    SectionRating(
                        tk, int(section[k - 1]), float(rng.uniform(0, 10)), "EL"
                    ).message(),
                )
            if section[k]:
                yield (
                    "/trial/events",
                    event_message(tk, "section_enter", {"section": int(section[k])}),
                )
        yield (
            "/vehicle/motion",
            vehicle_message(
                VehicleSample(
                    tk, f[k], omega[k], p[k], float(p[k, 0]), 13.9, 13.9 * tk, int(section[k])
                )
            ),
        )
        yield "/sim/command", command_message(SimCommand(tk, pos[k], vel[k], acc[k]))
        yield "/sim/cues", cues_message(tk, cue_f[k], cue_w[k])
        yield "/sim/actuators", actuators_message(tk, *(leg[k] for leg in legs), True)
        yield "/rating/continuous", knob.sample(tk).message()
        yield (
            "/mca/diagnostics",
            diagnostics_message(
                tk, step_ms[k], solve_ms=float(step_ms[k] * 0.8), iterations=12, status="solved"
            ),
        )
    yield "/rating/posthoc", PosthocRating(float(t[-1]), 6.5, "EL").message()
