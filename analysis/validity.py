"""Validity of the continuous and section-wise ratings against the post-hoc rating.

Thesis ch. 6.6.1, 7.5.1 (Table 7.2), 8.7.1, 8.7.2 (Table 8.5). Per participant a value is the
mean over the repetitions of a condition; correlations are Pearson's r over the included
participants (:func:`analysis.stats.pearson`, :func:`analysis.stats.validity_correlation`).
Rows of ``validity.csv`` (``kind``):

* ``max CR vs PR`` — per condition, the maximum of each trial's 5 Hz CR against the PR
  (Table 7.2, first row; [37]'s "linear relationship between the mean PR and the maximum
  value of the CR");
* ``max CR vs PR, differences`` — per pair of conditions, the z-transformed between-condition
  differences of the maximum CR and of the PR (ch. 6.6.1, Table 7.2 second row);
* ``CR at max mean CR vs PR, differences`` — as before with each participant's CR taken at
  the 5 Hz sample of the maximum of the condition's mean CR course (ch. 8.7.1);
* ``max SPR vs PR`` — per condition of an SPR block, the maximum of the section ratings of a
  drive against its PR (PR^II, ch. 8.7.2);
* ``CR vs SPR`` — per section and condition, the mean CR in the section (open loop) against
  the SPR of that section (closed loop) for the same MCA (Table 8.5);
* ``PR open vs PR closed`` — PR^I against PR^II of the same MCA (ch. 8.7.2).

Conditions of a CR block and an SPR block are paired by their MCA kind when each kind occurs
once in both blocks (ch. 8: MCA_FILT-open ↔ MCA_FILT-closed), otherwise by their position in
the blocks; sections are paired by id. A correlation that cannot be computed (fewer than 3
participants, a constant value) gives a row with ``r`` NaN and the reason in ``note``.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np
import pandas as pd

from analysis._measures import condition_matrix, mean_course, section_values, trial_values
from analysis.data.load import StudyData
from analysis.exceptions import StatisticsInputError
from analysis.stats import pearson, validity_correlation

__all__ = ["VALIDITY_COLUMNS", "matched_conditions", "validity"]

VALIDITY_COLUMNS = ("block", "kind", "measure", "condition", "conditions", "section",
                    "section_name", "r", "p", "n", "ci_low", "ci_high", "note")
"""Columns of validity.csv."""
_NOBODY = "no participant: none of the analysed participants is included"


def matched_conditions(data: StudyData, block_a: str, block_b: str) -> list[tuple[str, str]]:
    """Pairs of conditions of two blocks for the same MCA (see the module docstring)."""
    table = data.conditions
    a = table[table["block"] == block_a]
    b = table[table["block"] == block_b]
    if a["mca"].is_unique and b["mca"].is_unique and set(a["mca"]) == set(b["mca"]):
        by_kind = dict(zip(b["mca"], b["condition"], strict=True))
        return [(c, by_kind[m]) for c, m in zip(a["condition"], a["mca"], strict=True)]
    return list(zip(a["condition"], b["condition"], strict=False))


def _correlate(x: pd.Series, y: pd.Series, labels: dict) -> dict:
    both = pd.concat([x, y], axis=1).dropna()
    if not len(x):
        return {**labels, "r": np.nan, "p": np.nan, "n": 0, "note": _NOBODY}
    note = (f"{len(x) - len(both)} participants without both values left out"
            if len(both) < len(x) else "")
    try:
        result = pearson(both.iloc[:, 0], both.iloc[:, 1])
    except StatisticsInputError as error:
        return {**labels, "r": np.nan, "p": np.nan, "n": len(both), "note": str(error)}
    return {**labels, "r": result.r, "p": result.p, "n": result.n, "ci_low": result.ci_low,
            "ci_high": result.ci_high, "note": note}


def _difference_rows(cr: pd.DataFrame, pr: pd.DataFrame, labels: dict,
                     conditions: Sequence[str]) -> list[dict]:
    rows = []
    for a, b in combinations(conditions, 2):
        both = pd.concat([cr[a], cr[b], pr[a], pr[b]], axis=1).dropna()
        row = {**labels, "conditions": f"{a} - {b}", "n": len(both)}
        if not len(cr):
            rows.append({**row, "r": np.nan, "p": np.nan, "note": _NOBODY})
            continue
        try:
            result = validity_correlation(*(both.iloc[:, k] for k in range(4)))
        except StatisticsInputError as error:
            rows.append({**row, "r": np.nan, "p": np.nan, "note": str(error)})
            continue
        rows.append({**row, "r": result.r, "p": result.p, "ci_low": result.ci_low,
                     "ci_high": result.ci_high, "note": ""})
    return rows


def _at_peak(cr: pd.DataFrame, conditions: Sequence[str],
             participants: Sequence[str]) -> pd.DataFrame:
    columns = {}
    for c in conditions:
        course = mean_course(cr, c, participants)
        if course["mean"].notna().any():
            peak = int(course["sample"].iloc[int(np.nanargmax(course["mean"]))])
            own = cr[(cr["condition"] == c) & (cr["sample"] == peak)]
            columns[c] = own.groupby("participant")["cr"].mean()
        else:
            columns[c] = pd.Series(dtype=float)
    return pd.DataFrame(columns).reindex(index=list(participants), columns=list(conditions))


def validity(data: StudyData, participants: Sequence[str]) -> pd.DataFrame:
    """``validity.csv`` for the included participants (see the module docstring)."""
    rows: list[dict] = []
    cr_blocks, spr_blocks = data.blocks("CR"), data.blocks("SPR")
    for block in cr_blocks:
        conditions = data.block_conditions(block)
        cr = data.cr[(data.cr["block"] == block) & data.cr["participant"].isin(participants)]
        pr_frame = data.pr[data.pr["block"] == block]
        values = trial_values(cr)
        peak = condition_matrix(values, "max", conditions, participants)
        if block in data.blocks("PR"):
            pr = condition_matrix(pr_frame, "pr", conditions, participants)
            for c in conditions:
                rows.append(_correlate(peak[c], pr[c], {"block": block, "kind": "max CR vs PR",
                                                        "measure": "max CR; PR",
                                                        "condition": c}))
            rows += _difference_rows(peak, pr, {"block": block,
                                                "kind": "max CR vs PR, differences",
                                                "measure": "z(max CR difference); "
                                                           "z(PR difference)"}, conditions)
            rows += _difference_rows(_at_peak(cr, conditions, participants), pr,
                                     {"block": block,
                                      "kind": "CR at max mean CR vs PR, differences",
                                      "measure": "z(CR difference at the peak of the mean CR);"
                                                 " z(PR difference)"}, conditions)
        for other in spr_blocks:
            spr = data.spr[data.spr["block"] == other]
            by_section = section_values(cr)
            for a, b in matched_conditions(data, block, other):
                for section in sorted(spr["section"].unique()):
                    in_section = by_section[by_section["section"] == section]
                    x = condition_matrix(in_section, "mean", [a], participants)[a]
                    own = spr[spr["section"] == section]
                    y = condition_matrix(own, "spr", [b], participants)[b]
                    rows.append(_correlate(x, y, {
                        "block": f"{block} / {other}", "kind": "CR vs SPR",
                        "measure": "mean CR in section; SPR", "condition": f"{a} / {b}",
                        "section": int(section),
                        "section_name": data.section_name(other, int(section))}))
                if block in data.blocks("PR") and other in data.blocks("PR"):
                    x = condition_matrix(pr_frame, "pr", [a], participants)[a]
                    y = condition_matrix(data.pr[data.pr["block"] == other], "pr", [b],
                                         participants)[b]
                    rows.append(_correlate(x, y, {"block": f"{block} / {other}",
                                                  "kind": "PR open vs PR closed",
                                                  "measure": "PR; PR",
                                                  "condition": f"{a} / {b}"}))
    for block in spr_blocks:
        if block not in data.blocks("PR"):
            continue
        spr = data.spr[data.spr["block"] == block]
        peaks = spr.groupby(["participant", "condition", "trial"])["spr"].max().reset_index()
        pr = data.pr[data.pr["block"] == block]
        for c in data.block_conditions(block):
            x = condition_matrix(peaks, "spr", [c], participants)[c]
            y = condition_matrix(pr, "pr", [c], participants)[c]
            rows.append(_correlate(x, y, {"block": block, "kind": "max SPR vs PR",
                                          "measure": "max SPR; PR", "condition": c}))
    frame = pd.DataFrame(rows)
    for column in VALIDITY_COLUMNS:
        if column not in frame.columns:
            frame[column] = None
    return frame[list(VALIDITY_COLUMNS)]
