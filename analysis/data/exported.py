"""The tidy tables ``cuelab export`` writes, their data dictionary, and reading them back.

A researcher takes a study to R, JASP or MATLAB as plain tables (CSV or Parquet), one row
per observation, described column by column in ``data_dictionary.csv`` (table, column,
unit, meaning) written beside them. :data:`TABLES` is that dictionary; the writer
(:mod:`analysis.export`) and the reader here use it, so the files and their description
cannot drift apart.

:func:`load_exported` reads an export back into a :class:`~analysis.data.load.StudyData`,
so that ``analyze_study`` runs on the exported tables exactly as on the study folder (the
round trip the tests check); the 100 Hz tables and the reliability tables are for other
tools and are not needed for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis.data.load import StudyData
from analysis.exceptions import StudyDataError
from mca_runtime.cue_scores import FLAGS, SQUARED
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["FORMATS", "PROTOCOL_FILE", "TABLES", "Column", "dictionary_frame", "load_exported",
           "read_table", "table_path"]

FORMATS = ("csv", "parquet")
"""File formats of an export."""
PROTOCOL_FILE = "protocol.toml"
"""The frozen protocol, copied into the export."""


@dataclass(frozen=True)
class Column:
    """One column of an exported table."""

    name: str
    unit: str
    """Unit, ``-`` for none."""
    meaning: str
    kind: str = "float"
    """``float``, ``int``, ``bool`` or ``str`` (how the reader restores it)."""


def _c(name: str, unit: str, meaning: str, kind: str = "float") -> Column:
    return Column(name, unit, meaning, kind)


_WHO = (_c("participant", "-", "pseudonymous participant id", "str"),
        _c("synthetic", "-", "true for a synthetic (simulated) participant", "bool"))
_TRIAL = (_c("block", "-", "block (phase) of the protocol", "str"),
          _c("condition", "-", "condition name (unblinded)", "str"),
          _c("repetition", "-", "repetition of the condition, 1, 2, …", "int"),
          _c("trial", "-", "trial index in the participant's session", "int"))
_CHANNEL_UNITS = {"f_x": "m/s²", "f_y": "m/s²", "f_z": "m/s²", "omega_x": "rad/s",
                  "omega_y": "rad/s", "omega_z": "rad/s"}
_OMI = tuple(_c(ch, _CHANNEL_UNITS[ch], f"OMI y_V − y_S of {ch} (ch. 6.5)")
             for ch in CUE_CHANNELS)
_CUE_TERMS = {"physical_rest": "squared OMI of a simulator at rest (y_V − g)",
              "perceived": "squared perceived OMI (vestibular model)",
              "perceived_rest": "squared perceived OMI of a simulator at rest",
              "false": "100 Hz samples with a false cue", "missing": "with a missing cue",
              "missing_rest": "with a missing cue at rest"}
"""The cue terms of ``mca_runtime.cue_scores`` summed per trial and section (physical is
``sumsq``)."""
_CUE_SUMS = tuple(
    _c(f"{term}_{ch}", f"({_CHANNEL_UNITS[ch]})²" if term in SQUARED else "-",
       f"sum over the section's 100 Hz samples of the {_CUE_TERMS[term]}, {ch}")
    for term in (*SQUARED[1:], *FLAGS) for ch in CUE_CHANNELS)
_RATED = (*_WHO, _c("block", "-", "block", "str"), _c("condition", "-", "condition", "str"),
          _c("code", "-", "blinded code", "str"), _c("repetition", "-", "repetition", "int"),
          _c("trial", "-", "trial index", "int"))
_RATING = (_c("source", "-", "where the value comes from: study.db or recording", "str"),
           _c("entered_by", "-", "who entered it (participant, leader, synthetic)", "str"),
           _c("wall_time", "-", "when it was entered (ISO 8601, UTC)", "str"),
           _c("rating_id", "-", "id of the rating in study.db"),
           _c("corrections", "-", "how often it was corrected (the current value counts)"),
           _c("recorded", "points", "the value in the recording, for comparison"))

TABLES: dict[str, tuple[Column, ...]] = {
    "participants": (*_WHO,
                     _c("status", "-", "completed, dropped_out, enrolled or active", "str"),
                     _c("dropout_reason", "-", "why a participant stopped", "str"),
                     _c("age", "years", "age"), _c("gender", "-", "gender", "str"),
                     _c("experience", "-", "driving-simulator experience (times)", "str"),
                     _c("mileage_km", "km", "annual mileage"),
                     _c("licence", "-", "holds a driving licence"),
                     _c("trials_planned", "-", "rated trial slots of the plan", "int"),
                     _c("trials_completed", "-", "of them completed", "int"),
                     _c("analysed", "-", "analysed (completed session, selected)", "bool"),
                     _c("note", "-", "why not analysed", "str"),
                     _c("planted", "-", "planted rating model (JSON, synthetic only)", "str")),
    "conditions": (_c("block", "-", "block of the protocol", "str"),
                   _c("condition", "-", "condition name", "str"),
                   _c("code", "-", "blinded code shown during the sessions", "str"),
                   _c("mca", "-", "motion cueing algorithm kind", "str"),
                   _c("loop", "-", "open or closed loop", "str"),
                   _c("manoeuvre", "-", "course driven", "str"),
                   _c("ratings", "-", "rating methods, e.g. CR+PR", "str"),
                   _c("motion", "-", "external condition: its motion file and origin", "str")),
    "sections": (_c("block", "-", "block of the protocol", "str"),
                 _c("section", "-", "section id of the block's course", "int"),
                 _c("section_name", "-", "its name (Table 6.1)", "str")),
    "trials": (*_WHO, _c("block", "-", "block (phase)", "str"),
               _c("kind", "-", "trial or training", "str"),
               _c("index", "-", "trial index in the session", "int"),
               _c("attempt", "-", "attempt of the slot, 1, 2, …", "int"),
               _c("latest", "-", "the slot's latest attempt", "bool"),
               _c("condition", "-", "condition", "str"), _c("code", "-", "blinded code", "str"),
               _c("repetition", "-", "repetition", "int"), _c("loop", "-", "loop", "str"),
               _c("manoeuvre", "-", "course", "str"), _c("ratings", "-", "methods", "str"),
               _c("status", "-", "completed, aborted, repeated, …", "str"),
               _c("abort_reason", "-", "why an attempt was aborted", "str"),
               _c("file", "-", "recording, relative to the study folder", "str"),
               _c("sha256", "-", "sha256 of the recording (study.db)", "str"),
               _c("analysed", "-", "analysed trial", "bool"),
               _c("samples", "-", "100 Hz samples of the recording"),
               _c("duration_s", "s", "recorded duration"),
               _c("knob_invalid", "-", "knob samples without a valid value"),
               _c("supervision_stops", "-", "workspace supervision stops"),
               _c("deadline_misses", "-", "real-time deadline misses"),
               _c("problems", "-", "problems the reader found"),
               _c("loss", "-", "what a damaged recording lost", "str")),
    "cr": (*_WHO, *_TRIAL, _c("code", "-", "blinded code", "str"),
           _c("sample", "-", "5 Hz sample of the trial, 0, 1, …", "int"),
           _c("t", "s", "centre time of the 0.2 s block since trial start"),
           _c("section", "-", "section id (majority of the block; 0 outside)", "int"),
           _c("cr", "points (0-10)", "continuous rating: mean of the block's valid knob "
                                     "samples (empty: none valid)"),
           _c("cr_valid", "-", "share of valid knob samples in the block (0-1)")),
    "omi": (*_WHO, *_TRIAL, _c("sample", "-", "5 Hz sample of the trial", "int"),
            _c("t", "s", "centre time of the 0.2 s block"),
            _c("section", "-", "section id", "int"), *_OMI),
    "omi_sections": (*_WHO, *_TRIAL, _c("section", "-", "section id (0: outside)", "int"),
                     _c("n", "-", "100 Hz samples with a valid OMI", "int"),
                     *(_c(f"sumsq_{ch}", f"({_CHANNEL_UNITS[ch]})²", f"sum of squared 100 Hz "
                          f"OMI of {ch}") for ch in CUE_CHANNELS),
                     *(_c(f"maxabs_{ch}", _CHANNEL_UNITS[ch], f"largest 100 Hz |OMI| of {ch}")
                       for ch in CUE_CHANNELS), *_CUE_SUMS),
    "pr": (*_RATED, _c("pr", "points", "post-hoc rating of the trial (may exceed 10)"),
           *_RATING),
    "spr": (*_RATED, _c("section", "-", "section id", "int"),
            _c("section_name", "-", "section name", "str"),
            _c("spr", "points (0-10)", "section-wise post-hoc rating"), *_RATING),
    "reliability": (*_WHO, _c("alpha", "-", "Cronbach's α, mean over conditions"),
                    _c("mean_interitem_r", "-", "mean inter-item r, mean over conditions"),
                    _c("included", "-", "included in the analysis", "bool"),
                    _c("reason", "-", "the inclusion rule's reason", "str"),
                    _c("category", "-", "included, borderline, excluded, not assessed", "str"),
                    _c("needs_inspection", "-", "in the inspection band", "bool"),
                    _c("measure", "-", "the rule's measure", "str"),
                    _c("conditions", "-", "conditions the decision rests on", "int"),
                    _c("conditions_planned", "-", "conditions the protocol has", "int"),
                    _c("trials", "-", "CR trials", "int"),
                    _c("note", "-", "what limits the decision", "str")),
    "reliability_conditions": (_c("participant", "-", "participant", "str"),
                               _c("condition", "-", "condition", "str"),
                               _c("trials", "-", "trials with valid CR", "int"),
                               _c("samples", "-", "5 Hz samples used", "int"),
                               _c("alpha", "-", "Cronbach's α (items = repetitions)"),
                               _c("mean_interitem_r", "-", "mean inter-item r"),
                               _c("note", "-", "what could not be computed", "str")),
    "data_quality": (_c("category", "-", "kind of note", "str"),
                     _c("participant", "-", "participant", "str"),
                     _c("trial", "-", "trial index", "str"),
                     _c("message", "-", "the note", "str")),
    "recording_problems": (_c("participant", "-", "participant", "str"),
                           _c("trial", "-", "trial index", "int"),
                           _c("condition", "-", "condition", "str"),
                           _c("file", "-", "recording", "str"),
                           _c("kind", "-", "problem kind", "str"),
                           _c("topic", "-", "MCAP topic", "str"),
                           _c("message", "-", "what the reader found", "str")),
    "cr_raw": (_c("participant", "-", "participant", "str"),
               _c("trial", "-", "trial index", "int"),
               _c("t", "s", "time since trial start (100 Hz, as recorded)"),
               _c("value", "points (0-10)", "knob value"),
               _c("raw", "device units", "raw knob value"),
               _c("flag", "-", "ok, or why the value is not valid", "str")),
    "omi_raw": (_c("participant", "-", "participant", "str"),
                _c("trial", "-", "trial index", "int"),
                _c("t", "s", "time since trial start (100 Hz, as recorded)"),
                _c("section", "-", "vehicle section id", "int"), *_OMI),
}
"""Every exported table (file ``NAME.csv`` / ``NAME.parquet``) and its columns."""
RAW_TABLES = ("cr_raw", "omi_raw")
"""The tables at the recorded 100 Hz rate (``cuelab export --no-raw`` leaves them out)."""


def dictionary_frame() -> pd.DataFrame:
    """``data_dictionary.csv``: table, column, unit, meaning, type."""
    return pd.DataFrame([{"table": table, "column": c.name, "unit": c.unit,
                          "meaning": c.meaning, "type": c.kind}
                         for table, columns in TABLES.items() for c in columns])


def table_path(folder: Path, table: str, form: str) -> Path:
    """Where table ``table`` of an export in format ``form`` lives."""
    return Path(folder) / f"{table}.{form}"


def _restore(frame: pd.DataFrame, table: str) -> pd.DataFrame:
    for column in TABLES[table]:
        if column.name not in frame.columns:
            continue
        values = frame[column.name]
        if column.kind == "str":
            frame[column.name] = values.astype(object).where(values.notna(), "").astype(str)
        elif column.kind == "bool":
            frame[column.name] = values.astype(str).str.lower().isin(["true", "1"])
        elif column.kind == "int" and values.notna().all():
            frame[column.name] = values.astype("int64")
    return frame


def read_table(folder: Path, table: str, form: str) -> pd.DataFrame:
    """Read one exported table with the types of the dictionary restored.

    Raises
    ------
    StudyDataError
        If the file is missing.
    """
    path = table_path(folder, table, form)
    if not path.is_file():
        raise StudyDataError(f"{path}: exported table {table!r} not found (expected by "
                             f"{form} exports of cuelab export)")
    if form == "csv":
        frame = pd.read_csv(path, keep_default_na=True, low_memory=False)
    else:
        frame = pd.read_parquet(path)
    return _restore(frame, table)


def _format(folder: Path) -> str:
    found = [f for f in FORMATS if table_path(folder, "participants", f).is_file()]
    if not found:
        raise StudyDataError(f"{folder}: not a cuelab export (no participants.csv or "
                             "participants.parquet)")
    return found[0]


def load_exported(folder: str | Path) -> StudyData:
    """Read an export (CSV or Parquet) back into the frames the analysis takes.

    Raises
    ------
    StudyDataError
        A missing table or protocol.
    """
    from study.protocol.definition import load_protocol

    folder = Path(folder)
    form = _format(folder)
    protocol_file = folder / PROTOCOL_FILE
    if not protocol_file.is_file():
        raise StudyDataError(f"{protocol_file}: the export's protocol is missing")
    protocol = load_protocol(protocol_file, manoeuvre_exists=None)
    tables = {name: read_table(folder, name, form) for name in
              ("participants", "conditions", "sections", "trials", "cr", "omi", "omi_sections",
               "pr", "spr", "data_quality", "recording_problems")}
    names: dict[str, dict[int, str]] = {b.name: {} for b in protocol.blocks}
    for row in tables["sections"].itertuples():
        names.setdefault(row.block, {})[int(row.section)] = row.section_name
    people = tables["participants"]
    selection = ("all" if people.loc[people["analysed"], "synthetic"].nunique() > 1 else
                 "synthetic" if people.loc[people["analysed"], "synthetic"].all() else "real")
    return StudyData(
        directory=folder, study_id=protocol.study_id, title=protocol.title, protocol=protocol,
        selection=selection, conditions=tables["conditions"], participants=people,
        trials=tables["trials"], cr=tables["cr"], omi=tables["omi"],
        omi_stats=tables["omi_sections"], pr=tables["pr"], spr=tables["spr"],
        problems=tables["recording_problems"], quality=tables["data_quality"],
        section_names=names)
