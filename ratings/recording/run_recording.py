"""Simulator samples recorded message by message: one live sample, or a whole computed run.

:func:`write_sample` writes the messages of one sample — ``/vehicle/motion``,
``/sim/command``, ``/sim/cues``, ``/sim/actuators`` and, when the MCA stepped,
``/mca/diagnostics`` — into a running :class:`ratings.recording.recorder.Recorder` (the per-sample
drives of a session, ``study.session.trial``). :func:`record_run` records a whole computed run
(``cuelab mca run``, the open-loop motions of a study) into a new file, sample by sample
with the events at their times.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.motion import SimCommand, SimMotion, VehicleMotion, VehicleSample
from ratings.exceptions import MessageError
from ratings.recording.messages import (
    actuators_message,
    command_message,
    cues_message,
    diagnostics_message,
    event_message,
    vehicle_message,
)
from ratings.recording.metadata import Attachment, TrialMetadata
from ratings.recording.recorder import Recorder
from ratings.recording.topics import ACTUATORS, COMMAND, CUES, DIAGNOSTICS, EVENTS, VEHICLE

__all__ = ["ActuatorArrays", "CueArrays", "record_run", "write_sample"]


def write_sample(
    recorder: Recorder,
    vehicle: VehicleSample,
    command: SimCommand,
    f: ArrayLike,
    omega: ArrayLike,
    actuators: Sequence[ArrayLike],
    in_limits: bool,
    diagnostics: Mapping[str, Any] | None = None,
) -> None:
    """Write the simulator messages of one sample at the vehicle state's time.

    Parameters
    ----------
    recorder : Recorder
        Started.
    vehicle : VehicleSample
        The vehicle state (``/vehicle/motion``); its ``t`` [s] times every message.
    command : SimCommand
        The command sent for it (``/sim/command``).
    f, omega : array_like, shape (3,)
        Cues of the command at the CRP in frame H: specific force [m/s²], angular velocity
        [rad/s] (``/sim/cues``).
    actuators : sequence of array_like
        Tripod lengths (3,) [m], velocities [m/s], accelerations [m/s²], then the hexapod's
        (6,) likewise, e.g. an ``mca_runtime.simulator.actuators.ActuatorSample``
        (``/sim/actuators``).
    in_limits : bool
        Whether every actuator and DoF is within its limits.
    diagnostics : Mapping, optional
        The MCA step's ``step_ms`` [ms] and scalar extras (``/mca/diagnostics``); None: no
        MCA stepped for this sample.

    Raises
    ------
    MessageError
        A message does not match its topic's schema, or ``diagnostics`` has no ``step_ms``
        or carries another ``t``.
    """
    t = vehicle.t
    recorder.write(VEHICLE, vehicle_message(vehicle))
    recorder.write(COMMAND, command_message(command))
    recorder.write(CUES, cues_message(t, f, omega))
    recorder.write(ACTUATORS, actuators_message(t, *actuators, in_limits))
    if diagnostics is not None:
        recorder.write(DIAGNOSTICS, _diagnostics(diagnostics, t))


class CueArrays(Protocol):
    """Cues over time, e.g. ``mca_runtime.simulator.kinematics.Cues``: ``f``, ``omega`` (N, 3)."""

    f: np.ndarray
    omega: np.ndarray


class ActuatorArrays(Protocol):
    """Actuator states over time, e.g. ``mca_runtime.simulator.actuators.ActuatorStates``."""

    tripod_length: np.ndarray
    tripod_vel: np.ndarray
    tripod_acc: np.ndarray
    hexapod_length: np.ndarray
    hexapod_vel: np.ndarray
    hexapod_acc: np.ndarray


def _shaped(name: str, value: Any, shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
    array = np.asarray(value, dtype=dtype)
    if array.shape != shape:
        raise MessageError(f"{name}: expected shape {shape}, got {array.shape}")
    return array


def _event_fields(event: Any) -> tuple[float, str, Mapping[str, Any]]:
    if isinstance(event, Mapping):
        return float(event["t"]), str(event["kind"]), event.get("detail") or {}
    return float(event.t), str(event.kind), getattr(event, "detail", None) or {}


def record_run(
    path: str | Path,
    metadata: TrialMetadata,
    vehicle: VehicleMotion,
    sim: SimMotion,
    cues: CueArrays,
    actuators: ActuatorArrays,
    in_limits: ArrayLike,
    events: Iterable[Any] = (),
    diagnostics: Sequence[Mapping[str, Any]] | None = None,
    *,
    attachments: Sequence[Attachment] = (),
    progress: bool = False,
) -> Path:
    """Record a whole computed run (``cuelab mca run``) into one MCAP file, in time order.

    Parameters
    ----------
    path : str or Path
        The file to create (never overwritten).
    metadata : TrialMetadata
        Trial metadata (``extra`` may name the MCA and manoeuvre).
    vehicle : VehicleMotion
        Vehicle reference, N samples; its ``t`` is the trial time.
    sim : SimMotion
        Simulator command on the same time grid.
    cues : CueArrays
        ``f`` [m/s²], ``omega`` [rad/s], shape (N, 3), at the CRP in frame H.
    actuators : ActuatorArrays
        Tripod (N, 3) and hexapod (N, 6) lengths [m], velocities [m/s], accelerations [m/s²].
    in_limits : array_like of bool, shape (N,)
        Whether every actuator and DoF is within its limits per sample.
    events : iterable
        Mappings ``{"t", "kind", "detail"}`` or objects with those attributes (e.g.
        :class:`ratings.recording.messages.TrialEvent`); written after the samples at or before
        their time.
    diagnostics : sequence of Mapping, optional
        One dict per step with ``step_ms`` [ms] and scalar extras.
    attachments : sequence of Attachment
        Files to store (e.g. the simulator definition).
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    Path
        The recording.
    """
    n = vehicle.n
    if sim.n != n or not np.allclose(sim.t, vehicle.t, rtol=0.0, atol=1e-9):
        raise MessageError(f"sim: expected the {n} sample times of the vehicle motion")
    f = _shaped("cues.f", cues.f, (n, 3))
    omega = _shaped("cues.omega", cues.omega, (n, 3))
    legs = [
        _shaped(f"actuators.{name}", getattr(actuators, name), (n, width))
        for name, width in (
            ("tripod_length", 3),
            ("tripod_vel", 3),
            ("tripod_acc", 3),
            ("hexapod_length", 6),
            ("hexapod_vel", 6),
            ("hexapod_acc", 6),
        )
    ]
    limits = _shaped("in_limits", in_limits, (n,), bool)
    if diagnostics is not None and len(diagnostics) != n:
        raise MessageError(f"diagnostics: expected {n} per-step dicts, got {len(diagnostics)}")
    pending = sorted((_event_fields(e) for e in events), key=lambda e: e[0])
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"recording {Path(path).name}", unit="step", leave=False)
    next_event = 0
    with Recorder(path, metadata, attachments=attachments) as recorder:
        for k in steps:
            t = float(vehicle.t[k])
            while next_event < len(pending) and pending[next_event][0] < t:
                recorder.write(EVENTS, event_message(*pending[next_event]))
                next_event += 1
            write_sample(recorder, vehicle.sample(k), sim.command(k), f[k], omega[k],
                         [leg[k] for leg in legs], limits[k],
                         None if diagnostics is None else diagnostics[k])
        for event in pending[next_event:]:
            recorder.write(EVENTS, event_message(*event))
    return Path(path)


def _diagnostics(step: Mapping[str, Any], t: float) -> dict[str, Any]:
    if "t" in step and float(step["t"]) != t:
        raise MessageError(f"diagnostics: step at t = {t!r} s carries t = {step['t']!r}")
    if "step_ms" not in step:
        raise MessageError(f"diagnostics: step at t = {t!r} s has no step_ms")
    extra = {k: v for k, v in step.items() if k not in ("t", "step_ms")}
    return diagnostics_message(t, step["step_ms"], **extra)
