"""Tests between conditions: overall, per section, across repetitions; descriptives; SPR.

Thesis ch. 6.6.2-6.6.3, 7.5.2-7.5.3, 8.7.1-8.7.2. Every comparison uses
:func:`analysis.stats.compare_conditions` on a participants × conditions table: two
conditions → Lilliefors-selected paired t-test or Wilcoxon signed-rank test; three or more →
rm-ANOVA if Mauchly p > 0.05, else Friedman; Holm-corrected pairwise tests after a
significant omnibus test. Each row keeps the assumption checks that selected its test
(``normality_p``, ``sphericity_p``) and the ``reason``.

* **Overall** (``overall_tests.csv``): per block, the PR and the whole-trial mean CR of each
  participant (mean over repetitions) between the block's conditions (Fig. 6.8, 7.6, the
  overall tests of 6.6.2, 7.5.2, 8.7.1).
* **Sections** (``section_tests.csv``, ``section_means.csv``): the mean CR within each rated
  section between conditions (Tables 6.3, 7.3, 8.4) and, in SPR blocks, the SPR of each
  section.
* **Consistency** (``consistency_tests.csv``): per condition, its repetitions compared with
  each other (participants × repetitions; Tables 6.4, 7.4 per section, the PR per trial in
  ch. 6.6.2, 7.5.2, 8.7.1); no significant difference = consistent rating. With three or
  more repetitions the overall PR and CR are also tested without the first repetition
  (``kind`` ``subset``): ch. 6.6.2 found the four PR of MCA_OPT inconsistent
  (F(3, 84) = 4.33) and "the last three ratings ... do not change significantly"
  (F(2, 56) = 0.361), a learning effect of the first drive.
* **Family-wise correction**: the per-section tests of a block are a family (one test per
  section): ``p_family`` is Holm's adjustment of the omnibus p over the block's sections
  for one measure (between conditions), or over the sections of one condition
  (consistency), named in ``family``; ``p`` stays the uncorrected value of each test, as
  the thesis' tables give it.
* **Descriptives** (``descriptives.csv``): μ, σ, σ* (eq. 6.4-6.6) of the participant values
  per condition, overall and per repetition.
* **SPR** (``spr_summary.csv``): median, 25th/75th percentile, minimum and maximum of the
  participants' SPR per section and condition (Fig. 8.19).

Participants: those included by the reliability rule (all analysed ones in a study without
CR); a participant without a value for a test (missing trial) is left out of that test and
named in its ``excluded`` column. A test that cannot be computed (e.g. fewer than 4
participants, constant values) gives a row with test ``not run`` and the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis._measures import (
    condition_matrix,
    repetition_matrix,
    section_values,
    trial_values,
)
from analysis.data.load import StudyData
from analysis.exceptions import StatisticsInputError
from analysis.stats import compare_conditions, describe

__all__ = ["TEST_COLUMNS", "ConditionTests", "condition_tests", "test_rows"]

TEST_COLUMNS = (
    "block", "measure", "section", "section_name", "condition", "kind", "conditions", "codes",
    "test", "statistic_name", "statistic", "df", "df1", "df2", "p", "p_method",
    "effect_size_name", "effect_size", "effect_size_ci_low", "effect_size_ci_high", "n",
    "normality_p", "sphericity_w", "sphericity_p", "epsilon_gg", "epsilon_hf", "p_gg",
    "anova_F", "anova_df1", "anova_df2", "p_exact", "p_normal", "p_holm", "reject",
    "p_family", "family", "result", "excluded", "reason", "posthoc",
)
"""Columns of overall_tests.csv, section_tests.csv and consistency_tests.csv."""


@dataclass(frozen=True)
class ConditionTests:
    """The test tables (see the module docstring); each a tidy DataFrame."""

    overall: pd.DataFrame
    sections: pd.DataFrame
    section_means: pd.DataFrame
    consistency: pd.DataFrame
    descriptives: pd.DataFrame
    spr_summary: pd.DataFrame


def test_rows(matrix: pd.DataFrame, measure: str, labels: dict, codes: dict[str, str],
              alpha: float = 0.05) -> list[dict]:
    """Rows of one comparison: the omnibus test and any post-hoc pairs.

    Parameters
    ----------
    matrix : DataFrame
        Participants × conditions (or repetitions); NaN for a missing value.
    measure : str
        What is compared (``PR``, ``CR``, ``CR section 3``).
    labels : dict
        Extra columns (block, section, …).
    codes : dict
        Column name → blinded code (missing names are shown as they are).
    """
    columns = [str(c) for c in matrix.columns]
    named = {**labels, "measure": measure,
             "codes": " vs ".join(codes.get(c, c) for c in columns)}
    not_run = {**named, "kind": "omnibus", "conditions": " vs ".join(columns),
               "test": "not run", "n": int(matrix.notna().all(axis=1).sum())}
    if matrix.shape[0] == 0:
        return [{**not_run, "reason": "no participant to compare: none of the analysed "
                                      "participants is included"}]
    if not matrix.notna().to_numpy().any():
        return [{**not_run, "reason": f"no included participant has a {measure} value"}]
    try:
        comparison = compare_conditions(matrix, alpha=alpha, nan_policy="omit")
    except StatisticsInputError as error:
        return [{**not_run, "reason": str(error)}]
    rows = [{**named, "kind": "omnibus", **comparison.omnibus.to_row(measure),
             "posthoc": comparison.posthoc_reason}]
    for pair in comparison.posthoc:
        row = pair.to_row(measure)
        pair_codes = " vs ".join(codes.get(c, c) for c in pair.conditions)
        rows.append({**named, "kind": "post-hoc", **row, "codes": pair_codes})
    return rows


def _frame(rows: list[dict]) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    for column in TEST_COLUMNS:
        if column not in frame.columns:
            frame[column] = None
    return frame[list(TEST_COLUMNS)]


def _family_corrected(frame: pd.DataFrame, by: list[str], what: str) -> pd.DataFrame:
    """Holm-adjust the omnibus p of the per-section tests within each family (``by``)."""
    from statsmodels.stats.multitest import multipletests

    frame = frame.copy()
    omnibus = (frame["kind"] == "omnibus") & frame["section"].notna()
    tested = omnibus & pd.to_numeric(frame["p"], errors="coerce").notna()
    family = frame["measure"].str.replace(r" section \d+$", "", regex=True)
    keys = [frame[c].astype(str) for c in by] + [family]
    for _, index in frame[tested].groupby([k[tested] for k in keys]).groups.items():
        p = frame.loc[index, "p"].astype(float).to_numpy()
        frame.loc[index, "p_family"] = multipletests(p, method="holm")[1]
        first = frame.loc[index[0]]
        frame.loc[index, "family"] = (f"Holm over the {len(index)} sections tested for "
                                      f"{family[index[0]]} {what(first)}")
    return frame


def _consistency_rows(reps: pd.DataFrame, measure: str, labels: dict, codes: dict[str, str],
                      alpha: float) -> list[dict]:
    """All repetitions compared, and with three or more, the subset without the first."""
    rows = test_rows(reps, measure, labels, codes, alpha)
    if reps.shape[1] >= 3:
        later = reps.iloc[:, 1:]
        subset = test_rows(later, measure, labels, codes, alpha)
        for row in subset:
            row["kind"] = "subset" if row["kind"] == "omnibus" else "subset post-hoc"
            row["reason"] = (f"repetitions {later.columns[0]}-{later.columns[-1]} (without the "
                             f"first, ch. 6.6.2): {row.get('reason', '')}")
        rows += subset
    return rows


def _describe_rows(values: pd.Series, labels: dict) -> dict:
    finite = values.dropna().to_numpy(dtype=float)
    if not finite.size:
        return {**labels, "n": 0, "mean": np.nan, "sd": np.nan, "se": np.nan,
                "sd_sample": np.nan, "se_sample": np.nan}
    d = describe(finite)
    return {**labels, "n": d.n, "mean": d.mean, "sd": d.sd, "se": d.se,
            "sd_sample": d.sd_sample, "se_sample": d.se_sample}


def _descriptives(values: pd.DataFrame, column: str, measure: str, block: str,
                  conditions: Sequence[str], participants: Sequence[str]) -> list[dict]:
    matrix = condition_matrix(values, column, conditions, participants)
    rows = [_describe_rows(matrix[c], {"block": block, "measure": measure, "condition": c,
                                       "repetition": "all"}) for c in conditions]
    for c in conditions:
        reps = repetition_matrix(values, column, c, participants)
        rows += [_describe_rows(reps[r], {"block": block, "measure": measure, "condition": c,
                                          "repetition": r.removeprefix("r")}) for r in reps]
    return rows


def condition_tests(data: StudyData, participants: Sequence[str],
                    alpha: float = 0.05) -> ConditionTests:
    """All test tables of the study for the given (included) participants."""
    codes = data.codes()
    overall, sections, means, consistency, descriptives, spr_rows = [], [], [], [], [], []
    for block in data.protocol.blocks:
        conditions = data.block_conditions(block.name)
        cr = data.cr[(data.cr["block"] == block.name)
                     & data.cr["participant"].isin(participants)]
        pr = data.pr[(data.pr["block"] == block.name)
                     & data.pr["participant"].isin(participants)]
        base = {"block": block.name}
        if "PR" in block.ratings:
            matrix = condition_matrix(pr, "pr", conditions, participants)
            overall += test_rows(matrix, "PR", base, codes, alpha)
            descriptives += _descriptives(pr, "pr", "PR", block.name, conditions, participants)
            for c in conditions:
                reps = repetition_matrix(pr, "pr", c, participants)
                consistency += _consistency_rows(reps, "PR", {**base, "condition": c}, codes,
                                                 alpha)
        if "CR" in block.ratings:
            whole = trial_values(cr)
            overall += test_rows(condition_matrix(whole, "mean", conditions, participants),
                                 "CR", base, codes, alpha)
            descriptives += _descriptives(whole, "mean", "CR", block.name, conditions,
                                          participants)
            for c in conditions:
                reps = repetition_matrix(whole, "mean", c, participants)
                consistency += _consistency_rows(reps, "CR", {**base, "condition": c}, codes,
                                                 alpha)
            by_section = section_values(cr)
            for section in sorted(s for s in cr["section"].unique() if s > 0):
                name = data.section_name(block.name, section)
                labels = {**base, "section": int(section), "section_name": name}
                values = by_section[by_section["section"] == section]
                matrix = condition_matrix(values, "mean", conditions, participants)
                sections += test_rows(matrix, f"CR section {section}", labels, codes, alpha)
                means += [_describe_rows(matrix[c], {**labels, "measure": "CR",
                                                      "condition": c, "code": codes[c]})
                          for c in conditions]
                for c in conditions:
                    reps = repetition_matrix(values, "mean", c, participants)
                    consistency += test_rows(reps, f"CR section {section}",
                                             {**labels, "condition": c}, codes, alpha)
        if "SPR" in block.ratings:
            spr = data.spr[(data.spr["block"] == block.name)
                           & data.spr["participant"].isin(participants)]
            for section in block.sections:
                name = data.section_name(block.name, section)
                labels = {**base, "section": int(section), "section_name": name}
                own = spr[spr["section"] == section]
                matrix = condition_matrix(own, "spr", conditions, participants)
                sections += test_rows(matrix, f"SPR section {section}", labels, codes, alpha)
                for c in conditions:
                    values = matrix[c].dropna()
                    spr_rows.append({**labels, "condition": c, "code": codes[c],
                                     "n": int(values.size),
                                     **_quartiles(values.to_numpy(dtype=float))})
                    means.append(_describe_rows(matrix[c], {**labels, "measure": "SPR",
                                                            "condition": c, "code": codes[c]}))
    sections = _family_corrected(_frame(sections), ["block"],
                                 lambda row: f"in block {row['block']}")
    consistency = _family_corrected(_frame(consistency), ["block", "condition"],
                                    lambda row: f"of {row['condition']} in block {row['block']}")
    return ConditionTests(
        overall=_frame(overall), sections=sections,
        section_means=pd.DataFrame(means), consistency=consistency,
        descriptives=pd.DataFrame(descriptives),
        spr_summary=pd.DataFrame(spr_rows, columns=["block", "section", "section_name",
                                                    "condition", "code", "n", "median", "q25",
                                                    "q75", "min", "max"]))


def _quartiles(values: np.ndarray) -> dict[str, float]:
    if not values.size:
        return dict.fromkeys(("median", "q25", "q75", "min", "max"), np.nan)
    q25, median, q75 = np.percentile(values, [25, 50, 75])
    return {"median": float(median), "q25": float(q25), "q75": float(q75),
            "min": float(values.min()), "max": float(values.max())}
