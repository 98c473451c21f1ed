"""Per-participant measures from the tidy CR frame, shared by the study-level analyses.

* a participant's value of a condition is the mean over its repetitions (missing trials are
  simply absent; a participant without any trial of a condition has NaN there);
* the mean CR course of a condition is the mean over participants of each participant's
  mean over repetitions, per 5 Hz sample, with the standard error σ* of eq. 6.6 (σ with
  divisor N, eq. 6.5); courses are cut to the shortest trial of the condition.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd

__all__ = ["condition_matrix", "mean_course", "repetition_matrix", "section_values",
           "trial_values"]


def trial_values(cr: pd.DataFrame, section: int | None = None) -> pd.DataFrame:
    """Mean and maximum CR of every trial (within one section if given).

    Returns
    -------
    DataFrame
        participant, block, condition, repetition, trial, mean, max.
    """
    rows = cr if section is None else cr[cr["section"] == section]
    grouped = rows.groupby(["participant", "block", "condition", "repetition", "trial"],
                           sort=False)["cr"]
    return grouped.agg(mean="mean", max="max").reset_index()


def section_values(cr: pd.DataFrame) -> pd.DataFrame:
    """Mean CR of every trial in every section (``trial_values`` per section, in one pass).

    Columns: participant, block, condition, repetition, trial, section, mean.
    """
    grouped = cr.groupby(["participant", "block", "condition", "repetition", "trial",
                          "section"], sort=False)["cr"]
    return grouped.mean().rename("mean").reset_index()


def condition_matrix(values: pd.DataFrame, column: str, conditions: Sequence[str],
                     participants: Sequence[str]) -> pd.DataFrame:
    """Participants × conditions of ``column`` averaged over repetitions (NaN: no trial)."""
    table = values.groupby(["participant", "condition"])[column].mean().unstack("condition")
    return table.reindex(index=list(participants), columns=list(conditions))


def repetition_matrix(values: pd.DataFrame, column: str, condition: str,
                      participants: Sequence[str]) -> pd.DataFrame:
    """Participants × repetitions (``r1``, ``r2``, …) of ``column`` for one condition."""
    own = values[values["condition"] == condition]
    table = own.groupby(["participant", "repetition"])[column].mean().unstack("repetition")
    table = table.reindex(index=list(participants))
    table.columns = [f"r{int(r)}" for r in table.columns]
    return table


def mean_course(cr: pd.DataFrame, condition: str, participants: Sequence[str],
                column: str = "cr") -> pd.DataFrame:
    """Mean course of a condition over participants with σ* (eq. 6.6).

    Returns
    -------
    DataFrame
        sample, t, section, mean, se, n (participants contributing to the sample).
    """
    own = cr[(cr["condition"] == condition) & cr["participant"].isin(participants)]
    if own.empty:
        return pd.DataFrame(columns=["sample", "t", "section", "mean", "se", "n"])
    length = int(own.groupby(["participant", "trial"])["sample"].max().min()) + 1
    own = own[own["sample"] < length]
    per_person = own.groupby(["participant", "sample"])[column].mean().unstack("sample")
    values = per_person.to_numpy(dtype=float)
    n = np.sum(np.isfinite(values), axis=0)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # a sample without any value: NaN
        mean = np.nanmean(values, axis=0)
        se = np.nanstd(values, axis=0) / np.sqrt(n)
    first = own.drop_duplicates("sample").set_index("sample").sort_index()
    return pd.DataFrame({"sample": np.arange(length), "t": first["t"].to_numpy()[:length],
                         "section": first["section"].to_numpy()[:length], "mean": mean,
                         "se": se, "n": n})
