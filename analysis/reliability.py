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

``category`` is what Fig. 6.6 / 7.4 colour: ``included``, ``borderline`` (included from the
α borderline band by the inter-item correlation, from the inspection band, or by a manual
override) or ``excluded``.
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
    """

    table: pd.DataFrame
    by_condition: pd.DataFrame
    rules: object
    overrides: pd.DataFrame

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


def _condition_values(items: pd.DataFrame) -> tuple[float, float, int, str]:
    complete = items.dropna()
    try:
        alpha = cronbach_alpha(complete)
        r = mean_interitem_correlation(complete)
    except StatisticsInputError as error:
        return math.nan, math.nan, len(complete), str(error)
    return alpha, r, len(complete), ""


def _category(rules, decision, alpha: float) -> str:
    if not decision.included:
        return "excluded"
    if decision.needs_inspection or decision.reason.startswith("manual"):
        return "borderline"
    if rules.measure == "alpha" and alpha <= rules.alpha_min:
        return "borderline"
    return "included"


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
    cr = data.cr
    rows, per_condition = [], []
    for participant, own in cr.groupby("participant", sort=False):
        alphas, rs, used, notes, trials = [], [], 0, [], 0
        for condition, trial_rows in own.groupby("condition", sort=False):
            items = trial_rows.pivot_table(index="sample", columns="repetition", values="cr",
                                           dropna=False)
            trials += items.shape[1]
            if items.shape[1] < 2:
                note = f"{items.shape[1]} trial: no repeated trials to compare"
                alpha = r = math.nan
                samples = len(items)
            else:
                alpha, r, samples, note = _condition_values(items)
            if note:
                notes.append(f"{condition}: {note}")
            else:
                alphas.append(alpha)
                rs.append(r)
                used += 1
            per_condition.append({"participant": participant, "condition": condition,
                                  "trials": items.shape[1], "samples": samples, "alpha": alpha,
                                  "mean_interitem_r": r, "note": note})
        alpha = float(np.mean(alphas)) if alphas else math.nan
        r = float(np.mean(rs)) if rs else math.nan
        try:
            decision = decide_inclusion(rules, participant, alpha=alpha, interitem_r=r,
                                        pearson_r=r)
            reason = decision.reason
        except ValueError:
            decision = None
            reason = "reliability undefined: " + ("; ".join(notes) or "no CR trials")
        if notes and decision is not None:
            reason += " (not used: " + "; ".join(notes) + ")"
        included = decision is not None and decision.included
        rows.append({
            "participant": participant, "synthetic": bool(own["synthetic"].iloc[0]),
            "alpha": alpha, "mean_interitem_r": r, "included": included, "reason": reason,
            "category": "excluded" if decision is None else _category(rules, decision, alpha),
            "needs_inspection": bool(decision is not None and decision.needs_inspection),
            "measure": rules.measure, "conditions": used, "trials": trials})
    table = pd.DataFrame(rows, columns=["participant", "synthetic", "alpha", "mean_interitem_r",
                                        "included", "reason", "category", "needs_inspection",
                                        "measure", "conditions", "trials"])
    return Reliability(table, pd.DataFrame(per_condition), rules, override_frame)
