"""Open-loop motions: computed once per study and condition, cached, played to every participant.

An open-loop trial plays a simulator motion known before the drive (thesis ch. 6.4, 7.3,
8.5.5). Its source is either

* a computed MCA (``filt``, ``mpc``, ``opt``, ``off``, ``hyb``): :func:`mca_runtime.mca.make_mca`
  with the condition's parameters is stepped over the manoeuvre
  (:func:`mca_runtime.mca.run_streaming`) and the run is recorded with
  :func:`ratings.recording.run_recording.record_run` as ``DIR/motion/<code>_<manoeuvre>.mcap``
  — a valid trial recording (command, cues, actuators, events, diagnostics) that can be replayed.
  It is written under a temporary name and renamed into place, under a lock, so concurrent
  sessions compute it once and a crash never leaves a half cache; or
* an external condition's ``motion_file`` (e.g. the manufacturer's MCA_BM): a recording whose
  ``/sim/command`` is replayed; it must have one command per sample of the manoeuvre.

Either way the motion is loaded from the file, its cues at the CRP (eq. 2.10, 2.17) and
actuator states (inverse kinematics) are computed for the whole drive, and every sample is
checked against the simulator limits before anyone sits in the simulator: a motion that
would drive the simulator into a limit (HOLD) is refused here.

A motion is loaded once per process: a later :func:`prepare_motion` of the same file (same
inode, size and modification time), condition, simulator and manoeuvre returns the motion
loaded before — a forked worker inherits its parent's. Its
:attr:`PreparedMotion.telemetry` — the drive's vehicle, command, cue and actuator messages —
is encoded on first use, once per process, and written by fast open-loop trials wherever
what crossed the link is bit for bit the precomputed motion (the recorder compares).

Protocol ``params`` become MCA parameter strings: tables flatten to dotted names
(``prepositioning.mode``), arrays to comma-separated values (``horizons = [150, 10, 30]`` →
``"150,10,30"``), booleans to ``true``/``false``.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.mca import McaEvent, make_mca, run_streaming
from mca_runtime.motion import SimMotion, VehicleMotion
from mca_runtime.simulator.actuators import ActuatorStates, actuator_states
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.exceptions import RatingsError
from ratings.recording.messages import (
    actuators_columns,
    command_columns,
    cues_columns,
    vehicle_columns,
)
from ratings.recording.metadata import MCA_CONFIG, TrialMetadata, mca_config_extra
from ratings.recording.reader import read_recording
from ratings.recording.recorder import fsync_directory
from ratings.recording.run_recording import record_run
from ratings.recording.samples import EncodedSamples
from ratings.recording.topics import ACTUATORS, COMMAND, CUES, EVENTS, VEHICLE
from study.exceptions import MotionPreparationError
from study.protocol.definition import Condition
from study.store.files import file_sha256

__all__ = ["MOTION_DIR", "PreparedMotion", "cache_path", "mca_params", "prepare_motion"]

MOTION_DIR = "motion"
"""Folder of the study that holds computed (cached) and external motions."""
_T_TOLERANCE = 1e-6  # [s] sample times of a motion file against the manoeuvre's
_LOADED: dict[tuple, PreparedMotion] = {}  # motions loaded in this process (module docstring)
_LOADED_MAX = 32


@dataclass(frozen=True, eq=False)
class PreparedMotion:
    """A simulator motion ready to be played open loop on one manoeuvre.

    Attributes
    ----------
    condition, manoeuvre : str
    sim : SimMotion
        The 9-DoF command per sample of the manoeuvre.
    cue_f, cue_omega : numpy.ndarray
        Cues at the CRP in frame H, (N, 3) [m/s², rad/s].
    actuators : ActuatorStates
    in_limits : numpy.ndarray
        (N,) bool — all True (checked).
    events : list of McaEvent
        What the MCA reported while computing (e.g. workspace supervision), by time.
    source : Path
        The file the motion was loaded from.
    sha256 : str
        Its sha256 (stored in every trial recording that plays it).
    vehicle : VehicleMotion
        The manoeuvre it was prepared for.
    mca_config : str
        The resolved MCA configuration stored with the motion (JSON; "" if the file has none).
    """

    condition: str
    manoeuvre: str
    sim: SimMotion
    cue_f: np.ndarray
    cue_omega: np.ndarray
    actuators: ActuatorStates
    in_limits: np.ndarray
    events: list[McaEvent]
    source: Path
    sha256: str
    vehicle: VehicleMotion
    mca_config: str = ""

    @cached_property
    def telemetry(self) -> dict[str, EncodedSamples]:
        """Messages of the drive, encoded once, by topic name.

        ``/vehicle/motion`` (the manoeuvre), ``/sim/command``, ``/sim/cues`` and
        ``/sim/actuators`` of every sample (:class:`ratings.recording.samples.EncodedSamples`).
        """
        v, sim, a = self.vehicle, self.sim, self.actuators
        columns = {
            VEHICLE: vehicle_columns(v.t, v.f, v.omega, v.p, v.heading, v.speed, v.s,
                                     v.section),
            COMMAND: command_columns(sim.t, sim.pos, sim.vel, sim.acc),
            CUES: cues_columns(sim.t, self.cue_f, self.cue_omega),
            ACTUATORS: actuators_columns(sim.t, a.tripod_length, a.tripod_vel, a.tripod_acc,
                                         a.hexapod_length, a.hexapod_vel, a.hexapod_acc,
                                         self.in_limits),
        }
        return {topic.name: EncodedSamples(topic, c) for topic, c in columns.items()}


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def mca_params(params: Mapping[str, object]) -> dict[str, str]:
    """Turn a protocol ``params`` table into MCA parameter strings (module docstring)."""
    out: dict[str, str] = {}

    def walk(prefix: str, value: object) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                walk(f"{prefix}{key}.", item)
        else:
            out[prefix[:-1]] = _text(value)

    walk("", params)
    return out


def cache_path(directory: Path, condition: Condition, manoeuvre: str) -> Path:
    """Where the computed motion of ``condition`` on ``manoeuvre`` is cached.

    Named by the blinded code: the leader sees no condition names, also not in the folder.
    """
    return directory / MOTION_DIR / f"{condition.code}_{manoeuvre}.mcap"


class _TimedMca:
    """Wraps a streaming MCA and keeps the wall time of every step [ms]."""

    def __init__(self, mca: Any) -> None:
        self.mca, self.kind, self.step_ms = mca, mca.kind, []

    def reset(self) -> None:
        self.step_ms = []
        self.mca.reset()

    def step(self, sample: Any) -> Any:
        start = time.perf_counter()
        result = self.mca.step(sample)
        self.step_ms.append((time.perf_counter() - start) * 1e3)
        return result


def _scalars(step: Mapping[str, Any]) -> dict[str, Any]:
    """Diagnostics as recorded: scalars as they are, anything else as its JSON text."""
    out = {}
    for key, value in step.items():
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, bool | int | float | str | type(None)):
            value = json.dumps(np.asarray(value).tolist() if isinstance(value, np.ndarray)
                               else value, default=str)
        out[key] = value
    return out


@contextmanager
def _locked(folder: Path):
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a+b") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _identity(study_id: str, condition: Condition, manoeuvre: str,
              definition: SimulatorDefinition) -> dict[str, str]:
    return {"mca": condition.mca, "mca_params": json.dumps(mca_params(condition.params),
                                                          sort_keys=True),
            "manoeuvre": manoeuvre, "simulator": definition.name,
            "purpose": f"open-loop motion cache of study {study_id}"}


def _compute(path: Path, study_id: str, condition: Condition, vehicle: VehicleMotion,
             manoeuvre: str, definition: SimulatorDefinition,
             progress: Callable | None) -> None:
    try:
        mca = _TimedMca(make_mca(condition.mca, definition, mca_params(condition.params), vehicle))
        run = run_streaming(mca, vehicle, progress)
    except McaRuntimeError as error:
        raise MotionPreparationError(f"condition {condition.name} (mca {condition.mca}) on "
                                     f"{manoeuvre}: {error}") from error
    motion = run.motion
    states = actuator_states(definition, motion.pos, motion.vel, motion.acc)
    check = check_workspace(definition, motion.pos, motion.vel, motion.acc, states=states)
    diagnostics = [{**_scalars(step), "step_ms": ms} for step, ms in
                   zip(run.diagnostics, mca.step_ms, strict=True)]
    metadata = TrialMetadata(study=study_id, condition=condition.name,
                             simulator_sha256=definition.sha256,
                             extra=_identity(study_id, condition, manoeuvre, definition)
                             | mca_config_extra(mca.mca))
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    record_run(temporary, metadata, vehicle, motion, cues(definition, motion), states,
               check.in_limits, run.events, diagnostics)
    os.replace(temporary, path)
    fsync_directory(path.parent)


def _load(path: Path, condition: Condition, manoeuvre: str, vehicle: VehicleMotion,
          definition: SimulatorDefinition, expected: dict[str, str] | None) -> PreparedMotion:
    try:
        recording = read_recording(path, topics=[COMMAND.name, EVENTS.name], warn=False)
    except RatingsError as error:
        raise MotionPreparationError(f"{path}: motion of condition {condition.name}: "
                                     f"{error}") from error
    if recording.loss is not None:
        raise MotionPreparationError(f"{path}: motion of condition {condition.name}: the file "
                                     f"is damaged ({recording.loss.describe()})")
    if expected is not None:
        stored = recording.metadata
        found = {} if stored is None else {**stored.extra, "condition": stored.condition,
                                           "simulator_sha256": stored.simulator_sha256}
        for key, value in (*expected.items(), ("condition", condition.name),
                           ("simulator_sha256", definition.sha256)):
            have = found.get(key)
            if key != "purpose" and have != value:
                raise MotionPreparationError(
                    f"{path}: cached motion: {key}: expected {value!r} (protocol and simulator "
                    f"now), found {have!r}; delete the file to compute it again")
    frame = recording[COMMAND.name]
    if len(frame) != vehicle.n:
        raise MotionPreparationError(
            f"{path}: /sim/command: expected {vehicle.n} commands, one per sample of manoeuvre "
            f"{manoeuvre}, found {len(frame)}")
    t = recording.array(COMMAND.name, "t")
    worst = int(np.argmax(np.abs(t - vehicle.t)))
    if abs(t[worst] - vehicle.t[worst]) > _T_TOLERANCE:
        raise MotionPreparationError(
            f"{path}: /sim/command: expected the sample times of manoeuvre {manoeuvre}, found "
            f"t = {t[worst]!r} s at command {worst} (manoeuvre: {vehicle.t[worst]!r} s)")
    levels = [np.hstack([recording.array(COMMAND.name, f"tripod.{level}"),
                         recording.array(COMMAND.name, f"hexapod.{level}")])
              for level in ("pos", "vel", "acc")]
    sim = SimMotion(vehicle.t, *levels)
    states = actuator_states(definition, sim.pos, sim.vel, sim.acc)
    check = check_workspace(definition, sim.pos, sim.vel, sim.acc, states=states)
    if not check.in_limits.all():
        raise MotionPreparationError(
            f"{path}: motion of condition {condition.name} leaves the workspace of "
            f"{definition.name}: {check.first_violation}; the simulator would stop (HOLD)")
    simulated = cues(definition, sim)
    events = recording[EVENTS.name]
    return PreparedMotion(
        condition=condition.name, manoeuvre=manoeuvre, sim=sim, cue_f=simulated.f,
        cue_omega=simulated.omega, actuators=states, in_limits=check.in_limits,
        events=[McaEvent(float(t), str(k), dict(d)) for t, k, d in
                zip(events["t [s]"], events["kind"], events["detail"], strict=True)],
        source=path, sha256=file_sha256(path), vehicle=vehicle,
        mca_config=recording.metadata.extra.get(MCA_CONFIG, "") if recording.metadata else "",
    )


def _same_drive(a: VehicleMotion, b: VehicleMotion) -> bool:
    return a is b or (a.n == b.n and all(
        np.array_equal(getattr(a, name), getattr(b, name))
        for name in ("t", "f", "omega", "p", "heading", "speed", "s", "section")))


def _load_once(path: Path, condition: Condition, manoeuvre: str, vehicle: VehicleMotion,
               definition: SimulatorDefinition, expected: dict[str, str] | None
               ) -> PreparedMotion:
    """:func:`_load`, or the motion this process loaded from the unchanged file before."""
    stat = path.stat()
    key = (str(path.resolve()), stat.st_ino, stat.st_size, stat.st_mtime_ns, condition.name,
           json.dumps(mca_params(condition.params), sort_keys=True), condition.mca, manoeuvre,
           definition.sha256, json.dumps(expected, sort_keys=True))
    loaded = _LOADED.get(key)
    if loaded is None or not _same_drive(loaded.vehicle, vehicle):
        if len(_LOADED) >= _LOADED_MAX:
            _LOADED.clear()
        loaded = _LOADED[key] = _load(path, condition, manoeuvre, vehicle, definition, expected)
    return loaded


def prepare_motion(
    directory: Path,
    study_id: str,
    condition: Condition,
    manoeuvre: str,
    vehicle: VehicleMotion,
    definition: SimulatorDefinition,
    *,
    progress: Callable | None = None,
) -> PreparedMotion:
    """Return the open-loop motion of ``condition`` on ``manoeuvre``, computing it if needed.

    Parameters
    ----------
    directory : Path
        The study folder.
    study_id : str
    condition : Condition
    manoeuvre : str
        Its name (``NAME`` or ``NAME@K``).
    vehicle : VehicleMotion
        The manoeuvre.
    definition : SimulatorDefinition
    progress : callable, optional
        Wraps the sample iterator of a computation (e.g. tqdm).

    Raises
    ------
    MotionPreparationError
        The MCA fails, the external motion file is missing or does not fit the manoeuvre,
        a cached motion was made with other parameters or simulator, or the motion leaves
        the workspace.
    """
    if condition.mca == "external":
        path = directory / condition.motion_file
        if not path.is_file():
            raise MotionPreparationError(
                f"{path}: motion file of external condition {condition.name}: expected a "
                "recording with /sim/command (place it in the study folder), found none")
        return _load_once(path, condition, manoeuvre, vehicle, definition, None)
    path = cache_path(directory, condition, manoeuvre)
    expected = _identity(study_id, condition, manoeuvre, definition)
    with _locked(path.parent):
        if not path.is_file():
            for stale in path.parent.glob(f".{path.name}.tmp-*"):
                stale.unlink()  # left by a killed process; nobody else writes while we lock
            _compute(path, study_id, condition, vehicle, manoeuvre, definition, progress)
    return _load_once(path, condition, manoeuvre, vehicle, definition, expected)
