"""Inclusion rules for the analysis: which participants' continuous ratings are reliable enough.

The three experiments of the thesis decide differently (the protocol names which rule applies):

* ``alpha`` (ch. 6.6.1): included if Cronbach's α > ``alpha_min`` (0.7); a participant with α in
  the borderline range [0.65, 0.7] is included if the mean inter-item correlation lies in
  ``interitem_r_range`` [0.15, 0.50]; otherwise excluded.
* ``interitem_r`` (ch. 7.5.1): the mean inter-item (Pearson) correlation of the repeated trials,
  averaged over the conditions, must reach ``interitem_r_critical`` (0.15); values in
  ``interitem_r_inspect`` [0.15, 0.2) are included but flagged for visual inspection (the thesis
  inspected three such participants and kept them).
* ``pearson_r`` (ch. 8.7.1): the Pearson correlation between the two trials of a condition,
  averaged over the conditions, must reach ``pearson_r_critical`` (0.2).

Manual overrides (participant, include or exclude, reason) take precedence over the rule; they
are how the leader's visual inspection enters the analysis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MEASURES", "ExclusionRules", "InclusionDecision", "Override", "decide_inclusion"]

MEASURES = ("alpha", "interitem_r", "pearson_r")
"""Reliability measures a protocol can base its inclusion rule on."""


@dataclass(frozen=True)
class Override:
    """A manual inclusion decision that replaces the rule for one participant."""

    participant: str
    """Pseudonymous participant id."""
    include: bool
    """True to include, False to exclude regardless of the reliability value."""
    reason: str
    """Why (e.g. "visual inspection: consistent peaks in all trials"); reported with the result."""


@dataclass(frozen=True)
class ExclusionRules:
    """The protocol's inclusion rule (see the module docstring for the thesis' three rules)."""

    measure: str
    """Which reliability value decides: one of :data:`MEASURES`."""
    alpha_min: float | None = None
    """``alpha``: included when α is strictly greater than this (0.7, ch. 6.6.1)."""
    alpha_borderline: tuple[float, float] | None = None
    """``alpha``: closed α range decided by the mean inter-item correlation ([0.65, 0.7])."""
    interitem_r_range: tuple[float, float] | None = None
    """Accepted closed range of the mean inter-item correlation ([0.15, 0.50], ch. 6.6.1)."""
    interitem_r_critical: float | None = None
    """``interitem_r``: excluded below this mean inter-item correlation (0.15, ch. 7.5.1)."""
    interitem_r_inspect: tuple[float, float] | None = None
    """``interitem_r``: half-open range [lo, hi) flagged for visual inspection ([0.15, 0.2))."""
    pearson_r_critical: float | None = None
    """``pearson_r``: excluded below this mean Pearson correlation (0.2, ch. 8.7.1)."""
    overrides: tuple[Override, ...] = ()
    """Manual decisions, at most one per participant."""


@dataclass(frozen=True)
class InclusionDecision:
    """Whether one participant's ratings enter the analysis, and why."""

    participant: str
    included: bool
    reason: str
    needs_inspection: bool = False
    """True when the value fell into the inspection band and no override decided it."""


def _fmt(value: float) -> str:
    return f"{value:.3f}"


def decide_inclusion(
    rules: ExclusionRules,
    participant: str,
    *,
    alpha: float | None = None,
    interitem_r: float | None = None,
    pearson_r: float | None = None,
) -> InclusionDecision:
    """Apply the protocol's inclusion rule to one participant.

    Parameters
    ----------
    rules : ExclusionRules
        The protocol's rule.
    participant : str
        Pseudonymous participant id (matched against the overrides).
    alpha, interitem_r, pearson_r : float, optional
        The participant's Cronbach's α (eq. of ch. 6.6.1), mean inter-item correlation and mean
        Pearson correlation between repeated trials; the rule's measure must be given (and
        ``interitem_r`` too when the ``alpha`` rule meets a borderline α).

    Returns
    -------
    InclusionDecision
        ``included`` and a human-readable ``reason`` naming the value and threshold.

    Raises
    ------
    ValueError
        If the value the rule needs is missing or not finite.
    """
    for override in rules.overrides:
        if override.participant == participant:
            verdict = "included" if override.include else "excluded"
            return InclusionDecision(participant, override.include,
                                     f"manual: {verdict}: {override.reason}")

    def need(name: str, value: float | None) -> float:
        if value is None or not math.isfinite(value):
            raise ValueError(
                f"inclusion rule {rules.measure!r} for participant {participant!r}: expected a "
                f"finite {name}, found {value!r}"
            )
        return float(value)

    if rules.measure == "alpha":
        a = need("alpha", alpha)
        if a > rules.alpha_min:
            return InclusionDecision(participant, True, f"alpha {_fmt(a)} > {rules.alpha_min}")
        lo, hi = rules.alpha_borderline
        if lo <= a <= hi:
            r = need("interitem_r", interitem_r)
            r_lo, r_hi = rules.interitem_r_range
            inside = r_lo <= r <= r_hi
            relation = "in" if inside else "outside"
            return InclusionDecision(
                participant,
                inside,
                f"alpha {_fmt(a)} in borderline [{lo}, {hi}]; mean inter-item r {_fmt(r)} "
                f"{relation} [{r_lo}, {r_hi}]",
            )
        return InclusionDecision(participant, False, f"alpha {_fmt(a)} < {lo}")
    if rules.measure == "interitem_r":
        r = need("interitem_r", interitem_r)
        if r < rules.interitem_r_critical:
            return InclusionDecision(
                participant, False, f"mean inter-item r {_fmt(r)} < {rules.interitem_r_critical}"
            )
        lo, hi = rules.interitem_r_inspect or (math.inf, math.inf)
        if lo <= r < hi:
            return InclusionDecision(
                participant,
                True,
                f"mean inter-item r {_fmt(r)} in inspection band [{lo}, {hi}): included pending "
                "visual inspection (add an override to decide)",
                needs_inspection=True,
            )
        return InclusionDecision(
            participant, True, f"mean inter-item r {_fmt(r)} >= {rules.interitem_r_critical}"
        )
    r = need("pearson_r", pearson_r)
    if r < rules.pearson_r_critical:
        return InclusionDecision(
            participant, False, f"mean Pearson r {_fmt(r)} < {rules.pearson_r_critical}"
        )
    return InclusionDecision(participant, True,
                             f"mean Pearson r {_fmt(r)} >= {rules.pearson_r_critical}")
