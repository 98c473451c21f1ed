"""PR and SPR of the analysed trials with their provenance (study.db first, then recording).

study.db is the store of record: each rating has who entered it and when, and a correction is
a new rating that replaces the previous one, so the current value of a correction chain
counts and ``corrections`` says how often it was corrected. The value the recording holds is
kept next to it (``recorded``), used when study.db has none (``source`` = recording), and a
difference between the two is noted for the data-quality section.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

__all__ = ["current_ratings", "rating_row", "ratings_frame"]


def current_ratings(study, person, attempts: Mapping[int, object],
                    kind: str) -> dict[tuple[int, int | None], dict]:
    """Return the current PR/SPR per (trial id, section) with provenance, from study.db."""
    records = [r for r in study.ratings(person.id, current_only=False) if r.kind == kind]
    replaced = {r.replaces for r in records if r.replaces is not None}
    by_id = {r.id: r for r in records}
    out = {}
    for r in records:
        if r.id in replaced or r.trial_id not in attempts:
            continue
        corrections, previous = 0, r.replaces
        while previous is not None and previous in by_id:
            corrections, previous = corrections + 1, by_id[previous].replaces
        out[(r.trial_id, r.section)] = {"value": r.value, "entered_by": r.entered_by,
                                        "wall_time": r.wall_time, "rating_id": r.id,
                                        "corrections": corrections}
    return out


_RATING_COLUMNS = ("participant", "synthetic", "block", "condition", "code", "repetition",
                   "trial", "source", "entered_by", "wall_time", "rating_id", "corrections",
                   "recorded")


def ratings_frame(rows: list[dict], value: str) -> pd.DataFrame:
    """Return the tidy PR (``value`` "pr") or SPR ("spr") frame of ``StudyData``."""
    columns = list(_RATING_COLUMNS[:7]) + ([value] if value == "pr" else
                                             ["section", "section_name", value])
    columns += list(_RATING_COLUMNS[7:])
    frame = pd.DataFrame(rows)
    if frame.empty:
        return pd.DataFrame({c: [] for c in columns})
    return frame[[c for c in columns if c in frame.columns]]


def rating_row(labels: dict, stored: dict | None, recorded: float | None, value: str, note,
                trial, section: int | None = None) -> dict:
    """One PR/SPR row: study.db's current value, else the recording's; notes what differs."""
    what = "PR" if section is None else f"SPR of section {section}"
    where = f"trial {trial.index} ({trial.condition} r{trial.repetition})"
    row = {**labels, value: np.nan, "source": "", "entered_by": "", "wall_time": "",
           "rating_id": None, "corrections": 0,
           "recorded": np.nan if recorded is None else float(recorded)}
    if stored is not None:
        row.update({value: stored["value"], "source": "study.db",
                    "entered_by": stored["entered_by"], "wall_time": stored["wall_time"],
                    "rating_id": stored["rating_id"], "corrections": stored["corrections"]})
        if stored["corrections"]:
            note("rating", f"{where}: {what} corrected {stored['corrections']} time(s); the "
                 f"current value {stored['value']:g} is used", labels["participant"],
                 trial.index)
        if recorded is not None and not np.isclose(recorded, stored["value"]):
            note("rating", f"{where}: {what} {stored['value']:g} in study.db but {recorded:g} "
                 "in the recording; study.db is used", labels["participant"], trial.index)
    elif recorded is not None:
        row.update({value: float(recorded), "source": "recording"})
        note("rating", f"{where}: {what} only in the recording ({recorded:g}); used",
             labels["participant"], trial.index)
    else:
        note("rating", f"{where}: no {what}; treated as missing", labels["participant"],
             trial.index)
    return row
