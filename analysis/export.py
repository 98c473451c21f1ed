"""``cuelab export``: the tidy data of a study for R, JASP or MATLAB (CSV or Parquet).

:func:`export_study` writes, into a folder of its own (default ``DIR/export``; replaced
whole on the next export, any other folder refused — :mod:`analysis._output_folder`):

* ``cr`` and ``omi`` — per 5 Hz sample of every analysed trial, as the analysis uses them
  (block means of 0.2 s, ch. 6.6.4), and ``cr_raw`` / ``omi_raw`` — the same at the recorded
  100 Hz rate (knob value, raw device value and flag; the OMI y_V − y_S per channel);
* ``omi_sections`` — per trial and section the 100 Hz OMI sample count, sums of squares and
  maximum |OMI| (Tables 6.2, 7.1, 7.5 follow exactly);
* ``pr`` and ``spr`` — per trial / section with their provenance;
* ``participants``, ``conditions`` (names and blinded codes), ``sections``, ``trials``;
* ``reliability`` and ``reliability_conditions`` — α, mean inter-item r and the inclusion
  decision with its reason (:mod:`analysis.reliability`);
* ``data_quality``, ``recording_problems``; the frozen ``protocol.toml``;
* ``data_dictionary.csv`` — every column of every table with unit and meaning
  (:data:`analysis.data.exported.TABLES`).

:func:`analysis.data.exported.load_exported` reads it back: the analysis of the exported
tables equals the analysis of the study.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._output_folder import replaced_folder
from analysis.data.exported import (
    FORMATS,
    PROTOCOL_FILE,
    RAW_TABLES,
    TABLES,
    dictionary_frame,
    table_path,
)
from analysis.data.load import StudyData
from analysis.exceptions import StudyDataError
from analysis.omi import omi
from analysis.reliability import assess_reliability
from mca_runtime.motion import CUE_CHANNELS, SAMPLE_TIME

__all__ = ["MARKER", "export_study", "raw_tables"]

MARKER = ".cuelab-export"
"""Marker file of an export folder."""


def _ticks(t: np.ndarray) -> np.ndarray:
    return np.rint(np.asarray(t, dtype=float) / SAMPLE_TIME).astype(np.int64)


def _raw_trial(path: Path, participant: str, trial: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Return the 100 Hz knob samples and OMI of one recording."""
    from ratings.recording.reader import read_recording

    recording = read_recording(path, topics=("/vehicle/motion", "/sim/cues",
                                             "/rating/continuous"), warn=False)
    knob = recording["/rating/continuous"]
    cr = pd.DataFrame({"participant": participant, "trial": trial,
                       "t": recording.array("/rating/continuous", "t") if len(knob) else [],
                       "value": knob["value"].to_numpy(dtype=float) if len(knob) else [],
                       "raw": knob["raw"].to_numpy(dtype=float) if len(knob) else [],
                       "flag": knob["flag"].astype(str).to_numpy() if len(knob) else []})
    vehicle_t = recording.array("/vehicle/motion", "t")
    _, at_v, at_c = np.intersect1d(_ticks(vehicle_t), _ticks(recording.array("/sim/cues", "t")),
                                   return_indices=True)
    y_v = np.hstack([recording.array("/vehicle/motion", "f"),
                     recording.array("/vehicle/motion", "omega")])
    y_s = np.hstack([recording.array("/sim/cues", "f"), recording.array("/sim/cues", "omega")])
    values = omi(y_v[at_v], y_s[at_c])
    sections = recording.array("/vehicle/motion", "section").astype(np.int64)[at_v]
    omi_frame = pd.DataFrame({"participant": participant, "trial": trial, "t": vehicle_t[at_v],
                              "section": sections,
                              **{c: values[:, j] for j, c in enumerate(CUE_CHANNELS)}})
    return cr, omi_frame


def raw_tables(data: StudyData, progress: bool = False) -> dict[str, pd.DataFrame]:
    """``cr_raw`` and ``omi_raw``: every analysed trial's recording at 100 Hz."""
    from tqdm import tqdm

    analysed = data.trials[data.trials["analysed"].astype(bool)]
    cr, omi_parts = [], []
    for row in tqdm(list(analysed.itertuples()), desc="reading 100 Hz data", unit="trial",
                    disable=not progress, leave=False):
        path = Path(row.file) if Path(row.file).is_absolute() else data.directory / row.file
        knob, values = _raw_trial(path, row.participant, int(row.index))
        if "CR" in row.ratings.split("+"):
            cr.append(knob)
        omi_parts.append(values)
    empty = {name: pd.DataFrame({c.name: [] for c in TABLES[name]}) for name in RAW_TABLES}
    return {"cr_raw": pd.concat(cr, ignore_index=True) if cr else empty["cr_raw"],
            "omi_raw": (pd.concat(omi_parts, ignore_index=True) if omi_parts
                        else empty["omi_raw"])}


def _sections(data: StudyData) -> pd.DataFrame:
    rows = [{"block": block, "section": section, "section_name": name}
            for block, names in data.section_names.items() for section, name in names.items()]
    return pd.DataFrame(rows, columns=["block", "section", "section_name"])


def _documented(name: str, frame: pd.DataFrame) -> pd.DataFrame:
    """Return the frame in the dictionary's column order and types (text as text).

    A column the dictionary does not describe is an error, so none is exported undocumented.
    """
    columns = [c.name for c in TABLES[name]]
    unknown = [c for c in frame.columns if c not in columns]
    if unknown:
        raise StudyDataError(f"export table {name!r}: columns {unknown} are not in the data "
                             "dictionary (analysis.data.exported.TABLES)")
    frame = frame[[c for c in columns if c in frame.columns]].copy()
    for column in TABLES[name]:
        if column.kind == "str" and column.name in frame.columns:
            values = frame[column.name]
            frame[column.name] = values.astype(object).where(values.notna(), "").astype(str)
    return frame


def export_study(data: StudyData, out: str | Path, form: str = "csv", *,
                 overrides: Sequence = (), raw: bool = True,
                 progress: bool = False) -> list[Path]:
    """Write the study's tidy tables into ``out`` (module docstring); return the files.

    Parameters
    ----------
    data : StudyData
    out : str or Path
        The export folder (new, empty, or a previous export).
    form : {"csv", "parquet"}
    overrides : sequence of study.protocol.exclusion.Override
        Inclusion decisions added by the analysis (as ``cuelab analyze --override``).
    raw : bool
        Also write the 100 Hz tables (reads every analysed recording again).

    Raises
    ------
    StudyDataError
        Unknown format, or ``out`` holds other content.
    """
    from tqdm import tqdm

    if form not in FORMATS:
        raise StudyDataError(f"--to: expected one of {', '.join(FORMATS)}, found {form!r}")
    reliability = assess_reliability(data, overrides)
    tables = {"participants": data.participants, "conditions": data.conditions,
              "sections": _sections(data), "trials": data.trials, "cr": data.cr,
              "omi": data.omi, "omi_sections": data.omi_stats, "pr": data.pr, "spr": data.spr,
              "reliability": reliability.table,
              "reliability_conditions": reliability.by_condition,
              "data_quality": data.quality, "recording_problems": data.problems}
    if raw:
        tables.update(raw_tables(data, progress))
    out = Path(out)
    with replaced_folder(out, MARKER, "export") as staging:
        for name, frame in tqdm(tables.items(), desc="writing tables", unit="table",
                                disable=not progress, leave=False):
            frame = _documented(name, frame)
            if form == "csv":
                frame.to_csv(table_path(staging, name, form), index=False)
            else:
                frame.to_parquet(table_path(staging, name, form), index=False)
        dictionary_frame().to_csv(staging / "data_dictionary.csv", index=False)
        shutil.copyfile(data.directory / PROTOCOL_FILE, staging / PROTOCOL_FILE)
    return sorted(p for p in out.iterdir() if not p.name.startswith("."))
