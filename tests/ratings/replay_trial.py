"""A physically consistent synthetic trial recording for the replay tests and benchmark.

Vehicle motion with three rated sections, a smooth 9-DoF simulator motion (sinusoids with
exact velocity and acceleration), the cues and actuator states computed from it with the real
kinematics, a knob with flagged samples, entered ratings with corrections, and events.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from mca_runtime.motion import SimMotion, VehicleMotion
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import SimulatorDefinition, load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.inputs.knob.sampler import Knob
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.inputs.leader_ratings import PosthocRating, SectionRating
from ratings.recording.messages import (
    actuators_message,
    command_message,
    cues_message,
    event_message,
    vehicle_message,
)
from ratings.recording.metadata import TrialMetadata
from ratings.recording.recorder import Recorder
from ratings.scale import KnobCalibration

CALIBRATION = KnobCalibration(100.0, 4100.0)
SECTION_NAMES = ("acceleration", "curve", "braking")
# (first, stop) fraction of the trial per rated section id 1..3
SECTION_FRACTIONS = ((0.1, 0.3), (0.4, 0.7), (0.75, 0.9))
AMPLITUDES = np.array([0.3, 0.2, 0.1, 0.08, 0.08, 0.05, 0.05, 0.05, 0.05])  # m, rad
FREQUENCIES = np.array([0.21, 0.17, 0.13, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25])  # Hz


def study_metadata(definition: SimulatorDefinition, **changes) -> TrialMetadata:
    metadata = TrialMetadata(
        study="replay-test",
        participant="P01",
        session=1,
        trial_index=1,
        condition="mpc",
        blinded_code="K",
        repetition=1,
        simulator_sha256=definition.sha256,
        wall_clock_start="2025-03-01T09:00:00.250000+00:00",
        synthetic=True,
        extra={"mca": "mpc", "manoeuvre": "synthetic"},
    )
    return replace(metadata, **changes)


def vehicle_motion(n: int) -> VehicleMotion:
    t = np.arange(n) / 100
    f = np.column_stack((1.5 * np.sin(0.4 * t), 2.0 * np.sin(0.7 * t), 9.81 + 0.1 * np.sin(t)))
    omega = np.column_stack((0.02 * np.sin(t), 0.03 * np.cos(0.5 * t), 0.1 * np.sin(0.3 * t)))
    section = np.zeros(n, dtype=np.int64)
    for k, (lo, hi) in enumerate(SECTION_FRACTIONS, start=1):
        section[round(lo * n) : round(hi * n)] = k
    speed = 10.0 + t
    s = np.concatenate(([0.0], np.cumsum(speed[1:] * 0.01)))
    p = np.column_stack((s, np.zeros(n), np.zeros(n)))
    return VehicleMotion(t, f, omega, p, np.zeros(n), speed, s, section,
                         name="synthetic", section_names=SECTION_NAMES)


def sim_motion(t: np.ndarray) -> SimMotion:
    w = 2 * np.pi * FREQUENCIES
    phase = np.outer(t, w)
    return SimMotion(t, AMPLITUDES * np.sin(phase), AMPLITUDES * w * np.cos(phase),
                     -AMPLITUDES * w**2 * np.sin(phase))


def knob_raw(t: float) -> float | None:
    """Raw knob values: a slow rating curve, out of range for 0.1 s, NaN and missing once."""
    if 2.0 <= t < 2.1:
        return 5000.0  # above raw_max: out_of_range
    if abs(t - 3.05) < 1e-9:
        return float("nan")
    if abs(t - 3.5) < 1e-9:
        return None
    return CALIBRATION.raw(5.0 + 3.0 * np.sin(0.5 * t))


def write_trial(
    path: Path,
    seconds: float = 10.0,
    *,
    metadata: TrialMetadata | None = None,
    definition: SimulatorDefinition | None = None,
    abort: bool = False,
) -> Path:
    """Write the synthetic trial (all replayed topics at 100 Hz) and return its path."""
    definition = definition or load_simulator("dim")
    metadata = metadata or study_metadata(definition)
    n = round(seconds * 100)
    vehicle = vehicle_motion(n)
    motion = sim_motion(vehicle.t)
    cue = cues(definition, motion)
    states = actuator_states(definition, motion.pos, motion.vel, motion.acc)
    in_limits = check_workspace(definition, motion.pos, motion.vel, motion.acc,
                                states=states).in_limits
    knob = Knob(SyntheticKnobSource(knob_raw), CALIBRATION)
    events = _events(vehicle, abort)
    wall = "2025-03-01T09:10:00+00:00"
    with Recorder(path, metadata, knob_calibration=CALIBRATION) as recorder:
        for k in range(n):
            t = float(vehicle.t[k])
            while events and events[0]["t"] <= t:
                recorder.write("/trial/events", events.pop(0))
            recorder.write("/vehicle/motion", vehicle_message(vehicle.sample(k)))
            recorder.write("/sim/command", command_message(motion.command(k)))
            recorder.write("/sim/cues", cues_message(t, cue.f[k], cue.omega[k]))
            recorder.write("/sim/actuators", actuators_message(
                t, states.tripod_length[k], states.tripod_vel[k], states.tripod_acc[k],
                states.hexapod_length[k], states.hexapod_vel[k], states.hexapod_acc[k],
                bool(in_limits[k])))
            recorder.write("/rating/continuous", knob.sample(t).message())
        end = float(vehicle.t[-1])
        for event in events:
            recorder.write("/trial/events", event)
        for section, value in ((1, 4.0), (2, 6.5)):
            recorder.write("/rating/section",
                           SectionRating(end, section, value, "EL1", wall).message())
        recorder.write("/rating/section", SectionRating(end, 1, 3.5, "EL1", wall, 0).message())
        recorder.write("/rating/posthoc", PosthocRating(end, 7.0, "EL1", wall).message())
        recorder.write("/rating/posthoc", PosthocRating(end, 12.5, "EL1", wall).message())
    return path


def _events(vehicle: VehicleMotion, abort: bool) -> list[dict]:
    events = [event_message(0.0, "trial_start")]
    ids = vehicle.section
    for k in np.flatnonzero(np.diff(ids)) + 1:
        t = float(vehicle.t[k])
        if ids[k - 1]:
            events.append(event_message(t, "section_exit", {
                "section": int(ids[k - 1]), "name": SECTION_NAMES[ids[k - 1] - 1]}))
        if ids[k]:
            events.append(event_message(t, "section_enter", {
                "section": int(ids[k]), "name": SECTION_NAMES[ids[k] - 1]}))
    t_end = float(vehicle.t[-1])
    events.append(event_message(round(0.5 * t_end, 2), "supervision_stop",
                                {"subsystem": "tripod", "limit": "tripod_x position"}))
    events.append(event_message(round(0.6 * t_end, 2), "deadline_miss",
                                {"step": 42, "late_ms": 3.5, "action": "hold"}))
    if abort:
        events.append(event_message(t_end, "abort", {"reason": "sickness", "note": "pale"}))
    else:
        events.append(event_message(t_end, "trial_end"))
    return sorted(events, key=lambda e: e["t"])
