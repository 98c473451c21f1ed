"""The rating model RM_M fitted to a study (thesis ch. 6.4.4, 6.6.4, Tables 6.5-6.6, Fig. 6.9).

For every CR block, with the included participants (:mod:`analysis.rating_model` does the
fitting: exact NNLS for each N, grid search N = 1…N_max at 0.2 s):

* ``RM_M,<condition>``: fitted on the condition's mean CR course and its mean |OMI| (ch.
  6.6.4 fits "the mean ratings for all participants"); ``RM_M,pooled``: on the mean courses
  of all conditions together; each model is then applied to every condition's data — the
  model fit and cross-check of Table 6.6 with r_RM — together with RM_C (Table 6.5);
* ``RM_M,<participant>``: fitted on one participant's trials (every CR trial a series);
* ``RM_M,trials``: fitted on every included participant's trials, and its
  leave-one-participant-out validation (refit without each participant, rms on the one left
  out).

Every fitted model's row carries its diagnostics (condition number, confounded channels, N
at the grid edge, N identifiable; :class:`analysis.rating_model.FitDiagnostics`) and, for
the models of several participants, participant-bootstrap intervals of the weights and N
(``w_<channel>_ci_low/high``, ``N_ci_low/high``; :func:`analysis.rating_model.
bootstrap_weights`): for ``RM_M,<condition>`` from the included participants' trials of
that condition (in open loop every trial of a condition has the same OMI, so the fit on the
mean course is the fit on its trials), for ``RM_M,pooled`` and ``RM_M,trials`` from all
their trials.

Scale: ratings in points of the 0-10 scale (weights in points per m/s² or rad/s, rms in
points; ``rms_normalised`` = rms / 10 is the scale of Table 6.6, whose ratings were divided by
the maximum rating 10). RM_C's published weights (Table 6.5) fit normalised ratings, so they
are applied as RM_C × 10. The offset C is a choice (``offset``): ``free`` by default, because
a rater's resting level is rarely 0 (ch. 6.6.4 fixed C = 0; [37] found C = 0.087).

5 Hz samples without a CR value are filled for the fit: gaps inside a trial linearly, a gap
at the start with the first value; samples after the last value are dropped (the moving
average then still sees the OMI in order). ``filled`` counts them.

Synthetic participants (``planted_vs_fitted.csv``): the planted weights, N and C against the
fitted ones, per participant and pooled (the mean of the included participants' planted
values against ``RM_M,trials``). An inconsistent or borderline rater's effective planted
weights are ``signal_fraction`` times the weights and their offset includes
``(1 - signal_fraction)`` times the wander mean; the drive-to-drive variation of the rating
has mean one and leaves the expected rating unchanged (:mod:`study.synthetic.participant`).
Besides the relative error of each weight, ``contribution_error`` is
‖(w_fit − w_planted) · rms|OMI|‖ / ‖w_planted · rms|OMI|‖ over the channels: the error in
rating points the weights make on this study's OMI (a weight on a channel with tiny OMI is
not identifiable, and does not matter).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis._measures import mean_course
from analysis.data.load import StudyData
from analysis.omi_report import mean_abs_omi
from analysis.rating_model import (
    DEFAULT_N_MAX,
    RM_C,
    RatedSeries,
    RatingModel,
    bootstrap_weights,
    cross_check,
    fit_rating_model,
    leave_one_participant_out,
    minimum_samples,
)
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["RM_C_POINTS", "RatingFits", "fit_study_models", "planted_model"]

RM_C_POINTS = RatingModel(tuple(10.0 * w for w in RM_C.weights), RM_C.window,
                          10.0 * RM_C.offset, "RM_C (Table 6.5, x10 for the 0-10 scale)")
"""RM_C with its weights and offset scaled from normalised ratings to the 0-10 scale."""
SCALE_MAX = 10.0
_WEIGHT_COLUMNS = [f"w_{c}" for c in CUE_CHANNELS]


@dataclass(frozen=True)
class RatingFits:
    """The fitted models of the study.

    Attributes
    ----------
    table : DataFrame
        ``rating_model.csv``: block, model, kind, data, N, C, w_f_x … w_omega_z, rms,
        rms_normalised, r_rm_percent, rms_left_out, n_samples, n_series, filled, offset_mode.
    courses : DataFrame
        For Fig. 6.9: block, condition, model, sample, t, rating (measured mean CR or the
        model's prediction on that condition's mean |OMI|).
    planted : DataFrame
        ``planted_vs_fitted.csv`` (empty without synthetic participants).
    """

    table: pd.DataFrame
    courses: pd.DataFrame
    planted: pd.DataFrame


def _filled(rating: np.ndarray) -> tuple[np.ndarray, int]:
    finite = np.isfinite(rating)
    if not finite.any():
        return rating[:0], 0
    last = int(np.flatnonzero(finite)[-1]) + 1
    rating = rating[:last]
    finite = finite[:last]
    index = np.arange(last)
    filled = np.interp(index, index[finite], rating[finite])
    return filled, int((~finite).sum())


def _series(rating: np.ndarray, omi: np.ndarray, participant: str,
            condition: str) -> tuple[RatedSeries | None, int]:
    values, filled = _filled(np.asarray(rating, dtype=float))
    if not values.size:
        return None, 0
    omi = np.asarray(omi, dtype=float)[: values.size]
    omi = np.where(np.isfinite(omi), omi, 0.0)
    return RatedSeries(omi, values, participant, condition), filled


def _trial_series(data: StudyData, block: str, participants: Sequence[str]):
    cr = data.cr[(data.cr["block"] == block) & data.cr["participant"].isin(participants)]
    omi = data.omi[data.omi["block"] == block].set_index(["participant", "trial", "sample"])
    series, filled = [], 0
    for (participant, trial), rows in cr.groupby(["participant", "trial"], sort=False):
        own = omi.loc[(participant, trial)].reindex(rows["sample"])
        item, n = _series(rows["cr"].to_numpy(), own[list(CUE_CHANNELS)].to_numpy(), participant,
                          str(rows["condition"].iloc[0]))
        if item is not None:
            series.append(item)
            filled += n
    return series, filled


def _row(block: str, key: str, kind: str, data_key: str, model: RatingModel, rms: float,
         n_samples: int, n_series: int, filled: int, offset: str, **extra) -> dict:
    return {"block": block, "model": key, "kind": kind, "data": data_key, "N": model.window,
            "C": model.offset, **dict(zip(_WEIGHT_COLUMNS, model.weights, strict=True)),
            "rms": rms, "rms_normalised": rms / SCALE_MAX, "n_samples": n_samples,
            "n_series": n_series, "filled": filled, "offset_mode": offset, **extra}


def _refused(block: str, model: str, kind: str, data_key: str, n_samples: int,
             need: int) -> dict:
    """Return the row of a model not fitted for too few samples (the refusal, stated)."""
    return {"block": block, "model": model, "kind": kind, "data": data_key,
            "n_samples": n_samples,
            "diagnostics": f"not fitted: {n_samples} samples, a fit needs at least {need}"}


def planted_model(planted: dict) -> tuple[np.ndarray, int, float]:
    """Effective planted (weights, N, C) of a synthetic participant (module docstring)."""
    share = float(planted.get("signal_fraction", 1.0))
    weights = share * np.asarray(planted["weights"], dtype=float)
    offset = float(planted.get("offset", 0.0))
    if share < 1.0:
        offset += (1.0 - share) * float(planted.get("wander_mean", 0.0))
    return weights, int(planted["window"]), offset


def _planted_rows(block: str, who: str, weights: np.ndarray, window: int, offset: float,
                  fit: RatingModel, scale: np.ndarray, extra: dict) -> list[dict]:
    rows = []
    fitted = np.asarray(fit.weights)
    for channel, planted, found in zip(CUE_CHANNELS, weights, fitted, strict=True):
        rows.append({"block": block, "participant": who, **extra, "quantity": f"w_{channel}",
                     "planted": planted, "fitted": found, "error": found - planted,
                     "relative_error": (found - planted) / planted if planted else np.nan})
    rows.append({"block": block, "participant": who, **extra, "quantity": "N",
                 "planted": window, "fitted": fit.window, "error": fit.window - window,
                 "relative_error": (fit.window - window) / window})
    rows.append({"block": block, "participant": who, **extra, "quantity": "C",
                 "planted": offset, "fitted": fit.offset, "error": fit.offset - offset,
                 "relative_error": np.nan})
    denominator = np.linalg.norm(weights * scale)
    rows.append({"block": block, "participant": who, **extra,
                 "quantity": "contribution_error", "planted": 0.0,
                 "fitted": float(np.linalg.norm((fitted - weights) * scale) / denominator)
                 if denominator else np.nan, "error": np.nan, "relative_error": np.nan})
    return rows


def fit_study_models(data: StudyData, participants: Sequence[str], *,
                     n_max: int = DEFAULT_N_MAX, offset: str = "free",
                     progress: bool = False) -> RatingFits:
    """Fit RM_M to every CR block of the study (see the module docstring)."""
    from tqdm import tqdm

    rows, courses, planted_rows = [], [], []
    planted = {p: json.loads(text) for p, text in
               zip(data.participants["participant"], data.participants["planted"], strict=True)
               if text}
    blocks = data.blocks("CR")
    bar = tqdm(total=len(blocks) * (len(participants) * 2 + 2), desc="rating model",
               unit="fit", disable=not progress, leave=False)
    for block in blocks:
        mean_data, mean_filled, times = {}, {}, {}
        for condition in data.block_conditions(block):
            course = mean_course(data.cr[data.cr["block"] == block], condition, participants)
            if course.empty:
                continue
            omi = mean_abs_omi(data, block, condition, participants)
            item, filled = _series(course["mean"].to_numpy(),
                                   omi[list(CUE_CHANNELS)].to_numpy(), "mean", condition)
            if item is not None:
                mean_data[condition], mean_filled[condition] = item, filled
                times[condition] = course["t"].to_numpy()[: item.rating.size]
                courses.append(pd.DataFrame({"block": block, "condition": condition,
                                             "model": "measured", "sample": course["sample"],
                                             "t": course["t"], "rating": course["mean"]}))
        need = minimum_samples(offset, n_max > 1)
        for condition in [c for c, item in mean_data.items() if item.rating.size < need]:
            rows.append(_refused(block, f"RM_M,{condition}", "fit", f"mean CR {condition}",
                                 mean_data.pop(condition).rating.size, need))
        if not mean_data:
            continue
        rated = list(dict.fromkeys(data.cr.loc[data.cr["block"] == block, "participant"]))
        every, _ = _trial_series(data, block, rated)
        series = [s for s in every if s.participant in set(participants)]

        def intervals(items: list[RatedSeries]) -> dict:
            if len({s.participant for s in items}) < 2:
                return {}
            return bootstrap_weights(items, n_max=n_max, offset=offset).to_row()

        models, extras = {}, {}
        for condition, item in mean_data.items():
            fit = fit_rating_model(item, n_max=n_max, offset=offset, name=f"RM_M,{condition}")
            models[condition] = fit.model
            extras[condition] = {**fit.diagnostics.to_row(), **intervals(
                [s for s in series if s.condition == condition])}
        fit = fit_rating_model(list(mean_data.values()), n_max=n_max, offset=offset,
                               name="RM_M,pooled")
        models["pooled"] = fit.model
        everyone = intervals(series)
        extras["pooled"] = {**fit.diagnostics.to_row(), **everyone}
        models["RM_C"] = RM_C_POINTS
        check = cross_check(models, mean_data)
        relative = check.relative()
        bar.update(2)
        for key, model in models.items():
            kind = "baseline" if key == "RM_C" else ("pooled" if key == "pooled" else None)
            for condition, item in mean_data.items():
                own = kind or ("fit" if key == condition else "cross-check")
                rows.append(_row(block, model.name, own, f"mean CR {condition}", model,
                                 float(check.rms.loc[key, condition]), item.rating.size, 1,
                                 mean_filled[condition], offset,
                                 r_rm_percent=float(relative.loc[key, condition]),
                                 **extras.get(key, {})))
                courses.append(pd.DataFrame({
                    "block": block, "condition": condition, "model": model.name,
                    "sample": np.arange(item.rating.size), "t": times[condition],
                    "rating": model.predict(item.omi)}))
        filled = sum(_filled(s.rating)[1] for s in series)
        by_person: dict[str, list[RatedSeries]] = {}
        for item in every:
            by_person.setdefault(item.participant, []).append(item)
        scale = np.sqrt(np.mean(np.concatenate([s.omi for s in series]) ** 2, axis=0))
        for participant, items in by_person.items():
            size = sum(s.rating.size for s in items)
            if size < need:
                rows.append(_refused(block, f"RM_M,{participant}", "participant", participant,
                                     size, need))
                continue
            fit = fit_rating_model(items, n_max=n_max, offset=offset,
                                   name=f"RM_M,{participant}")
            rows.append(_row(block, fit.model.name, "participant", participant, fit.model,
                             fit.rms, fit.n_samples, fit.n_series, 0, offset,
                             **fit.diagnostics.to_row()))
            if participant in planted:
                w, n, c = planted_model(planted[participant])
                planted_rows += _planted_rows(block, participant, w, n, c, fit.model, scale,
                                              {"consistent": planted[participant].get(
                                                  "consistent", True),
                                               "included": participant in participants})
            bar.update()
        pooled = fit_rating_model(series, n_max=n_max, offset=offset, name="RM_M,trials")
        rows.append(_row(block, pooled.model.name, "trials", "all trials", pooled.model,
                         pooled.rms, pooled.n_samples, pooled.n_series, filled, offset,
                         **pooled.diagnostics.to_row(), **everyone))
        pooled_people = [p for p in by_person if p in participants]
        known = [planted_model(planted[p]) for p in pooled_people if p in planted]
        if known and len(known) == len(pooled_people):
            planted_rows += _planted_rows(
                block, "pooled", np.mean([k[0] for k in known], axis=0),
                round(np.mean([k[1] for k in known])), float(np.mean([k[2] for k in known])),
                pooled.model, scale, {"consistent": all(planted[p].get("consistent", True)
                                                        for p in pooled_people),
                                      "included": True})
        if len(pooled_people) >= 2:
            folds = leave_one_participant_out(series, n_max=n_max, offset=offset)
            for fold in folds.folds:
                rows.append(_row(block, f"RM_M,trials without {fold.participant}",
                                 "leave-one-out", fold.participant, fold.fit.model,
                                 fold.fit.rms, fold.fit.n_samples, fold.fit.n_series, 0, offset,
                                 rms_left_out=fold.rms_left_out))
                bar.update()
    bar.close()
    return RatingFits(pd.DataFrame(rows),
                      pd.concat(courses, ignore_index=True) if courses else pd.DataFrame(),
                      pd.DataFrame(planted_rows))
