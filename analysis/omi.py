"""Objective motion incongruence (OMI) metrics (thesis ch. 4.4, 5.8, 6.5, 7.4, 7.5.4).

An OMI is the physical difference between the vehicle reference ``y_V`` and the simulator
cues ``y_S`` at the cockpit reference point, per cue channel (Table 4.1, ch. 6.5)::

    OMI = y_V - y_S,      channels f_x, f_y, f_z [m/s²], ω_x, ω_y, ω_z [rad/s]

with the unscaled vehicle reference (Table 4.1 compares the MCAs "to the unscaled reference
motions"). Every array here is time-first with the six channels in the order
:data:`CUE_CHANNELS` (the order of eq. 2.43); sections are integer ids per sample (1-based as in
Table 6.1; 0 = outside any rated section). Functions take plain arrays and return numpy
arrays or pandas DataFrames laid out like the thesis tables (rows = MCA/condition, columns =
channels); :func:`to_tidy` turns any of them into one row per value for CSV files.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from analysis.exceptions import AnalysisInputError
from mca_runtime.cue_scores import perceived_cues as scored_perception
from mca_runtime.motion import CUE_CHANNELS
from mca_runtime.vestibular.dynamics import Start
from mca_runtime.vestibular.models import (
    MPC_OTOLITH,
    MPC_SEMICIRCULAR,
    PerceptionThresholds,
    VestibularModel,
)

__all__ = [
    "CHANNEL_UNITS",
    "THESIS_SECTION_GROUPS",
    "cue_channels",
    "max_omi_by_group",
    "max_omi_table",
    "omi",
    "perceived_cues",
    "perceived_omi",
    "relative_deviation",
    "rms",
    "rms_table",
    "scale_sign_errors",
    "section_rms",
    "section_rms_table",
    "signed_error",
    "to_tidy",
]

"""Cue channels in the order of every (N, 6) array: specific force, then angular velocity."""
CHANNEL_UNITS: Mapping[str, str] = MappingProxyType(
    {c: ("m/s²" if c.startswith("f_") else "rad/s") for c in CUE_CHANNELS}
)
"""Unit of each channel."""
THESIS_SECTION_GROUPS: Mapping[str, tuple[int, ...]] = MappingProxyType({
    "group 1": (1, 5, 10),    # long. acc.: acceleration, sharp hilltop 1, deceleration
    "group 2": (3, 6, 7, 8),  # lat. acc./yaw: roundabout, sharp turn 1, S-curves, sharp turn 2
})
"""Section groups of Table 7.6 for the ten sections of Table 6.1 (thesis-urban)."""


def _cues(value: ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 2 or array.shape[1] != len(CUE_CHANNELS):
        raise AnalysisInputError(
            f"{name}: expected an array of shape (N, 6) with channels {', '.join(CUE_CHANNELS)}, "
            f"got shape {array.shape}"
        )
    if array.shape[0] == 0:
        raise AnalysisInputError(f"{name}: expected at least one sample, got none")
    if not np.all(np.isfinite(array)):
        row, col = np.argwhere(~np.isfinite(array))[0]
        raise AnalysisInputError(f"{name}: non-finite {CUE_CHANNELS[col]} at sample {row}")
    return array


def _sections(value: ArrayLike, n: int, name: str) -> np.ndarray:
    ids = np.asarray(value)
    if ids.shape != (n,):
        raise AnalysisInputError(f"{name}: expected {n} section ids, got shape {ids.shape}")
    if not np.issubdtype(ids.dtype, np.number) or np.any(ids != np.round(ids)):
        raise AnalysisInputError(f"{name}: section ids must be integers")
    return ids.astype(np.int64)


def cue_channels(f: ArrayLike, omega: ArrayLike) -> np.ndarray:
    """Stack specific force (N, 3) [m/s²] and angular velocity (N, 3) [rad/s] into (N, 6)."""
    f, omega = np.asarray(f, dtype=float), np.asarray(omega, dtype=float)
    if f.ndim != 2 or f.shape[1] != 3 or omega.shape != f.shape:
        raise AnalysisInputError(
            f"f, omega: expected two arrays of shape (N, 3), got {f.shape} and {omega.shape}"
        )
    return np.hstack([f, omega])


def _pair(y_vehicle: ArrayLike, y_simulator: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    y_v, y_s = _cues(y_vehicle, "y_vehicle"), _cues(y_simulator, "y_simulator")
    if y_v.shape != y_s.shape:
        raise AnalysisInputError(
            f"y_simulator: expected {y_v.shape[0]} samples like y_vehicle, got {y_s.shape[0]}"
        )
    return y_v, y_s


def omi(y_vehicle: ArrayLike, y_simulator: ArrayLike) -> np.ndarray:
    """OMI time series ``y_V - y_S`` (ch. 6.5, Table 4.1).

    Parameters
    ----------
    y_vehicle : array_like, shape (N, 6)
        Unscaled vehicle reference at the driver's head, channels :data:`CUE_CHANNELS`.
    y_simulator : array_like, shape (N, 6)
        Simulator cues at the CRP, same sampling.

    Returns
    -------
    numpy.ndarray
        Shape (N, 6) [m/s², rad/s].
    """
    y_v, y_s = _pair(y_vehicle, y_simulator)
    return y_v - y_s


def perceived_cues(
    y: ArrayLike,
    dt: float,
    *,
    semicircular: VestibularModel = MPC_SEMICIRCULAR,
    otolith: VestibularModel = MPC_OTOLITH,
    start: Start = "zero",
) -> np.ndarray:
    """Cues as perceived through the vestibular models (default eq. 5.10), shape (N, 6).

    Specific force goes through ``otolith``, angular velocity through ``semicircular``
    (:func:`mca_runtime.cue_scores.perceived_cues` on checked input; ``dt`` is the sample
    time [s]; the scores of :mod:`mca_runtime.cue_scores` start ``"steady"``).
    """
    return scored_perception(_cues(y, "y"), dt, semicircular=semicircular, otolith=otolith,
                             start=start)


def perceived_omi(
    y_vehicle: ArrayLike,
    y_simulator: ArrayLike,
    dt: float,
    *,
    semicircular: VestibularModel = MPC_SEMICIRCULAR,
    otolith: VestibularModel = MPC_OTOLITH,
    start: Start = "zero",
) -> np.ndarray:
    """Perceived OMI ``ŷ_V - ŷ_S``: both signals filtered by the vestibular models first.

    The models are linear, so with the same start this equals filtering :func:`omi`.
    Optional: the thesis tables use the physical OMI.
    """
    y_v, y_s = _pair(y_vehicle, y_simulator)
    kwargs = {"semicircular": semicircular, "otolith": otolith, "start": start}
    return perceived_cues(y_v, dt, **kwargs) - perceived_cues(y_s, dt, **kwargs)


def rms(omi_series: ArrayLike) -> np.ndarray:
    """Root mean square per channel over all samples, shape (6,) [m/s², rad/s]."""
    x = _cues(omi_series, "omi")
    return np.sqrt(np.mean(x**2, axis=0))


def section_rms(omi_series: ArrayLike, sections: ArrayLike) -> pd.DataFrame:
    """RMS per channel within each section id present (rows sorted by id, incl. 0).

    Returns
    -------
    pandas.DataFrame
        Index ``section``, columns :data:`CUE_CHANNELS`.
    """
    x = _cues(omi_series, "omi")
    ids = _sections(sections, x.shape[0], "sections")
    frame = pd.DataFrame(x**2, columns=list(CUE_CHANNELS))
    table = np.sqrt(frame.groupby(ids).mean())
    table.index.name = "section"
    return table


def _keyed(mapping: Mapping[str, ArrayLike], name: str) -> Mapping[str, ArrayLike]:
    if not isinstance(mapping, Mapping) or not mapping:
        raise AnalysisInputError(
            f"{name}: expected a non-empty mapping condition → array, got {type(mapping).__name__}"
        )
    return mapping


def rms_table(omis: Mapping[str, ArrayLike]) -> pd.DataFrame:
    """RMS of the OMI per condition in the form of Tables 4.1, 6.2, 7.1.

    Parameters
    ----------
    omis : mapping str → array_like (N_c, 6)
        OMI series per MCA/condition (concatenate trials to pool them).

    Returns
    -------
    pandas.DataFrame
        Index ``condition`` (mapping order), columns :data:`CUE_CHANNELS`.
    """
    omis = _keyed(omis, "omis")
    table = pd.DataFrame([rms(omis[c]) for c in omis], index=list(omis), columns=list(CUE_CHANNELS))
    table.index.name = "condition"
    return table


def section_rms_table(
    omis: Mapping[str, ArrayLike], sections: Mapping[str, ArrayLike]
) -> pd.DataFrame:
    """Per-section RMS per condition; index (``condition``, ``section``), columns channels."""
    omis = _keyed(omis, "omis")
    missing = [c for c in omis if c not in sections]
    if missing:
        raise AnalysisInputError(f"sections: no section ids for condition(s) {missing}")
    parts = {c: section_rms(omis[c], sections[c]) for c in omis}
    return pd.concat(parts, names=["condition", "section"])


def relative_deviation(table: pd.DataFrame, reference: str) -> pd.DataFrame:
    """Relative deviation τ_OMI of each condition's RMS from a reference (eq. 6.3, 7.4) [%].

    ``τ = (rms_k - rms_ref) / rms_ref · 100`` per channel; eq. 6.3 uses MCA_BM as reference
    (τ of MCA_OPT), eq. 7.4 uses MCA_OFF (τ of MCA_MPC and MCA_BM).

    Parameters
    ----------
    table : pandas.DataFrame
        Output of :func:`rms_table` (one row per condition).
    reference : str
        Row label of the reference condition.

    Returns
    -------
    pandas.DataFrame
        One row per other condition, same columns, values in percent.
    """
    if reference not in table.index:
        raise AnalysisInputError(
            f"reference: condition {reference!r} not in the table (have {list(table.index)})"
        )
    ref = table.loc[reference]
    if np.any(ref.to_numpy() <= 0):
        zero = list(ref.index[ref.to_numpy() <= 0])
        raise AnalysisInputError(f"reference {reference!r}: rms must be > 0, is 0 for {zero}")
    return (table.drop(index=reference) - ref) / ref * 100.0


def signed_error(y_vehicle: ArrayLike, y_simulator: ArrayLike) -> np.ndarray:
    """Signed cue error e_ξ of eq. 5.70: ``sgn(y_S) · sgn(y_V) · |y_S - y_V|``.

    Negative where vehicle and simulator cues have opposite signs (sign error), positive
    otherwise (scaling error). ``sgn(0)`` is defined so that a zero signal has no sign to
    oppose: the product of the signs counts as +1 whenever either cue is 0, so a missing cue
    (y_S = 0) or a false cue (y_V = 0) is a scaling error of full size, never a sign error
    (with numpy's ``sign(0) = 0`` such errors would vanish). Apply it to physical or, as in
    ch. 5.8, to perceived cues (:func:`perceived_cues`).

    Returns
    -------
    numpy.ndarray
        Shape (N, 6), units of the channels.
    """
    y_v, y_s = _pair(y_vehicle, y_simulator)
    sign = np.where(y_v * y_s < 0, -1.0, 1.0)
    return sign * np.abs(y_s - y_v)


def scale_sign_errors(
    error: ArrayLike, thresholds: PerceptionThresholds | None = None
) -> pd.DataFrame:
    """Sum the scaling and sign errors into E_ξ,scale and E_ξ,sign (eq. 5.74, 5.75) [%].

    ``E_scale = 100 · Σ_{e>0} e / (k_end τ)``, ``E_sign = 100 · Σ_{e<0} e / (k_end τ)`` with
    k_end the number of samples and τ the perception threshold of the channel (0.17 m/s²,
    3 °/s by default). The text before eq. 5.74 writes τ_semi = 3 °/s²; everywhere else
    (ch. 2.7.2, Table 2.4, Fig. 5.8) the semicircular threshold is 3 °/s on the angular
    velocity, which is also the only unit consistent with e_ξ of ω, so 3 °/s is used.

    Parameters
    ----------
    error : array_like, shape (N, 6)
        Signed error of :func:`signed_error`.
    thresholds : PerceptionThresholds, optional
        Default ``PerceptionThresholds()``.

    Returns
    -------
    pandas.DataFrame
        Rows ``E_scale`` (≥ 0) and ``E_sign`` (≤ 0), columns :data:`CUE_CHANNELS`.
    """
    e = _cues(error, "error")
    tau = (thresholds or PerceptionThresholds()).as_vector()
    scale = np.where(e > 0, e, 0.0).sum(axis=0) / (e.shape[0] * tau) * 100.0
    sign = np.where(e < 0, e, 0.0).sum(axis=0) / (e.shape[0] * tau) * 100.0
    return pd.DataFrame([scale, sign], index=pd.Index(["E_scale", "E_sign"], name="error"),
                        columns=list(CUE_CHANNELS))


def max_omi_by_group(
    omi_series: ArrayLike,
    sections: ArrayLike,
    groups: Mapping[str, tuple[int, ...]] = THESIS_SECTION_GROUPS,
) -> pd.DataFrame:
    """Maximum |OMI| per channel over the samples of each section group (Table 7.5 ε_OMI).

    Parameters
    ----------
    omi_series : array_like, shape (N, 6)
    sections : array_like, shape (N,)
        Section id of each sample.
    groups : mapping str → sequence of int
        Group name → section ids (default Table 7.6).

    Returns
    -------
    pandas.DataFrame
        Index ``group`` (mapping order), columns :data:`CUE_CHANNELS`.
    """
    x = _cues(omi_series, "omi")
    ids = _sections(sections, x.shape[0], "sections")
    rows = {}
    for group, members in groups.items():
        mask = np.isin(ids, list(members))
        if not mask.any():
            raise AnalysisInputError(
                f"groups: group {group!r} (sections {list(members)}) has no samples; "
                f"section ids present: {sorted(set(ids.tolist()))}"
            )
        rows[group] = np.max(np.abs(x[mask]), axis=0)
    table = pd.DataFrame.from_dict(rows, orient="index", columns=list(CUE_CHANNELS))
    table.index.name = "group"
    return table


def max_omi_table(
    omis: Mapping[str, ArrayLike],
    sections: Mapping[str, ArrayLike],
    groups: Mapping[str, tuple[int, ...]] = THESIS_SECTION_GROUPS,
) -> pd.DataFrame:
    """:func:`max_omi_by_group` per condition; index (``group``, ``condition``) as Table 7.5."""
    omis = _keyed(omis, "omis")
    missing = [c for c in omis if c not in sections]
    if missing:
        raise AnalysisInputError(f"sections: no section ids for condition(s) {missing}")
    parts = {c: max_omi_by_group(omis[c], sections[c], groups) for c in omis}
    index = pd.MultiIndex.from_product([list(groups), list(omis)], names=["group", "condition"])
    return pd.DataFrame([parts[c].loc[g].to_numpy() for g, c in index], index=index,
                        columns=list(CUE_CHANNELS))


def to_tidy(table: pd.DataFrame, value_name: str = "rms") -> pd.DataFrame:
    """One row per (index labels…, channel) with its unit and value, for CSV output.

    Parameters
    ----------
    table : pandas.DataFrame
        Any table of this module (columns :data:`CUE_CHANNELS`).
    value_name : str
        Name of the value column, e.g. ``"rms"``, ``"tau_percent"``, ``"max_abs"``.
    """
    if list(table.columns) != list(CUE_CHANNELS):
        raise AnalysisInputError(
            f"table: expected columns {list(CUE_CHANNELS)}, got {list(table.columns)}"
        )
    long = table.rename_axis(columns="channel").stack().rename(value_name).reset_index()
    long.insert(long.columns.get_loc(value_name), "unit", long["channel"].map(CHANNEL_UNITS))
    return long
