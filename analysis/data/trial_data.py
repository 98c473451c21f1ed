"""What the analysis keeps of one trial recording: 5 Hz CR and OMI, OMI statistics, checks.

A trial recording holds 100 Hz vehicle motion, simulator cues and knob samples (DESIGN.md).
The analysis needs, per trial, only (thesis ch. 6.6, 7.5.4, 6.6.4):

* the continuous rating (CR) as 5 Hz block means (20 samples of 10 ms, t_samp = 0.2 s);
* the OMI ``y_V - y_S`` (ch. 6.5) as 5 Hz block means of the signed 100 Hz OMI, channels
  f_x … ω_z; |OMI| at 5 Hz is the absolute value of that block mean, as the rating model
  takes it (eq. 6.2 applies |·| to the 5 Hz samples; it equals the block mean of |OMI|
  except in blocks where a channel changes sign);
* per section id the 100 Hz sample count, the sum of squared OMI and the maximum |OMI| per
  channel, from which rms (Tables 6.2, 7.1) and ε_OMI (Table 7.5) of any pooled set of trials
  follow exactly;
* the section id of every 5 Hz sample (majority of its 20 vehicle samples);
* what the recording says besides: PR and SPR as recorded, event counts, problems and loss.

All samples are placed on the 100 Hz grid by ``round(t / 0.01)``; a lost message leaves a
hole (NaN) there, and block means are taken over the valid samples only (a block without any
is NaN). Knob samples without a valid value (flag ≠ ok) are such holes too. Missing vehicle
section ids are carried forward from the previous sample.

:func:`read_trial` reads one file (only the topics needed), hashes it and derives a
:class:`TrialData`; it is a pure function of the file, so its result is cached on disk by
the file's sha256 (:mod:`analysis.data.trial_cache`): given a ``cached`` lookup, it returns
the entry of the sha256 it has just computed instead of parsing the file.
"""

from __future__ import annotations

import hashlib
import mmap
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.data.resample import block_factor, block_majority, block_mean
from analysis.omi import omi
from mca_runtime.cue_scores import FLAGS, SQUARED, cue_terms
from mca_runtime.manoeuvres.generator import GRAVITY
from mca_runtime.motion import SAMPLE_TIME
from ratings.scale import RATING_SAMPLE_TIME

__all__ = ["ANALYSIS_TOPICS", "BLOCK", "DERIVATION_VERSION", "TrialData", "read_trial"]

ANALYSIS_TOPICS = (
    "/vehicle/motion",
    "/sim/cues",
    "/rating/continuous",
    "/rating/posthoc",
    "/rating/section",
    "/trial/events",
)
"""The topics the analysis reads (the others are never decoded)."""
BLOCK = block_factor(SAMPLE_TIME, RATING_SAMPLE_TIME)
"""100 Hz samples per 5 Hz sample (20)."""
DERIVATION_VERSION = 2
CUE_TERMS = SQUARED + FLAGS
"""The cue terms summed in :attr:`TrialData.stats_cues`, in that order."""
"""Version of what :func:`read_trial` derives; a cached result of another version is redone."""


@dataclass(frozen=True)
class TrialData:
    """The analysis' view of one trial recording (see the module docstring).

    Attributes
    ----------
    path : str
        The recording.
    sha256 : str
        sha256 (hex) of the file as read.
    samples : int
        Length of the 100 Hz grid (largest tick + 1).
    t : numpy.ndarray, shape (M,)
        Centre time of each 5 Hz sample [s].
    section : numpy.ndarray, shape (M,)
        Section id of each 5 Hz sample (0 = outside rated sections).
    cr : numpy.ndarray, shape (M,)
        5 Hz block mean of the valid knob values [0-10]; NaN where a block has none.
    cr_valid : numpy.ndarray, shape (M,)
        Share of valid knob samples in each block [0-1].
    omi : numpy.ndarray, shape (M, 6)
        5 Hz block mean of the signed OMI ``y_V - y_S`` [m/s², rad/s].
    stats_section : numpy.ndarray, shape (S,)
        Section ids of the 100 Hz OMI statistics.
    stats_n : numpy.ndarray, shape (S,)
        100 Hz samples with a valid OMI per section.
    stats_sumsq : numpy.ndarray, shape (S, 6)
        Sum of OMI² per section and channel.
    stats_maxabs : numpy.ndarray, shape (S, 6)
        Maximum |OMI| per section and channel.
    stats_cues : numpy.ndarray, shape (S, 7, 6)
        Per section and channel, the sums of the per-sample cue terms of
        :func:`mca_runtime.cue_scores.cue_terms` in the order of :data:`CUE_TERMS` (squared
        errors of the OMI, the OMI at rest, the perceived OMI and the perceived OMI at rest;
        counts of false cues, missing cues and missing cues at rest), over the samples with
        a valid OMI; the perceived signals run over the whole trial.
    info : dict
        JSON-serialisable rest: ``metadata`` (the trial record), ``posthoc`` (recorded PR or
        None), ``sections`` (recorded SPR per section id, as str keys), ``events`` (count per
        kind), ``abort`` (reason or None), ``problems`` (list of [kind, topic, message]),
        ``loss`` (text or None), ``knob_flags`` (count per flag), ``messages`` (per topic).
    """

    path: str
    sha256: str
    samples: int
    t: np.ndarray
    section: np.ndarray
    cr: np.ndarray
    cr_valid: np.ndarray
    omi: np.ndarray
    stats_section: np.ndarray
    stats_n: np.ndarray
    stats_sumsq: np.ndarray
    stats_maxabs: np.ndarray
    stats_cues: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    ARRAYS = ("t", "section", "cr", "cr_valid", "omi", "stats_section", "stats_n",
              "stats_sumsq", "stats_maxabs", "stats_cues")


def _ticks(t: np.ndarray) -> np.ndarray:
    return np.rint(np.asarray(t, dtype=float) / SAMPLE_TIME).astype(np.int64)


def _on_grid(ticks: np.ndarray, values: np.ndarray, length: int) -> np.ndarray:
    grid = np.full((length, *values.shape[1:]), np.nan)
    grid[ticks] = values
    return grid


def _valid_block_mean(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block means over the finite samples only, and the share of finite samples per block."""
    valid = np.isfinite(x)
    share = block_mean(valid.astype(float), BLOCK)
    total = block_mean(np.where(valid, x, 0.0), BLOCK)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(share > 0, total / share, np.nan), share


def _carried_sections(ticks: np.ndarray, section: np.ndarray, length: int) -> np.ndarray:
    grid = np.full(length, -1, dtype=np.int64)
    grid[ticks] = section
    known = np.where(grid >= 0, np.arange(length), 0)
    np.maximum.accumulate(known, out=known)
    carried = grid[known]
    carried[carried < 0] = 0
    return carried


def _section_stats(omi_grid: np.ndarray, terms_grid: np.ndarray, sections: np.ndarray):
    valid = np.all(np.isfinite(omi_grid), axis=1)
    values, terms, ids = omi_grid[valid], terms_grid[valid], sections[valid]
    order = np.argsort(ids, kind="stable")
    values, terms, ids = values[order], terms[order], ids[order]
    unique, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    if not unique.size:
        return (unique, counts, np.zeros((0, 6)), np.zeros((0, 6)),
                np.zeros((0, len(CUE_TERMS), 6)))
    sumsq = np.add.reduceat(values**2, starts, axis=0)
    maxabs = np.maximum.reduceat(np.abs(values), starts, axis=0)
    cue_sums = np.add.reduceat(terms, starts, axis=0).reshape(-1, len(CUE_TERMS), 6)
    return unique, counts, sumsq, maxabs, cue_sums


def derive(recording: Any) -> dict[str, Any]:
    """Derive the arrays and info of :class:`TrialData` from a read ``Recording``.

    Raises
    ------
    ValueError
        If the vehicle motion or the cues have no sample (the OMI is then undefined).
    """
    vehicle, cues = recording["/vehicle/motion"], recording["/sim/cues"]
    for name, frame in (("/vehicle/motion", vehicle), ("/sim/cues", cues)):
        if not len(frame):
            raise ValueError(f"{name}: expected 100 Hz samples, found none")
    knob = recording["/rating/continuous"]
    tick_v = _ticks(recording.array("/vehicle/motion", "t"))
    tick_c = _ticks(recording.array("/sim/cues", "t"))
    tick_k = _ticks(recording.array("/rating/continuous", "t")) if len(knob) else tick_v[:0]
    length = int(max(tick_v.max(), tick_c.max(), tick_k.max() if tick_k.size else 0)) + 1
    y_v = np.hstack([recording.array("/vehicle/motion", "f"),
                     recording.array("/vehicle/motion", "omega")])
    y_s = np.hstack([recording.array("/sim/cues", "f"), recording.array("/sim/cues", "omega")])
    common, at_v, at_c = np.intersect1d(tick_v, tick_c, assume_unique=False,
                                        return_indices=True)
    omi_grid = _on_grid(common, omi(y_v[at_v], y_s[at_c]), length)
    # the rest cue [0, 0, g]: g of the vehicle model, in which a car at rest has f_z = g
    terms = cue_terms(y_v[at_v], y_s[at_c], SAMPLE_TIME, GRAVITY)
    terms_grid = _on_grid(common, np.hstack([terms[name] for name in CUE_TERMS]), length)
    sections = _carried_sections(
        tick_v, recording.array("/vehicle/motion", "section").astype(np.int64), length)
    values = (knob["value"].to_numpy(dtype=float) if len(knob) else np.zeros(0))
    cr, share = _valid_block_mean(_on_grid(tick_k, values, length))
    omi5, _ = _valid_block_mean(omi_grid)
    stats = _section_stats(omi_grid, terms_grid, sections)
    events = recording["/trial/events"]
    aborts = events[events["kind"] == "abort"] if len(events) else events
    metadata = recording.metadata
    return {
        "samples": length,
        "t": block_mean(np.arange(length) * SAMPLE_TIME, BLOCK),
        "section": block_majority(sections, BLOCK),
        "cr": cr,
        "cr_valid": share,
        "omi": omi5,
        "stats_section": stats[0],
        "stats_n": stats[1],
        "stats_sumsq": stats[2],
        "stats_maxabs": stats[3],
        "stats_cues": stats[4],
        "info": {
            "metadata": {} if metadata is None else metadata.to_record(),
            "posthoc": recording.effective_posthoc_rating(),
            "sections": {str(int(s)): float(v) for s, v in
                         recording.effective_section_ratings()["value"].items()},
            "events": _counts(events["kind"]) if len(events) else {},
            "abort": (str(aborts["detail"].iloc[-1].get("reason", "unknown"))
                      if len(aborts) else None),
            "problems": [[p.kind, p.topic or "", p.message] for p in recording.problems],
            "loss": None if recording.loss is None else recording.loss.describe(),
            "knob_flags": _counts(knob["flag"]) if len(knob) else {},
            "messages": {name: len(frame) for name, frame in recording.topics.items()},
        },
    }


def _counts(column: pd.Series) -> dict[str, int]:
    """Count of every value (as ``collections.Counter``; vectorised: 30,000 flags in 1 ms)."""
    counts = column.value_counts(sort=False, dropna=False)
    return {str(value): int(n) for value, n in counts.items()}


def read_trial(path: str | Path,
               cached: Callable[[str], TrialData | None] | None = None) -> TrialData:
    """Read one recording (analysis topics only), hash it and derive its :class:`TrialData`.

    Parameters
    ----------
    path : str or Path
    cached : callable, optional
        ``cached(sha256)`` returns the stored derivation of a file with that content, or
        None; called with the sha256 of the file as it is now, before anything is parsed.

    Raises
    ------
    ratings.exceptions.RecordingError
        The file is missing or unreadable.
    ValueError
        The recording has no vehicle motion or no cues.
    """
    from ratings.exceptions import RecordingNotFoundError
    from ratings.recording.reader import read_recording

    path = Path(path)
    if not path.is_file():
        raise RecordingNotFoundError(f"{path}: recording not found")
    status = path.stat()
    # mapped, not read: hashing and scanning use the page cache's pages (no copy of the
    # 20 MB into this process; cuelab never truncates a recording, which would fault here)
    content = b""
    if status.st_size:
        with open(path, "rb") as stream:
            content = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    digest = hashlib.sha256(content).hexdigest()
    known = cached(digest) if cached is not None else None
    if known is not None:
        return known
    recording = read_recording(path, topics=ANALYSIS_TOPICS, warn=False, content=content)
    return TrialData(path=str(path), sha256=digest, **derive(recording))

