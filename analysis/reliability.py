"""Reliability of each participant's continuous rating and the inclusion decision.

Thesis ch. 6.6.1, 7.5.1, 8.7.1: for one participant the repeated trials of a condition are
the *items* and the 5 Hz samples of the CR are the *cases*. Per condition this module
computes Cronbach's α (:func:`analysis.stats.cronbach_alpha`) and the mean inter-item
correlation (:func:`analysis.stats.mean_interitem_correlation`, the mean of the side
diagonals of the trials' correlation matrix); the participant's value of each is the average
over the conditions ("the average of the mean correlation values of the three independent
variables", ch. 7.5.1 — applied to α in the same way; the thesis does not say how ch. 6
combined its two conditions). With two trials per condition the mean inter-item correlation
is the Pearson correlation of ch. 8.7.1.

The protocol's inclusion rule (:mod:`study.protocol.exclusion`: ``alpha``, ``interitem_r`` or
``pearson_r``) decides, with manual overrides first; its reason is kept. Overrides come from
the protocol or are given to the analysis (the leader's visual inspection happens after the
data are in, when the frozen protocol can no longer change); both are listed with their
source. Samples where a trial has no valid CR value are left out of that condition
(listwise), and so are trials beyond the shortest one's length.

What cannot be computed is said, never silently dropped:

* a trial without any valid CR sample is left out of its condition (named in ``note``); the
  condition still counts with its other trials if at least two remain;
* a constant trial makes the inter-item correlation undefined (its r with any other trial is
  0/0) but not α, which is kept: the participant's α is the mean over the conditions where
  α is defined, the mean inter-item r the mean over those where r is defined;
* ``conditions`` counts the conditions the deciding measure rests on, ``conditions_planned``
  those the protocol gives the participant; when they differ, ``note`` says so ("inclusion
  rests on 2 of 3 conditions") with every reason;
* a protocol without repeated trials (one repetition of every CR condition) cannot measure
  reliability at all: then every participant is included, ``category`` ``not assessed``,
  and :attr:`Reliability.note` says why (the report shows it) — excluding everyone for a
  property the design cannot measure would empty the analysis without a word.

``category`` is what Fig. 6.6 / 7.4 colour: ``included``, ``borderline`` (included from the
α borderline band by the inter-item correlation, from the inspection band, or by a manual
override), ``excluded`` or ``not assessed``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from analysis.data.load import StudyData
from analysis.exceptions import StatisticsInputError, StudyDataError
from analysis.stats import cronbach_alpha, mean_interitem_correlation

__all__ = ["Reliability", "assess_reliability", "merge_overrides", "parse_override"]


@dataclass(frozen=True)
class Reliability:
    """Reliability and inclusion of every participant with CR trials.

    Attributes
    ----------
    table : DataFrame
        ``reliability.csv``: participant, synthetic, alpha, mean_interitem_r, included,
        reason, category, needs_inspection, measure, conditions (used), trials.
    by_condition : DataFrame
        participant, condition, trials, samples, alpha, mean_interitem_r, note.
    rules : study.protocol.exclusion.ExclusionRules
        The rule applied (with every override).
    overrides : DataFrame
        participant, include, reason, source (protocol or analysis).
    note : str
        What limits the reliability check as a whole (empty when nothing does).
    """

    table: pd.DataFrame
    by_condition: pd.DataFrame
    rules: object
    overrides: pd.DataFrame
    note: str = ""

    @property
    def included(self) -> list[str]:
        """Participants whose ratings enter the analysis."""
        return list(self.table.loc[self.table["included"], "participant"])


def parse_override(text: str):
    """Parse ``PARTICIPANT:include|exclude:REASON`` into an exclusion ``Override``."""
    from study.protocol.exclusion import Override

    parts = text.split(":", 2)
    if len(parts) != 3 or parts[1] not in ("include", "exclude") or not parts[2].strip():
        raise StudyDataError(f"override {text!r}: expected PARTICIPANT:include|exclude:REASON, "
                             "e.g. P05:include:visual inspection, consistent peaks")
    return Override(parts[0].strip(), parts[1] == "include", parts[2].strip())


def merge_overrides(rules, extra: Sequence) -> tuple[object, pd.DataFrame]:
    """Add the analysis' overrides to the protocol's; one per participant.

    Raises
    ------
    StudyDataError
        If a participant has two overrides.
    """
    rows = [{"participant": o.participant, "include": o.include, "reason": o.reason,
             "source": "protocol"} for o in rules.overrides]
    rows += [{"participant": o.participant, "include": o.include, "reason": o.reason,
              "source": "analysis"} for o in extra]
    seen: dict[str, str] = {}
    for row in rows:
        if row["participant"] in seen:
            raise StudyDataError(f"override for participant {row['participant']}: given twice "
                                 f"({seen[row['participant']]} and {row['source']}); keep one")
        seen[row["participant"]] = row["source"]
    frame = pd.DataFrame(rows, columns=["participant", "include", "reason", "source"])
    return replace(rules, overrides=tuple(rules.overrides) + tuple(extra)), frame


def _condition_values(items: pd.DataFrame) -> dict:
    """α, mean inter-item r, samples and the notes of one condition (trials as columns)."""
    notes = [f"r{int(r)}: no valid CR sample, left out" for r in items.columns
             if not items[r].notna().any()]
    items = items.loc[:, items.notna().any()]
    values = {"trials": items.shape[1], "alpha": math.nan, "mean_interitem_r": math.nan}
    if items.shape[1] < 2:
        notes.append(f"{items.shape[1]} trial with valid CR: no repeated trials to compare")
        return {**values, "samples": len(items.dropna()), "note": "; ".join(notes)}
    complete = items.dropna()
    complete.columns = [f"r{int(r)}" for r in complete.columns]
    for key, statistic in (("alpha", cronbach_alpha),
                           ("mean_interitem_r", mean_interitem_correlation)):
        try:
            values[key] = statistic(complete)
        except StatisticsInputError as error:
            name = "α" if key == "alpha" else "r"
            notes.append(f"{name} undefined: {str(error).split(': ', 1)[-1]}")
    return {**values, "samples": len(complete), "note": "; ".join(notes)}


def _category(rules, decision, alpha: float) -> str:
    if not decision.included:
        return "excluded"
    if decision.needs_inspection or decision.reason.startswith("manual"):
        return "borderline"
    if rules.measure == "alpha" and alpha <= rules.alpha_min:
        return "borderline"
    return "included"


_COLUMNS = ["participant", "synthetic", "alpha", "mean_interitem_r", "included", "reason",
            "category", "needs_inspection", "measure", "conditions", "conditions_planned",
            "trials", "note"]


def _mean(rows: list[dict], key: str) -> tuple[float, int]:
    values = [row[key] for row in rows if math.isfinite(row[key])]
    return (float(np.mean(values)) if values else math.nan), len(values)


def assess_reliability(data: StudyData, overrides: Sequence = ()) -> Reliability:
    """Reliability and inclusion decision of every analysed participant with CR trials.

    Parameters
    ----------
    data : StudyData
    overrides : sequence of study.protocol.exclusion.Override
        Decisions added by the analysis (``cuelab analyze --override``).
    """
    from study.protocol.exclusion import decide_inclusion

    rules, override_frame = merge_overrides(data.protocol.exclusion, overrides)
    cr_blocks = [b for b in data.protocol.blocks if "CR" in b.ratings]
    planned = list(dict.fromkeys(c for b in cr_blocks for c in b.conditions))
    assessable = any(b.repetitions >= 2 for b in cr_blocks)
    note = "" if assessable or not cr_blocks else (
        "reliability not assessable: the protocol rates every CR condition once (no repeated "
        "trials to compare), so every participant is included without a reliability check")
    rows, per_condition = [], []
    for participant, own in data.cr.groupby("participant", sort=False):
        conditions = []
        for condition, trial_rows in own.groupby("condition", sort=False):
            items = trial_rows.pivot_table(index="sample", columns="repetition", values="cr",
                                           dropna=False)
            conditions.append({"participant": participant, "condition": condition,
                               **_condition_values(items)})
        per_condition += conditions
        alpha, with_alpha = _mean(conditions, "alpha")
        r, with_r = _mean(conditions, "mean_interitem_r")
        used = with_alpha if rules.measure == "alpha" else with_r
        notes = [f"{c['condition']}: {c['note']}" for c in conditions if c["note"]]
        missing = [c for c in planned if c not in {row["condition"] for row in conditions}]
        notes += [f"{c}: no CR trial" for c in missing]
        row = {"participant": participant, "synthetic": bool(own["synthetic"].iloc[0]),
               "alpha": alpha, "mean_interitem_r": r, "measure": rules.measure,
               "conditions": used, "conditions_planned": len(planned),
               "trials": sum(c["trials"] for c in conditions), "needs_inspection": False}
        if not assessable:
            rows.append({**row, "included": True, "reason": note, "category": "not assessed",
                         "note": ""})
            continue
        rests = (f"inclusion rests on {used} of {len(planned)} conditions"
                 if used < len(planned) else "")
        row["note"] = "; ".join(filter(None, [rests, *notes]))
        try:
            decision = decide_inclusion(rules, participant, alpha=alpha, interitem_r=r,
                                        pearson_r=r)
        except ValueError:
            rows.append({**row, "included": False, "category": "excluded",
                         "reason": "reliability undefined: " + ("; ".join(notes)
                                                                or "no CR trials")})
            continue
        rows.append({**row, "included": decision.included, "reason": decision.reason,
                     "category": _category(rules, decision, alpha),
                     "needs_inspection": decision.needs_inspection})
    return Reliability(pd.DataFrame(rows, columns=_COLUMNS),
                       pd.DataFrame(per_condition, columns=["participant", "condition", "trials",
                                                            "samples", "alpha",
                                                            "mean_interitem_r", "note"]),
                       rules, override_frame, note)
