"""The entities of one replayed trial: what :mod:`ratings.replay.rerun` sends to Rerun.

Part of the replay (with :mod:`ratings.replay.rerun` the only code that imports ``rerun``).
:func:`build_trial` turns a read recording into a :class:`TrialReplay`: static entities
(styles, geometry, the trial document) and time-indexed entities whose rows are built on
demand for a slice of rows, so that the sender can go block by block.

Entities of one trial (``P`` = its prefix):

* ``P/cues/{f,omega}/{x,y,z}/physical`` — vehicle (``/vehicle/motion``) and simulator at the
  CRP (``/sim/cues``) side by side, and ``.../perceived`` — both through the vestibular
  models of the MPC, eq. 5.10 (``MPC_OTOLITH`` for f, ``MPC_SEMICIRCULAR`` for ω);
* ``P/rating/continuous`` (CR, one row per knob sample; a flagged sample is an empty row, a
  break in the line), ``P/rating/flagged/<flag>`` (markers below the scale),
  ``P/rating/section_boundaries`` (vertical lines), ``P/rating/section_level`` (the effective
  SPR over its section), ``P/rating/section_entries`` and ``P/rating/posthoc`` (markers at
  the time of entry), ``P/sections/id``, ``P/knob/raw`` and ``P/knob/calibration`` (device
  units);
* ``P/actuators/{tripod,hexapod}/{length,stroke}``, ``P/actuators/usage/{velocity,
  acceleration,limit}`` (fraction of the limit), ``P/actuators/out_of_limits``;
* ``P/scene``: floor, tripod workspace, ``P/scene/tripod`` (pose in I) with its platform,
  ``P/scene/tripod/hexapod`` (pose in T) with platform and CRP, ``P/scene/legs`` (the nine
  actuators between their joints, red outside the stroke), decimated to ``pose_rate_hz``;
* ``P/log/{events,ratings,sections,replay}`` text logs and ``P/info`` (trial document).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR
from ratings.exceptions import CalibrationError, ReplayError
from ratings.recording.reader import Recording
from ratings.recording.topics import (
    ACTUATORS,
    COMMAND,
    CONTINUOUS,
    CUES,
    EVENTS,
    POSTHOC,
    SECTION,
    VEHICLE,
)
from ratings.replay.scene import drawing_sizes, leg_end_points, platform_poses
from ratings.replay.signals import (
    actuator_usage,
    flag_runs,
    pair_on_union,
    perceived,
    section_spans,
    sim_time_ns,
    wall_clock_start_ns,
)
from ratings.replay.text import (
    EVENT_LEVELS,
    event_text,
    posthoc_lines,
    section_rating_lines,
    trial_document,
    trial_title,
)
from ratings.scale import KnobCalibration

__all__ = ["REPLAY_TOPICS", "ReplayOptions", "TemporalEntity", "TrialReplay", "build_trial"]

REPLAY_TOPICS = tuple(
    t.name for t in (VEHICLE, COMMAND, CUES, ACTUATORS, CONTINUOUS, POSTHOC, SECTION, EVENTS)
)
"""Topics a replay reads (``/mca/diagnostics`` is not shown)."""

Rgb = tuple[int, int, int]
_VEHICLE, _SIMULATOR = (200, 200, 200), (60, 150, 255)
_VEHICLE_PERCEIVED, _SIMULATOR_PERCEIVED = (240, 170, 60), (90, 220, 130)
_CR, _SPR, _PR = (255, 210, 0), (230, 90, 200), (255, 90, 90)
_GREY, _LIMIT = (140, 140, 140), (220, 60, 60)
_TRIPOD_LEG, _HEXAPOD_LEG = (255, 150, 40), (40, 200, 220)
_FLAG_LEVEL = -0.5  # rating-axis height of flagged-sample markers (below the 0-10 scale)
_SECTION_LINE = (0.0, 10.0)  # rating-axis extent of a section boundary line


@dataclass(frozen=True)
class ReplayOptions:
    """How a replay is logged.

    Attributes
    ----------
    block_seconds : float
        Simulation time sent per ``send_columns`` call [s]; the most a crash loses.
    pose_rate_hz : float
        Rate of the 3-D poses and legs [Hz], decimated from the 100 Hz command.
    viewer_timeout_s : float
        How long to wait for a viewer to take the data [s] before giving up.
    unblinded : bool
        Show a study trial's condition, MCA and configuration (after the analysis).
    """

    block_seconds: float = 5.0
    pose_rate_hz: float = 25.0
    viewer_timeout_s: float = 30.0
    unblinded: bool = False

    def __post_init__(self) -> None:
        for name in ("block_seconds", "pose_rate_hz", "viewer_timeout_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ReplayError(f"replay option {name}: expected a number > 0, got {value!r}")


@dataclass(frozen=True, eq=False)
class TemporalEntity:
    """An entity with rows on the timelines.

    Attributes
    ----------
    path : str
        Full entity path.
    t_ns : numpy.ndarray of int64
        Row times on ``sim_time`` [ns], sorted.
    columns : callable
        ``columns(rows)`` returns the Rerun component columns of a slice of rows.
    """

    path: str
    t_ns: np.ndarray
    columns: Callable[[slice], Any]


@dataclass(frozen=True, eq=False)
class TrialReplay:
    """Everything shown of one trial, ready to be sent.

    Attributes
    ----------
    label : str
        Entity-path prefix without the slash (``trial_01_K_r1``).
    title : str
        One line naming the trial (blinded: code, never the condition).
    path : Path
        The recording.
    wall_start_ns : int or None
        Wall-clock time of trial start [ns since the Unix epoch]; None: no wall timeline.
    static : tuple of (str, archetype)
        Entities logged once (styles, geometry, the trial document).
    temporal : tuple of TemporalEntity
        Entities with rows on the timelines.
    groups : frozenset of str
        Groups with data: ``cues``, ``rating``, ``knob``, ``actuators``, ``scene``.
    notes : tuple of str
        What the replay says about the file (damage, recovered data, simulator file).
    """

    label: str
    title: str
    path: Path
    wall_start_ns: int | None
    static: tuple[tuple[str, Any], ...] = field(repr=False)
    temporal: tuple[TemporalEntity, ...] = field(repr=False)
    groups: frozenset[str]
    notes: tuple[str, ...]

    @property
    def end_ns(self) -> int:
        """Latest row time of any entity [ns]."""
        return max((int(e.t_ns[-1]) for e in self.temporal if e.t_ns.size), default=0)

    def entity(self, name: str) -> str:
        """Full entity path of ``name`` (e.g. ``"cues/f/x/physical"``) in this trial."""
        return f"/{self.label}/{name}"


def _rows(values: np.ndarray) -> Any:
    """One scalar per row; a non-finite value becomes an empty row (a break in the line)."""
    ok = np.isfinite(values)
    return rr.Scalars.columns(scalars=values[ok]).partition(ok.astype(np.int32))


def _span(t_ns: np.ndarray, value: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Two rows holding ``value`` at the first and last time stamp: a reference line."""
    first = int(t_ns.min())
    ends = np.array([first, max(int(t_ns.max()), first + 1)], dtype=np.int64)
    return ends, np.tile(np.asarray(value, dtype=float), (2, 1))


def _ns(frame: Any) -> np.ndarray:
    return sim_time_ns(frame["t [s]"].to_numpy())


class _Builder:
    """Collects the entities of one trial (lifecycle of :func:`build_trial`)."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.static: list[tuple[str, Any]] = []
        self.temporal: list[TemporalEntity] = []
        self.groups: set[str] = set()
        self.notes: list[str] = []
        self.logs: dict[str, list[tuple[int, str, str]]] = {
            "events": [], "ratings": [], "sections": []
        }

    def path(self, name: str) -> str:
        return f"/{self.label}/{name}"

    def scalars(self, name: str, t_ns: np.ndarray, values: np.ndarray, style: Any) -> None:
        """Time series ``name``: (M,) values (non-finite → empty row) or (M, C) series."""
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            self.temporal.append(TemporalEntity(self.path(name), t_ns, lambda s: _rows(values[s])))
        else:
            self.temporal.append(TemporalEntity(
                self.path(name), t_ns, lambda s: rr.Scalars.columns(scalars=values[s])))
        self.static.append((self.path(name), style))

    def lines(self, name: str, t_ns: np.ndarray, values: np.ndarray, names: Sequence[str],
              colors: Sequence[Rgb] | None = None, **style: Any) -> None:
        self.scalars(name, t_ns, values, rr.SeriesLines(names=list(names), colors=colors, **style))

    def points(self, name: str, t_ns: np.ndarray, values: np.ndarray, label: str, color: Rgb,
               marker: str, size: float) -> None:
        style = rr.SeriesPoints(names=[label], colors=[color], markers=[marker],
                                marker_sizes=[size])
        self.scalars(name, t_ns, values, style)

    def log(self, name: str, t_ns: int, level: str, text: str) -> None:
        self.logs[name].append((int(t_ns), level, text))

    def text_logs(self) -> None:
        logs = dict(self.logs, replay=[(0, "WARN", note) for note in self.notes])
        for name, items in logs.items():
            if not items:
                continue
            items = sorted(items, key=lambda item: item[0])
            t = np.array([item[0] for item in items], dtype=np.int64)
            levels, texts = [item[1] for item in items], [item[2] for item in items]
            self.temporal.append(TemporalEntity(
                self.path(f"log/{name}"), t,
                lambda s, texts=texts, levels=levels: rr.TextLog.columns(
                    text=texts[s], level=levels[s])))


# --- groups -------------------------------------------------------------------------------


def _cues(rec: Recording, b: _Builder) -> None:
    vehicle, cues = rec[VEHICLE.name], rec[CUES.name]
    if not (len(vehicle) or len(cues)):
        return
    t_v, t_c = _ns(vehicle), _ns(cues)
    for quantity, model in (("f", MPC_OTOLITH), ("omega", MPC_SEMICIRCULAR)):
        v = rec.array(VEHICLE.name, quantity).reshape(-1, 3)
        c = rec.array(CUES.name, quantity).reshape(-1, 3)
        v_hat, c_hat = perceived(model, t_v, v), perceived(model, t_c, c)
        for k, axis in enumerate("xyz"):
            base = f"cues/{quantity}/{axis}"
            t, physical = pair_on_union(t_v, v[:, k], t_c, c[:, k])
            _, felt = pair_on_union(t_v, v_hat[:, k], t_c, c_hat[:, k])
            b.lines(f"{base}/physical", t, physical, ["vehicle", "simulator"],
                    [_VEHICLE, _SIMULATOR])
            b.lines(f"{base}/perceived", t, felt, ["vehicle (perceived)", "simulator (perceived)"],
                    [_VEHICLE_PERCEIVED, _SIMULATOR_PERCEIVED], widths=[1.0, 1.0])
    b.groups.add("cues")


def _knob(rec: Recording, b: _Builder) -> None:
    knob = rec[CONTINUOUS.name]
    if not len(knob):
        return
    t, flags = _ns(knob), knob["flag"].to_numpy()
    value = np.where(flags == "ok", knob["value"].to_numpy(dtype=float), np.nan)
    b.lines("rating/continuous", t, value, ["CR (knob)"], [_CR], widths=[2.0])
    for flag in sorted(set(flags) - {"ok"}):
        where = flags == flag
        b.points(f"rating/flagged/{flag}", t[where], np.full(where.sum(), _FLAG_LEVEL),
                 f"knob sample {flag}", _LIMIT, "Cross", 6.0)
    for flag, first, last, count in flag_runs(t, flags):
        b.log("ratings", first, "WARN",
              f"knob: {count} sample(s) {flag}, {first * 1e-9:.2f}-{last * 1e-9:.2f} s")
    b.lines("knob/raw", t, knob["raw"].to_numpy(dtype=float), ["knob raw [device units]"], [_CR])
    try:
        calibration = KnobCalibration.from_channel_metadata(
            rec.channel_metadata.get(CONTINUOUS.name, {}))
    except CalibrationError as error:
        b.notes.append(str(error))
        calibration = None
    if calibration is not None:
        ends, raw_ends = _span(t, [calibration.raw_min, calibration.raw_max])
        b.lines("knob/calibration", ends, raw_ends, ["raw at rating 0", "raw at rating 10"],
                [_GREY, _LIMIT])
    b.groups |= {"rating", "knob"}


def _entered_ratings(rec: Recording, b: _Builder) -> None:
    posthoc, section = rec[POSTHOC.name], rec[SECTION.name]
    if len(posthoc):
        t = _ns(posthoc)
        b.points("rating/posthoc", t, posthoc["value"].to_numpy(), "PR (post-hoc)", _PR,
                 "Diamond", 10.0)
        for t_ns, line in zip(t, posthoc_lines(posthoc), strict=True):
            b.log("ratings", t_ns, "INFO", line)
    if len(section):
        t = _ns(section)
        b.points("rating/section_entries", t, section["value"].to_numpy(), "SPR (entered)",
                 _SPR, "Square", 7.0)
        superseded = set(section["replaces"].dropna().astype(int))
        for t_ns, line in zip(t, section_rating_lines(section, superseded), strict=True):
            b.log("ratings", t_ns, "INFO", line)
    if len(posthoc) or len(section):
        b.groups.add("rating")


def _sections(rec: Recording, b: _Builder) -> None:
    vehicle, events = rec[VEHICLE.name], rec[EVENTS.name]
    if len(vehicle):
        b.lines("sections/id", _ns(vehicle), vehicle["section"].to_numpy(dtype=float),
                ["rated section (0: none)"], [_GREY], interpolation_mode="StepAfter")
    spans = section_spans(vehicle, events)
    if not spans:
        return
    bounds = np.unique([t for span in spans for t in (span.enter_ns, span.exit_ns)])
    t = (bounds[:, np.newaxis] + np.arange(3)).ravel()  # bottom, top, break: 1 ns apart
    b.lines("rating/section_boundaries", t, np.tile([*_SECTION_LINE, np.nan], bounds.size),
            ["section boundary"], [_GREY], widths=[1.0], aggregation_policy="Off")
    effective = rec.effective_section_ratings()
    level: list[tuple[int, float]] = []
    for span in spans:
        if span.section in effective.index:
            value = float(effective.loc[span.section, "value"])
            level += [(span.enter_ns, value), (span.exit_ns, value), (span.exit_ns + 1, np.nan)]
    level.sort(key=lambda point: point[0])
    if level:
        b.lines("rating/section_level", np.array([p[0] for p in level], dtype=np.int64),
                np.array([p[1] for p in level]), ["SPR (effective)"], [_SPR], widths=[3.0],
                aggregation_policy="Off")
    logged = len(events) and events["kind"].isin(["section_enter", "section_exit"]).any()
    if not logged:
        for span in spans:
            name = f" ({span.name})" if span.name else ""
            b.log("sections", span.enter_ns, "DEBUG", f"enter section {span.section}{name}")
            b.log("sections", span.exit_ns, "DEBUG", f"leave section {span.section}{name}")
    b.groups.add("rating")


def _actuators(rec: Recording, definition: SimulatorDefinition, b: _Builder) -> None:
    frame = rec[ACTUATORS.name]
    if not len(frame):
        return
    t = _ns(frame)
    for mechanism, actuators in (("tripod", definition.tripod), ("hexapod", definition.hexapod)):
        b.lines(f"actuators/{mechanism}/length", t,
                rec.array(ACTUATORS.name, f"{mechanism}.length"),
                [f"{mechanism} {i + 1}" for i in range(actuators.n)])
        ends, stroke = _span(t, [actuators.length_min, actuators.length_max])
        b.lines(f"actuators/{mechanism}/stroke", ends, stroke, ["stroke min", "stroke max"],
                [_LIMIT, _LIMIT])
    vel, acc = (
        np.hstack([rec.array(ACTUATORS.name, f"{m}.{level}") for m in ("tripod", "hexapod")])
        for level in ("vel", "acc")
    )
    names = [f"tripod {i + 1}" for i in range(3)] + [f"hexapod {i + 1}" for i in range(6)]
    for level, usage in zip(("velocity", "acceleration"), actuator_usage(definition, vel, acc),
                            strict=True):
        b.lines(f"actuators/usage/{level}", t, usage, [f"{n} |{level}| / limit" for n in names])
    ends, one = _span(t, [1.0])
    b.lines("actuators/usage/limit", ends, one, ["limit"], [_LIMIT])
    outside = ~frame["in_limits"].to_numpy(dtype=bool)
    if outside.any():
        b.points("actuators/out_of_limits", t[outside], np.ones(outside.sum()),
                 "not within every limit", _LIMIT, "Cross", 6.0)
    b.groups.add("actuators")


def _scene(rec: Recording, definition: SimulatorDefinition, rate_hz: float, b: _Builder) -> None:
    command = rec[COMMAND.name]
    if not len(command):
        return
    t_all = _ns(command)
    step_ns = float(np.median(np.diff(t_all))) if t_all.size > 1 else 1e7
    every = max(1, round(1e9 / rate_hz / step_ns))
    pos = np.hstack([rec.array(COMMAND.name, f"{m}.pos") for m in ("tripod", "hexapod")])[::every]
    t = t_all[::every]
    poses = platform_poses(definition, pos)
    ends = leg_end_points(definition, pos)
    lengths = np.linalg.norm(ends[:, :, 1] - ends[:, :, 0], axis=-1)
    q_min = np.repeat([definition.tripod.length_min, definition.hexapod.length_min], [3, 6])
    q_max = np.repeat([definition.tripod.length_max, definition.hexapod.length_max], [3, 6])
    normal = np.array([_TRIPOD_LEG] * 3 + [_HEXAPOD_LEG] * 6, dtype=np.uint8)
    outside = (lengths < q_min) | (lengths > q_max)
    colors = np.where(outside[..., np.newaxis], np.array(_LIMIT, np.uint8), normal)

    def legs(s: slice) -> Any:
        strips = ends[s]
        return rr.LineStrips3D.columns(
            strips=strips.reshape(-1, 2, 3), colors=colors[s].reshape(-1, 3)
        ).partition(np.full(strips.shape[0], 9))

    def pose(translation: np.ndarray, quat: np.ndarray) -> Callable[[slice], Any]:
        return lambda s: rr.Transform3D.columns(translation=translation[s], quaternion=quat[s])

    b.temporal += [
        TemporalEntity(b.path("scene/tripod"), t,
                       pose(poses.tripod_translation, poses.tripod_quat_xyzw)),
        TemporalEntity(b.path("scene/tripod/hexapod"), t,
                       pose(poses.hexapod_translation, poses.hexapod_quat_xyzw)),
        TemporalEntity(b.path("scene/legs"), t, legs),
    ]
    sizes = drawing_sizes(definition)
    x, y = definition.dof_limits.position[:2]
    z = sizes.floor_center[2] + sizes.floor_half_size[2] + 0.002
    workspace = [[-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z], [-x, -y, z]]
    b.static += [
        (b.path("scene"), rr.ViewCoordinates.RIGHT_HAND_Z_UP),
        (b.path("scene/floor"), rr.Boxes3D(centers=[sizes.floor_center],
                                           half_sizes=[sizes.floor_half_size],
                                           colors=[(70, 70, 70)], fill_mode="solid")),
        (b.path("scene/tripod_workspace"),
         rr.LineStrips3D([workspace], colors=[_GREY], labels=["tripod x/y position limits"])),
        (b.path("scene/tripod/platform"),
         rr.Boxes3D(centers=[sizes.tripod_center], half_sizes=[sizes.tripod_half_size],
                    colors=[(120, 110, 100)], fill_mode="solid")),
        (b.path("scene/tripod/hexapod/platform"),
         rr.Boxes3D(centers=[sizes.hexapod_center], half_sizes=[sizes.hexapod_half_size],
                    colors=[(90, 120, 160)], fill_mode="solid")),
        (b.path("scene/tripod/hexapod/crp"),
         rr.Points3D([definition.crp], radii=[0.06], colors=[_PR], labels=["CRP"])),
    ]
    b.groups.add("scene")


def _events(rec: Recording, b: _Builder) -> None:
    frame = rec[EVENTS.name]
    for t_ns, kind, detail in zip(_ns(frame), frame["kind"], frame["detail"], strict=True):
        b.log("events", t_ns, EVENT_LEVELS.get(kind, "INFO"), event_text(kind, detail))


def _file_notes(recording: Recording, definition: SimulatorDefinition) -> list[str]:
    notes = []
    if recording.loss is not None:
        notes.append(
            f"damaged recording, replaying what was recovered: {recording.loss.describe()}"
        )
    other = [p for p in recording.problems if p.kind not in ("unfinished", "truncated")]
    if other:
        first = other[0]
        notes.append(f"{len(other)} problem(s) found by the reader, first: [{first.kind}] "
                     f"{first.topic or 'file'}: {first.message}")
    recorded = recording.metadata.simulator_sha256 if recording.metadata else ""
    if recorded and recorded != definition.sha256:
        notes.append(f"recorded with simulator file sha256 {recorded[:12]}..., drawn with "
                     f"{definition.source.name} (sha256 {definition.sha256[:12]}...): "
                     "geometry and limits may differ")
    empty = [name for name in REPLAY_TOPICS if not len(recording[name])]
    if empty:
        notes.append(f"no messages on {', '.join(empty)}")
    return notes


def build_trial(
    recording: Recording,
    definition: SimulatorDefinition,
    label: str,
    options: ReplayOptions | None = None,
) -> TrialReplay:
    """Prepare everything one trial shows in Rerun (nothing is sent yet).

    Parameters
    ----------
    recording : Recording
        The read trial (also a recovered one); it must hold the :data:`REPLAY_TOPICS`.
    definition : SimulatorDefinition
        Simulator geometry and limits (legs, platforms, strokes, actuator limits).
    label : str
        Entity-path prefix, path-safe (:func:`ratings.replay.text.trial_labels`).
    options : ReplayOptions, optional

    Returns
    -------
    TrialReplay
    """
    options = options or ReplayOptions()
    b = _Builder(label)
    b.notes += _file_notes(recording, definition)
    _cues(recording, b)
    _knob(recording, b)
    _entered_ratings(recording, b)
    _sections(recording, b)
    _actuators(recording, definition, b)
    _scene(recording, definition, options.pose_rate_hz, b)
    _events(recording, b)
    b.text_logs()
    document = trial_document(
        recording.metadata, recording.path, recording.duration, b.notes,
        recording.effective_posthoc_rating(), recording.effective_section_ratings(),
        unblinded=options.unblinded,
    )
    b.static.append((b.path("info"), rr.TextDocument(document, media_type=rr.MediaType.MARKDOWN)))
    return TrialReplay(
        label=label,
        title=trial_title(recording.metadata, recording.path),
        path=recording.path,
        wall_start_ns=wall_clock_start_ns(recording.metadata),
        static=tuple(b.static),
        temporal=tuple(b.temporal),
        groups=frozenset(b.groups),
        notes=tuple(b.notes),
    )
