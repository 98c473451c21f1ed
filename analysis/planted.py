"""Checks of an analysis against the planted truth of synthetic participants.

A synthetic participant's ``planted`` parameters (study.db) generate their ratings with the
structure of RM_M: R = MA_N(Σ w_i |OMI_i|) + C + noise at 5 Hz. The analysis does not use
them; this module compares its conclusions with them afterwards (``planted_checks.csv``,
printed by ``cuelab demo``):

* **planted PMI** of a condition: the noise-free planted rating MA_N(Σ w_i |O_i|) + C on the
  recorded 5 Hz OMI of every analysed trial of the condition, averaged over samples, trials
  and the included participants (effective parameters of :func:`analysis.rating_fits.
  planted_model`); the condition with the smallest planted PMI must rank best by the
  measured mean CR, PR and SPR of its block;
* every planted inconsistent rater must be excluded by the reliability rule, and every
  excluded participant must be a planted inconsistent or borderline rater (a borderline
  rater's reliability lies near the inclusion limit by design, so either decision is right
  for them; the detail lists how each was decided);
* the pooled fitted weights must be near the planted ones: contribution error (see
  :mod:`analysis.rating_fits`) at most :data:`WEIGHT_TOLERANCE`, and N within ±1 sample.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import signal

from analysis.data.load import StudyData
from analysis.rating_fits import planted_model
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["CHECK_COLUMNS", "WEIGHT_TOLERANCE", "planted_checks", "planted_pmi"]

WEIGHT_TOLERANCE = 0.15
"""Largest accepted contribution error of the pooled fitted weights (15 %). The fit sees the
rating as recorded, the planted model does not: the knob's end stops hold a rating at 0 or
10 (a few % of the samples in ``cuelab demo``), which biases least squares towards a larger
offset and smaller weights by several per cent."""
CHECK_COLUMNS = ("check", "block", "expected", "found", "passed", "detail")


def _planted(data: StudyData) -> dict[str, dict]:
    return {p: json.loads(text) for p, text in
            zip(data.participants["participant"], data.participants["planted"], strict=True)
            if text}


def planted_pmi(data: StudyData, participants: Sequence[str]) -> pd.DataFrame:
    """Planted mean PMI per block and condition (module docstring).

    Returns
    -------
    DataFrame
        block, condition, planted_pmi [points], participants.
    """
    planted = _planted(data)
    values: dict[tuple[str, str], dict[str, list[float]]] = {}
    omi = data.omi[data.omi["participant"].isin([p for p in participants if p in planted])]
    for (participant, block, condition, _trial), rows in omi.groupby(
            ["participant", "block", "condition", "trial"], sort=False):
        weights, window, offset = planted_model(planted[participant])
        o = np.abs(rows[list(CUE_CHANNELS)].to_numpy(dtype=float))
        o = np.where(np.isfinite(o), o, 0.0)
        rating = signal.lfilter(np.full(window, 1.0 / window), [1.0], o @ weights) + offset
        per = values.setdefault((block, condition), {})
        per.setdefault(participant, []).append(float(rating.mean()))
    rows = [{"block": b, "condition": c,
             "planted_pmi": float(np.mean([np.mean(v) for v in per.values()])),
             "participants": len(per)} for (b, c), per in values.items()]
    return pd.DataFrame(rows, columns=["block", "condition", "planted_pmi", "participants"])


def _best(values: pd.Series) -> str:
    return str(values.idxmin()) if values.notna().any() else ""


def planted_checks(data: StudyData, reliability, tests, fits,
                   participants: Sequence[str]) -> pd.DataFrame:
    """``planted_checks.csv``: each conclusion against the planted truth (empty if none)."""
    planted = _planted(data)
    if not planted:
        return pd.DataFrame(columns=list(CHECK_COLUMNS))
    rows = []
    pmi = planted_pmi(data, participants)
    described = tests.descriptives
    for block in data.protocol.blocks:
        truth = pmi[pmi["block"] == block.name].set_index("condition")["planted_pmi"]
        if truth.empty:
            continue
        expected = _best(truth)
        ranking = " < ".join(truth.sort_values().index)
        for measure in ("CR", "PR"):
            if measure not in block.ratings:
                continue
            means = described[(described["block"] == block.name)
                              & (described["measure"] == measure)
                              & (described["repetition"] == "all")].set_index("condition")["mean"]
            found = _best(means)
            rows.append({"check": f"best condition by {measure}", "block": block.name,
                         "expected": expected, "found": found, "passed": found == expected,
                         "detail": f"planted PMI {ranking}; measured mean {measure} "
                                   + ", ".join(f"{c} {v:.2f}" for c, v in means.items())})
        if "SPR" in block.ratings:
            spr = data.spr[(data.spr["block"] == block.name)
                           & data.spr["participant"].isin(participants)]
            means = spr.groupby("condition")["spr"].mean()
            found = _best(means)
            rows.append({"check": "best condition by SPR", "block": block.name,
                         "expected": expected, "found": found, "passed": found == expected,
                         "detail": f"planted PMI {ranking}; mean SPR "
                                   + ", ".join(f"{c} {v:.2f}" for c, v in means.items())})
    table = reliability.table
    if len(table):
        kind = {p: planted[p].get("kind", "consistent" if planted[p].get("consistent", True)
                                  else "inconsistent")
                for p in table["participant"] if p in planted}
        inconsistent = sorted(p for p, k in kind.items() if k == "inconsistent")
        borderline = sorted(p for p, k in kind.items() if k == "borderline")
        excluded = sorted(table.loc[~table["included"], "participant"])
        decided = table.set_index("participant")
        rows.append({"check": "inconsistent raters excluded", "block": "",
                     "expected": " ".join(inconsistent) or "none",
                     "found": " ".join(excluded) or "none",
                     "passed": set(inconsistent) <= set(excluded) <= set(inconsistent)
                     | set(borderline),
                     "detail": f"{len(table)} participants rated by CR; planted borderline: "
                               + (", ".join(f"{p} ({decided.loc[p, 'category']}, r "
                                            f"{decided.loc[p, 'mean_interitem_r']:.2f})"
                                            for p in borderline) or "none")})
    pooled = fits.planted
    if len(pooled):
        pooled = pooled[pooled["participant"] == "pooled"]
        for block, own in pooled.groupby("block", sort=False):
            own = own.set_index("quantity")
            error = float(own.loc["contribution_error", "fitted"])
            rows.append({"check": "pooled weights near planted", "block": block,
                         "expected": f"contribution error <= {WEIGHT_TOLERANCE:.0%}",
                         "found": f"{error:.1%}", "passed": error <= WEIGHT_TOLERANCE,
                         "detail": "; ".join(
                             f"{q[2:]} {own.loc[q, 'planted']:.3g} -> {own.loc[q, 'fitted']:.3g}"
                             for q in own.index if q.startswith("w_"))})
            n_planted, n_fitted = int(own.loc["N", "planted"]), int(own.loc["N", "fitted"])
            rows.append({"check": "pooled moving-average length N", "block": block,
                         "expected": f"{n_planted} ± 1", "found": str(n_fitted),
                         "passed": abs(n_fitted - n_planted) <= 1,
                         "detail": "grid search over N = 1 … N_max (0.2 s samples)"})
    return pd.DataFrame(rows, columns=list(CHECK_COLUMNS))
