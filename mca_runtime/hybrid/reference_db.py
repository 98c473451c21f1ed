"""The reference database of the hybrid MCA (thesis ch. 8.4.1), built offline, loaded at start.

Contents, all on the time axis of the *average driver*
(:func:`~mca_runtime.manoeuvres.driver_variants. average_drives` of K recorded drives of one
course, aligned by road position):

* the averaged drive: positions ``I p_V^ref`` (for the position matching), speed, station,
  specific force and angular velocity;
* ``y_V`` per eq. 8.3, the reference MCA_OFF tracked: only the lateral specific force, roll
  and yaw rate of the average driver (``f = [0, f_y, g]``, ``ω = [ω_x, 0, ω_z]``; the vehicle's
  body rates stand in for the Cardan rates of eq. 8.3, its roll and pitch being a few
  degrees) — the longitudinal dynamics vary too much between drivers (Table 8.2);
* the MCA_OFF trajectory for that ``y_V`` (weights Table D.6 by default), verified within
  every DoF and actuator limit reduced by a reserve (:data:`DEFAULT_RESERVE`) for the
  correction;
* the grouped acceleration events of the drives and the pre-positioning trajectory derived
  from them (:mod:`mca_runtime.hybrid.event_prepositioning`).

File format: NumPy ``.npz`` (no pickles) with the arrays and one JSON ``meta`` string
(format version, course, drivers, weights preset, simulator name and SHA-256, events,
solver summary, creation time, software version) and ``sha256``, the SHA-256 of every
array's bytes in a fixed order — checked on load, so a damaged or edited file is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from importlib.metadata import version
from pathlib import Path

import numpy as np

from mca_runtime.exceptions import ReferenceDatabaseError
from mca_runtime.hybrid.event_prepositioning import (
    AccelerationEvent,
    EventPrepositioningConfig,
    extract_events,
    prepositioning_motion,
)
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.manoeuvres.driver_variants import average_drives
from mca_runtime.motion import SimMotion, VehicleMotion
from mca_runtime.offline.mca import OfflineMcaConfig, solve_offline
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "FORMAT_VERSION",
    "ReferenceDatabase",
    "build_reference",
    "load_reference",
    "reference_inputs",
    "save_reference",
]

FORMAT_VERSION = 1
DEFAULT_PRESET = "D.6"
"""MCA_OFF weights of the reference trajectory (ch. 8.5.3)."""
DEFAULT_RESERVE = 0.3
"""Fraction of every DoF and actuator limit the reference trajectory leaves free for the
correcting filter MCA and the pre-positioning. The thesis does not say how MCA_HYB keeps
room for them; solved to the full limits, the reference leaves none and the supervision
stops the sum dozens of times per drive. Measured on thesis-urban@5 with drivers 0-4 (D.6):
reserve 0 → 48 supervision stops, 0.2 → 16, 0.3 → 7, 0.4 → 5; OMI rms f_y 0.81, 0.56,
0.53, 0.58 m/s² and ω_z 0.075, 0.064, 0.060, 0.061 rad/s — 0.3 is best."""
_ARRAYS = ("t", "position", "heading", "speed", "station", "section", "f", "omega",
           "reference", "pos", "vel", "acc", "pre_pos", "pre_vel", "pre_acc")


@dataclass(frozen=True, eq=False)
class ReferenceDatabase:
    """A loaded or freshly built reference database (module docstring).

    Attributes
    ----------
    course : str
        Course name (the drives were ``course@K``).
    drivers : tuple of int
        The reference drivers K.
    preset : str
        MCA_OFF weights preset.
    reserve : float
        Fraction of every limit the reference trajectory keeps free.
    simulator : str
        Name of the simulator definition the trajectory was solved for.
    simulator_sha256 : str
        Its SHA-256 (a database fits one simulator).
    vehicle : VehicleMotion
        The average driver.
    reference : numpy.ndarray
        Shape (N, 6): ``y_V`` of eq. 8.3 [m/s², rad/s].
    motion : SimMotion
        The MCA_OFF trajectory.
    prepositioning : SimMotion
        The event-based pre-positioning (tripod x, hexapod θ).
    events : tuple of AccelerationEvent
    solver : dict
        MCA_OFF's summary (objective, status, iterations, solve time).
    sha256 : str
        Content hash of the arrays.
    created : str
        ISO 8601 creation time.
    """

    course: str
    drivers: tuple[int, ...]
    preset: str
    reserve: float
    simulator: str
    simulator_sha256: str
    vehicle: VehicleMotion
    reference: np.ndarray
    motion: SimMotion
    prepositioning: SimMotion
    events: tuple[AccelerationEvent, ...]
    solver: dict
    sha256: str
    created: str

    @property
    def n(self) -> int:
        """Number of reference samples."""
        return self.vehicle.n


def reference_inputs(vehicle: VehicleMotion, gravity: float) -> np.ndarray:
    """``y_V`` of eq. 8.3 from the average driver: lateral force, roll and yaw rate only."""
    n = vehicle.n
    return np.column_stack([
        np.zeros(n), vehicle.f[:, 1], np.full(n, gravity),
        vehicle.omega[:, 0], np.zeros(n), vehicle.omega[:, 2],
    ])


def _arrays(db: ReferenceDatabase) -> dict[str, np.ndarray]:
    v, m, pre = db.vehicle, db.motion, db.prepositioning
    return {
        "t": v.t, "position": v.p, "heading": v.heading, "speed": v.speed, "station": v.s,
        "section": v.section, "f": v.f,
        "omega": v.omega, "reference": db.reference, "pos": m.pos, "vel": m.vel, "acc": m.acc,
        "pre_pos": pre.pos, "pre_vel": pre.vel, "pre_acc": pre.acc,
    }


def _digest(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in _ARRAYS:
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(arrays[name], dtype="<f8").tobytes())
    return digest.hexdigest()


def build_reference(
    course: str,
    drivers: Sequence[int],
    definition: SimulatorDefinition,
    preset: str = DEFAULT_PRESET,
    reserve: float = DEFAULT_RESERVE,
    events_config: EventPrepositioningConfig | None = None,
    offline_config: OfflineMcaConfig | None = None,
    progress: Callable | None = None,
) -> ReferenceDatabase:
    """Average the drives ``course@K``, solve MCA_OFF on eq. 8.3, derive the pre-positioning.

    Parameters
    ----------
    course : str
        Shipped course (or course file) with driver variants.
    drivers : sequence of int
        The reference drivers K (at least one).
    definition : SimulatorDefinition
    preset : str
        MCA_OFF weights (default Table D.6).
    reserve : float
        Fraction of every limit kept free (MCA_OFF's margin).
    events_config : EventPrepositioningConfig, optional
    offline_config : OfflineMcaConfig, optional
        Solver settings (its ``preset`` and ``margin`` are replaced by ``preset`` and
        ``reserve``).
    progress : callable, optional
        Wraps the iterator over the drives (e.g. a tqdm bar); the solve shows its own.

    Raises
    ------
    ReferenceDatabaseError
        Without drivers or with a driver given twice.
    """
    drivers = tuple(int(k) for k in drivers)
    if not drivers or len(set(drivers)) != len(drivers):
        raise ReferenceDatabaseError(
            f"reference database: expected distinct reference drivers, got {list(drivers)}"
        )
    names = [f"{course}@{k}" for k in drivers]
    drives = [load_manoeuvre(name) for name in (progress(names) if progress else names)]
    vehicle = average_drives(drives, name=f"{course}@mean")
    reference = reference_inputs(vehicle, float(definition.gravity))
    base = offline_config or OfflineMcaConfig()
    config = OfflineMcaConfig(preset, base.tolerance, base.max_iterations, reserve,
                              base.cache, base.cache_dir)
    solution = solve_offline(definition, reference, vehicle.t, config,
                             label=f"MCA off ({course} reference)")
    events = extract_events(drives, events_config)
    pre = SimMotion(vehicle.t, *prepositioning_motion(events, vehicle.t, vehicle.s,
                                                      events_config))
    summary = solution.summary()
    db = ReferenceDatabase(
        course=course, drivers=drivers, preset=solution.weights, reserve=solution.margin,
        simulator=definition.name, simulator_sha256=definition.sha256, vehicle=vehicle,
        reference=reference, motion=solution.motion, prepositioning=pre, events=events,
        solver={k: summary[k] for k in ("objective", "status", "iterations", "solve_time_s")},
        sha256="", created=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    return _with_digest(db)


def _with_digest(db: ReferenceDatabase) -> ReferenceDatabase:
    return replace(db, sha256=_digest(_arrays(db)))


def save_reference(db: ReferenceDatabase, path: Path | str) -> Path:
    """Write ``db`` to ``path`` (``.npz``), atomically; never overwrites an existing file.

    Raises
    ------
    ReferenceDatabaseError
        If ``path`` exists.
    """
    path = Path(path)
    if path.exists():
        raise ReferenceDatabaseError(f"{path}: exists; not overwritten (choose another --out)")
    meta = {
        "format_version": FORMAT_VERSION, "course": db.course, "drivers": list(db.drivers),
        "preset": db.preset, "reserve": db.reserve, "simulator": db.simulator,
        "simulator_sha256": db.simulator_sha256, "events": [asdict(e) for e in db.events],
        "solver": db.solver, "sha256": db.sha256, "created": db.created,
        "software_version": version("cuelab"), "section_names": list(db.vehicle.section_names),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            np.savez(stream, meta=np.array(json.dumps(meta)), **_arrays(db))
        os.link(temporary, path)  # fails if path appeared meanwhile: never overwrite
    except FileExistsError:
        raise ReferenceDatabaseError(f"{path}: exists; not overwritten") from None
    finally:
        os.unlink(temporary)
    return path


def load_reference(path: Path | str) -> ReferenceDatabase:
    """Read a reference database and verify its content hash.

    Raises
    ------
    ReferenceDatabaseError
        If the file is missing, not a reference database, of another format version, or its
        arrays do not match the stored SHA-256 (naming the file and what is wrong).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in (*_ARRAYS, "meta")}
    except FileNotFoundError:
        raise ReferenceDatabaseError(f"{path}: no such reference database") from None
    except (OSError, ValueError, KeyError) as error:
        raise ReferenceDatabaseError(
            f"{path}: not a reference database (expected an .npz written by "
            f"'cuelab mca reference build'): {error}"
        ) from None
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format_version") != FORMAT_VERSION:
        raise ReferenceDatabaseError(
            f"{path}: reference database format {meta.get('format_version')!r}, expected "
            f"{FORMAT_VERSION}; rebuild it with 'cuelab mca reference build'"
        )
    found = _digest(arrays)
    if found != meta["sha256"]:
        raise ReferenceDatabaseError(
            f"{path}: content does not match its sha256 (stored {meta['sha256'][:12]}…, "
            f"found {found[:12]}…): the file is damaged or was modified"
        )
    t = arrays["t"]
    vehicle = VehicleMotion(
        t=t, f=arrays["f"], omega=arrays["omega"], p=arrays["position"],
        heading=arrays["heading"], speed=arrays["speed"], s=arrays["station"],
        section=arrays["section"], name=f"{meta['course']}@mean",
        section_names=tuple(meta["section_names"]),
    )
    return ReferenceDatabase(
        course=meta["course"], drivers=tuple(meta["drivers"]), preset=meta["preset"],
        reserve=meta["reserve"], simulator=meta["simulator"],
        simulator_sha256=meta["simulator_sha256"],
        vehicle=vehicle, reference=arrays["reference"],
        motion=SimMotion(t, arrays["pos"], arrays["vel"], arrays["acc"]),
        prepositioning=SimMotion(t, arrays["pre_pos"], arrays["pre_vel"], arrays["pre_acc"]),
        events=tuple(AccelerationEvent(**e) for e in meta["events"]), solver=meta["solver"],
        sha256=meta["sha256"], created=meta["created"],
    )
