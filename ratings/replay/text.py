"""Words of a replayed trial: entity prefixes, the trial document, log lines and their levels.

Blinding: when a trial is part of a study, the condition runs under a blinded code and the
replay shows that code only — the condition name, and metadata extras that could name the
MCA (``mca``, ``mca_params``, ``mca_config``, ...), are left out of prefixes, titles and the
trial document (:meth:`~ratings.recording.metadata.TrialMetadata.blinded`), unless the replay
is ``unblinded`` (after the analysis). Otherwise the document shows the MCA's resolved
configuration (``mca_config``: preset, weights, horizons, solver, parameter-file sha256) as a
JSON block.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ratings.recording.metadata import MCA_CONFIG, TrialMetadata

__all__ = [
    "EVENT_LEVELS",
    "event_text",
    "posthoc_lines",
    "section_rating_lines",
    "trial_document",
    "trial_labels",
    "trial_title",
]

EVENT_LEVELS: dict[str, str] = {
    "abort": "ERROR",
    "deadline_miss": "WARN",
    "supervision_stop": "WARN",
    "supervision_hold": "WARN",
    "supervision_fade": "INFO",
    "knob_datagram_gap": "WARN",
    "solver_fallback": "WARN",
    "section_enter": "DEBUG",
    "section_exit": "DEBUG",
}
"""Text-log level per event kind (Rerun levels); any other kind is ``INFO``."""

_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def _in_study(metadata: TrialMetadata | None) -> bool:
    return metadata is not None and bool(metadata.study)


def _label(metadata: TrialMetadata | None, path: Path) -> str:
    if not _in_study(metadata):
        return path.stem
    parts = ["trial" if metadata.trial_index is None else f"trial_{metadata.trial_index:02d}"]
    parts.append(metadata.blinded_code or "uncoded")
    if metadata.repetition is not None:
        parts.append(f"r{metadata.repetition}")
    return "_".join(parts)


def trial_labels(trials: Sequence[tuple[TrialMetadata | None, Path]]) -> list[str]:
    """Entity-path prefixes for trials replayed together: unique, path-safe, blinded.

    A study trial is ``trial_<index>_<blinded code>_r<repetition>`` (``trial_01_K_r1``), with
    the participant in front when the trials are of several participants; any other recording
    is named after its file. Characters other than letters, digits, ``_`` and ``-`` become
    ``_``; a label used twice gets ``_2``, ``_3``, ... appended.
    """
    participants = {m.participant for m, _ in trials if _in_study(m)}
    labels = []
    for metadata, path in trials:
        label = _label(metadata, path)
        if len(participants) > 1 and _in_study(metadata) and metadata.participant:
            label = f"{metadata.participant}_{label}"
        labels.append(_UNSAFE.sub("_", label).strip("_") or "trial")
    seen: dict[str, int] = {}
    unique = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        unique.append(label if seen[label] == 1 else f"{label}_{seen[label]}")
    return unique


def trial_title(metadata: TrialMetadata | None, path: Path) -> str:
    """One line naming a trial: participant, trial, blinded code, repetition (or the file)."""
    if not _in_study(metadata):
        return path.name
    parts = [metadata.participant or "?"]
    if metadata.trial_index is not None:
        parts.append(f"trial {metadata.trial_index}")
    parts.append(f"code {metadata.blinded_code or '-'}")
    if metadata.repetition is not None:
        parts.append(f"repetition {metadata.repetition}")
    return ", ".join(parts)


def _row(name: str, value: object) -> str:
    text = "-" if value is None or value == "" else str(value)
    return f"| {name} | {text.replace('|', '/')} |"


def trial_document(
    metadata: TrialMetadata | None,
    path: Path,
    duration_s: float,
    notes: Sequence[str],
    posthoc: float | None,
    sections: pd.DataFrame,
    *,
    unblinded: bool = False,
) -> str:
    """Markdown document of a trial: who, which trial, which code, ratings, replay notes.

    Parameters
    ----------
    metadata : TrialMetadata or None
        The ``trial`` record (None if missing).
    path : Path
        The recording.
    duration_s : float
        Recorded duration [s].
    notes : sequence of str
        What the replay has to say about the file (damage, recovered data, simulator).
    posthoc : float or None
        Effective post-hoc rating.
    sections : pandas.DataFrame
        Effective section ratings (index ``section``, column ``value``).
    unblinded : bool
        Show a study trial's condition, MCA and configuration too.
    """
    lines = [f"# {trial_title(metadata, path)}", "", "| | |", "|---|---|"]
    lines.append(_row("file", path.name))
    lines.append(_row("duration", f"{duration_s:.2f} s"))
    if metadata is None:
        lines.append(_row("metadata", "missing"))
    else:
        shown = metadata if unblinded else metadata.blinded()
        lines += [
            _row("study", metadata.study),
            _row("participant", metadata.participant),
            _row("session", metadata.session),
            _row("trial", metadata.trial_index),
            _row("blinded code", metadata.blinded_code),
            _row("condition", shown.condition),
            _row("repetition", metadata.repetition),
            _row("synthetic participant", "yes" if metadata.synthetic else "no"),
            _row("wall-clock start", metadata.wall_clock_start),
            _row("software", metadata.software_version),
        ]
        for key, value in sorted(shown.extra.items()):
            if key != MCA_CONFIG:
                lines.append(_row(key, value))
        config = shown.mca_config
        if config is not None:
            lines += ["", "## MCA configuration", "", "```json",
                      json.dumps(config, indent=2, sort_keys=True), "```"]
        elif metadata.mca_config is not None:
            lines += ["", "## MCA configuration", "",
                      "hidden: it would unblind the condition (replay --unblinded shows it)"]
    lines += ["", "## Ratings", "", f"post-hoc rating (PR): {_number(posthoc)}", ""]
    if len(sections):
        lines += ["| section | rating (SPR) |", "|---|---|"]
        lines += [f"| {s} | {_number(v)} |" for s, v in sections["value"].items()]
    else:
        lines.append("no section ratings")
    if notes:
        lines += ["", "## Replay notes", ""] + [f"* {note}" for note in notes]
    return "\n".join(lines) + "\n"


def _number(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:g}"


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {_value_text(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    return str(value)


def event_text(kind: str, detail: Mapping[str, Any] | None) -> str:
    """One log line of a trial event: ``supervision_stop: subsystem=tripod, limit=...``."""
    if not detail:
        return kind
    return kind + ": " + ", ".join(f"{k}={_value_text(v)}" for k, v in detail.items())


def posthoc_lines(frame: pd.DataFrame) -> list[str]:
    """Log lines of the post-hoc ratings; the last entry counts, earlier ones are corrected."""
    last = len(frame) - 1
    return [
        f"post-hoc rating (PR) {_number(value)} entered by {who} at {wall}"
        + ("" if k == last else " (corrected by a later entry)")
        for k, (value, who, wall) in enumerate(
            zip(frame["value"], frame["entered_by"], frame["wall_time"], strict=True)
        )
    ]


def section_rating_lines(frame: pd.DataFrame, superseded: set[int]) -> list[str]:
    """Log lines of the section ratings, with their corrections (record numbers)."""
    lines = []
    for record, row in frame.iterrows():
        text = (
            f"section {row['section']} rating (SPR) {_number(row['value'])} entered by "
            f"{row['entered_by']} at {row['wall_time']} (record {record}"
        )
        if not pd.isna(row["replaces"]):
            text += f", corrects record {int(row['replaces'])}"
        if record in superseded:
            text += ", corrected later"
        lines.append(text + ")")
    return lines
