"""Replay rated trials in Rerun: one recording, one blueprint, trials side by side.

With its private helper :mod:`ratings.replay.trial`, the only code of cuelab that imports
``rerun`` (rerun-sdk 0.41, pinned: the API changes between minor versions). Each trial
recording (MCAP, read with :func:`ratings.recording.reader.read_recording`) becomes entities under
its own prefix (``/trial_01_K_r1/...``; the entity layout is in :mod:`ratings.replay.trial`) in
one explicit :class:`rerun.RecordingStream` — no global Rerun state. All trials share the
timeline ``sim_time`` (a duration: the recording's ``t`` as exact integer nanoseconds, the
MCAP ``log_time``); a trial whose metadata has the wall-clock start also has ``wall_time``.
Rows go out column-wise (``send_columns``), all entities together block by block of
``block_seconds`` of simulation time, so a crash loses at most the block in flight.

The blueprint (:func:`replay_blueprint`) is declared as data and stored with the recording:
per trial the continuous rating with section boundaries and entered ratings, the 3-D view of
tripod and hexapod, tabs of time series (specific force and angular velocity per axis,
actuators, knob), the event log and the trial document. Several trials stand side by side in
columns (up to :data:`MAX_COLUMNS`, tabs beyond), every time axis linked.
"""

from __future__ import annotations

import os
import socket
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.components import LinkAxis

from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.simulator.definition import SimulatorDefinition, load_simulator
from ratings.exceptions import RecordingFormatError, ReplayError
from ratings.recording.metadata import TRIAL_RECORD
from ratings.recording.reader import Recording, read_recording
from ratings.replay.text import trial_labels
from ratings.replay.trial import (
    REPLAY_TOPICS,
    ReplayOptions,
    TemporalEntity,
    TrialReplay,
    build_trial,
)

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_VIEWER_URL",
    "MAX_COLUMNS",
    "REPLAY_TOPICS",
    "SIM_TIME",
    "WALL_TIME",
    "ReplayOptions",
    "ReplayResult",
    "TrialReplay",
    "build_trial",
    "log_trials",
    "open_trials",
    "replay",
    "replay_blueprint",
]

APPLICATION_ID = "cuelab_replay"
"""Rerun application id of every replay."""
SIM_TIME = "sim_time"
"""Timeline of the simulation clock (duration since trial start)."""
WALL_TIME = "wall_time"
"""Timeline of the wall clock (timestamp), for trials whose metadata has the start time."""
MAX_COLUMNS = 3
"""Up to this many trials stand side by side in columns; more go into tabs."""

_LINKED = rrb.TimeAxis(link=LinkAxis.LinkToGlobal)


def _series(trial: TrialReplay, name: str, *contents: str) -> rrb.TimeSeriesView:
    paths = [trial.entity(c) for c in contents]
    return rrb.TimeSeriesView(name=name, origin=paths[0], contents=[f"{p}/**" for p in paths],
                              axis_x=_LINKED)


def _cue_tab(trial: TrialReplay, quantity: str, title: str, unit: str) -> rrb.Vertical:
    return rrb.Vertical(
        *(_series(trial, f"{quantity}_{axis} [{unit}]", f"cues/{quantity}/{axis}")
          for axis in "xyz"),
        name=title,
    )


def _trial_layout(trial: TrialReplay) -> rrb.Container:
    groups = trial.groups
    top: list[rrb.Container | rrb.View] = []
    if "rating" in groups:
        top.append(rrb.Vertical(
            _series(trial, "rating: CR, SPR, PR, section boundaries", "rating"),
            _series(trial, "rated section", "sections"),
            row_shares=[3, 1], name="ratings",
        ))
    if "scene" in groups:
        top.append(rrb.Spatial3DView(name="simulator (tripod, hexapod, legs, CRP)",
                                     origin=trial.entity("scene")))
    tabs: list[rrb.Container | rrb.View] = []
    if "cues" in groups:
        tabs += [_cue_tab(trial, "f", "specific force", "m/s²"),
                 _cue_tab(trial, "omega", "angular velocity", "rad/s")]
    if "actuators" in groups:
        tabs.append(rrb.Grid(
            _series(trial, "tripod length [m] vs stroke", "actuators/tripod"),
            _series(trial, "hexapod length [m] vs stroke", "actuators/hexapod"),
            _series(trial, "velocity / limit", "actuators/usage/velocity",
                    "actuators/usage/limit", "actuators/out_of_limits"),
            _series(trial, "acceleration / limit", "actuators/usage/acceleration",
                    "actuators/usage/limit", "actuators/out_of_limits"),
            name="actuators",
        ))
    if "knob" in groups:
        tabs.append(_series(trial, "knob raw value [device units]", "knob"))
    bottom = rrb.Horizontal(
        rrb.TextLogView(name="events and ratings", origin=trial.entity("log")),
        rrb.TextDocumentView(name="trial", origin=trial.entity("info")),
        column_shares=[3, 2],
    )
    rows: list[rrb.Container] = []
    if top:
        rows.append(rrb.Horizontal(*top, column_shares=[3, 2][: len(top)]))
    if tabs:
        rows.append(rrb.Tabs(*tabs))
    rows.append(bottom)
    return rrb.Vertical(*rows, row_shares=[3] * (len(rows) - 1) + [2],
                        name=f"{trial.label}: {trial.title}")


def replay_blueprint(trials: Sequence[TrialReplay]) -> rrb.Blueprint:
    """Return the layout of a replay, trials side by side (columns, tabs beyond MAX_COLUMNS).

    Parameters
    ----------
    trials : sequence of TrialReplay
        In the order they are shown.
    """
    layouts = [_trial_layout(trial) for trial in trials]
    if len(layouts) == 1:
        root = layouts[0]
    elif len(layouts) <= MAX_COLUMNS:
        root = rrb.Horizontal(*layouts)
    else:
        root = rrb.Tabs(*layouts)
    return rrb.Blueprint(root, rrb.TimePanel(timeline=SIM_TIME), collapse_panels=False)


def _indexes(trial: TrialReplay, t_ns: np.ndarray) -> list[rr.TimeColumn]:
    indexes = [rr.TimeColumn(SIM_TIME, duration=t_ns.astype("timedelta64[ns]"))]
    if trial.wall_start_ns is not None:
        wall = (trial.wall_start_ns + t_ns).astype("datetime64[ns]")
        indexes.append(rr.TimeColumn(WALL_TIME, timestamp=wall))
    return indexes


def _send_rows(stream: rr.RecordingStream, trial: TrialReplay, entity: TemporalEntity,
               rows: slice) -> None:
    stream.send_columns(entity.path, indexes=_indexes(trial, entity.t_ns[rows]),
                        columns=entity.columns(rows))


def log_trials(
    stream: rr.RecordingStream,
    trials: Sequence[TrialReplay],
    options: ReplayOptions | None = None,
    *,
    progress: bool = False,
) -> int:
    """Send prepared trials to a recording stream, block by block of simulation time.

    Static entities go first; then, for every block of ``block_seconds``, the rows of every
    entity of every trial in that block (one ``send_columns`` per entity and block).

    Parameters
    ----------
    stream : rerun.RecordingStream
        Explicit stream with a sink (file, viewer) attached.
    trials : sequence of TrialReplay
    options : ReplayOptions, optional
    progress : bool
        Show a tqdm bar on stderr (simulation seconds sent).

    Returns
    -------
    int
        Rows sent over all temporal entities.
    """
    options = options or ReplayOptions()
    for trial in trials:
        for path, archetype in trial.static:
            stream.log(path, archetype, static=True)
    block_ns = round(options.block_seconds * 1e9)
    end_ns = max((trial.end_ns for trial in trials), default=0)
    edges = np.append(np.arange(0, end_ns + 1, block_ns, dtype=np.int64), end_ns + 1)
    bounds = [[np.searchsorted(e.t_ns, edges) for e in trial.temporal] for trial in trials]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(end_ns * 1e-9), unit="s", desc="replay (simulation time)",
                   file=sys.stderr, leave=False)
    sent = 0
    for block in range(edges.size - 1):
        for trial, trial_bounds in zip(trials, bounds, strict=True):
            for entity, positions in zip(trial.temporal, trial_bounds, strict=True):
                lo, hi = int(positions[block]), int(positions[block + 1])
                if hi > lo:
                    _send_rows(stream, trial, entity, slice(lo, hi))
                    sent += hi - lo
        if bar is not None:
            bar.update(min(round(edges[block + 1] * 1e-9), bar.total) - bar.n)
    if bar is not None:
        bar.close()
    return sent


@dataclass(frozen=True)
class ReplayResult:
    """What a replay did.

    Attributes
    ----------
    trials : tuple of TrialReplay
        The replayed trials (labels, notes, entities).
    target : str
        ``save:<path>``, ``spawn`` or ``connect:<url>``.
    rows : int
        Rows sent over all temporal entities.
    """

    trials: tuple[TrialReplay, ...]
    target: str
    rows: int


def _simulator(recording: Recording, simulator: str | Path | None) -> SimulatorDefinition:
    metadata = recording.metadata
    name = simulator or (metadata.extra.get("simulator") if metadata else None) or "dim"
    try:
        return load_simulator(name)
    except McaRuntimeError as error:
        raise ReplayError(
            f"{recording.path}: simulator {str(name)!r} for drawing the trial: {error}; "
            "choose one with --sim NAME_OR_FILE"
        ) from None


def open_trials(
    paths: Sequence[str | Path],
    *,
    simulator: str | Path | None = None,
    options: ReplayOptions | None = None,
    progress: bool = False,
) -> list[TrialReplay]:
    """Read recordings and prepare their trials (labels unique, in the order given).

    Parameters
    ----------
    paths : sequence of str or Path
        Trial recordings (MCAP).
    simulator : str or Path, optional
        Simulator definition for geometry and limits; default the ``simulator`` named in a
        recording's metadata, else ``dim``.
    options : ReplayOptions, optional
    progress : bool
        Show a tqdm bar over the files on stderr.

    Raises
    ------
    RecordingError
        A file is missing or unreadable (nothing recoverable), or an MCAP file that is no
        trial recording (no ``trial`` record and no message on the format's topics); a
        damaged file with recoverable data is replayed and its notes say what was lost.
    ReplayError
        No paths, or the simulator definition cannot be loaded.
    """
    if not paths:
        raise ReplayError("replay: no recording given")
    files = [Path(p) for p in paths]
    if progress and len(files) > 1:
        from tqdm import tqdm

        files = tqdm(files, desc="reading", unit="file", file=sys.stderr, leave=False)
    recordings = [_trial_recording(read_recording(p, topics=REPLAY_TOPICS, warn=False))
                  for p in files]
    labels = trial_labels([(r.metadata, r.path) for r in recordings])
    return [
        build_trial(r, _simulator(r, simulator), label, options)
        for r, label in zip(recordings, labels, strict=True)
    ]


def _trial_recording(recording: Recording) -> Recording:
    """Return the recording, or refuse an MCAP file that holds no trial (nothing to replay)."""
    if recording.metadata is None and not any(len(f) for f in recording.topics.values()):
        found = ", ".join(f"{topic} ({n} messages)" for topic, n in
                          recording.other_topics.items()) or "no channels"
        raise RecordingFormatError(
            f"{recording.path}: not a cuelab trial recording: no '{TRIAL_RECORD}' metadata "
            f"record and no message on the topics of the format ({', '.join(REPLAY_TOPICS)}); "
            f"found {found}"
        )
    return recording


DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where a Rerun viewer started with ``rerun`` listens for SDKs."""


def _check_reachable(url: str) -> None:
    """Fail fast, in one line, when nothing listens at a viewer URL (before any data is sent)."""
    parts = urlsplit(url)
    if not parts.scheme.startswith("rerun") or parts.hostname is None:
        raise ReplayError(f"--url {url!r}: expected rerun+http://HOST:PORT/proxy")
    port = parts.port or 9876
    try:
        socket.create_connection((parts.hostname, port), timeout=2.0).close()
    except OSError as error:
        raise ReplayError(
            f"no Rerun viewer at {url} ({error.strerror or error}); start one with `rerun`, "
            "or save the replay with --save FILE.rrd"
        ) from None


def _has_display() -> bool:
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def replay(
    paths: Sequence[str | Path],
    *,
    save: str | Path | None = None,
    spawn: bool = True,
    url: str | None = None,
    simulator: str | Path | None = None,
    overwrite: bool = False,
    options: ReplayOptions | None = None,
    progress: bool = False,
) -> ReplayResult:
    """Replay trial recordings in Rerun: save an .rrd headless, or show them in a viewer.

    Parameters
    ----------
    paths : sequence of str or Path
        Trial recordings (MCAP); several are shown side by side on one ``sim_time``.
    save : str or Path, optional
        Write the replay (with its blueprint) to this .rrd file; no viewer is involved.
    spawn : bool
        Without ``save``: start a Rerun viewer (True) or connect to one already running at
        ``url`` (False).
    url : str, optional
        gRPC URL of a running viewer (default :data:`DEFAULT_VIEWER_URL`); checked to accept
        connections before anything is read.
    simulator : str or Path, optional
        Simulator definition to draw with (see :func:`open_trials`).
    overwrite : bool
        Replace an existing ``save`` file (refused otherwise).
    options : ReplayOptions, optional
    progress : bool
        Show progress bars on stderr.

    Returns
    -------
    ReplayResult

    Raises
    ------
    RecordingError
        A recording is missing or unreadable.
    ReplayError
        The target exists, the folder is missing, or there is no display to spawn a viewer on.
    """
    options = options or ReplayOptions()
    target = Path(save) if save is not None else None
    if target is not None:
        if target.exists() and not overwrite:
            raise ReplayError(f"{target}: exists; choose another --save file (or --overwrite)")
        if not target.parent.is_dir():
            raise ReplayError(f"{target}: folder {target.parent} does not exist")
    elif spawn and not _has_display():
        raise ReplayError(
            "no display to open the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY are not set); "
            "use --save FILE.rrd, or --no-spawn to send to a viewer already running"
        )
    elif not spawn:
        url = url or DEFAULT_VIEWER_URL
        _check_reachable(url)
    trials = open_trials(paths, simulator=simulator, options=options, progress=progress)
    blueprint = replay_blueprint(trials)
    stream = rr.RecordingStream(APPLICATION_ID)
    if target is not None:
        stream.save(target, default_blueprint=blueprint)
        where = f"save:{target}"
    elif spawn:
        stream.spawn(default_blueprint=blueprint)
        where = "spawn"
    else:
        stream.connect_grpc(url, default_blueprint=blueprint)
        where = f"connect:{url}"
    stream.send_recording_name(", ".join(trial.label for trial in trials))
    try:
        rows = log_trials(stream, trials, options, progress=progress)
        if target is not None:
            stream.flush()
        else:
            try:
                stream.flush(timeout_sec=options.viewer_timeout_s)
            except RuntimeError as error:  # the SDK's error when the viewer cannot be reached
                raise ReplayError(
                    f"Rerun viewer ({where}) not reached: {error}; start one with `rerun`, "
                    "or save the replay with --save FILE.rrd"
                ) from None
    finally:
        stream.disconnect()
    return ReplayResult(tuple(trials), where, rows)
