"""OMI tables of a study: rms per channel with τ_OMI, and OMI–PMI correlations by group.

* ``omi_rms.csv`` (Tables 6.2, 7.1): per block and condition the rms of the 100 Hz OMI
  ``y_V - y_S`` per channel over every analysed trial of the condition (pooled exactly from
  the per-trial sums of squares), and τ_OMI = (rms − rms_ref) / rms_ref [%] (eq. 6.3, 7.4,
  :func:`analysis.omi.relative_deviation`) relative to a reference condition. Default
  reference: the condition with the smallest OMI overall — the mean over channels of its rms
  relative to the channel's mean over conditions — as ch. 7.4 takes MCA_OFF ("the rms-values
  are smallest for MCA_OFF"); ``reference=`` chooses another (ch. 6.5 relates MCA_OPT to the
  benchmark MCA_BM). Beside each rms: ``rms_rest``, the rms of a simulator at rest on the
  same drives (``y_S = [0, 0, g, 0, 0, 0]``), ``perceived_rms`` and ``perceived_rms_rest``
  (through the vestibular models of eq. 5.10), and the time shares ``false_share`` and
  ``missing_share`` of false and missing cues (:mod:`mca_runtime.cue_scores`), pooled the same
  way.
* ``omi_pmi_corr.csv`` (Table 7.5): per block, condition, section group (the protocol's
  ``section_groups``, Table 7.6; every rated section its own group when the protocol has
  none) and channel, Pearson's r between the condition's mean |OMI| at 5 Hz (over the
  included participants' trials) and its mean CR course over the samples of the group's
  sections, and ε_OMI, the maximum |OMI| at 100 Hz over those sections and trials. The
  thesis estimates r "for each specific manoeuvre" and groups them; here r is computed over
  the pooled samples of a group (``scope`` ``group``) and, for reference, per section
  (``scope`` ``section``). The 5 Hz samples of both courses are strongly autocorrelated, so
  ``p`` is tested with the effective sample size ``n_effective``
  (:func:`analysis.stats.pearson_autocorrelated`, Pyper & Peterman 1998; ``p_method`` names
  it); ``p_independent`` is the p that treats the samples as independent, for comparison.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from analysis._measures import mean_course
from analysis.data.load import StudyData
from analysis.exceptions import StatisticsInputError, StudyDataError
from analysis.omi import CHANNEL_UNITS, relative_deviation
from analysis.stats import pearson_autocorrelated
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["OMI_PMI_COLUMNS", "OMI_RMS_COLUMNS", "default_reference", "omi_pmi_correlation",
           "omi_rms", "rms_by_condition"]

OMI_RMS_COLUMNS = ("block", "condition", "code", "channel", "unit", "rms", "reference",
                   "tau_percent", "trials", "samples", "rms_rest", "perceived_rms",
                   "perceived_rms_rest", "false_share", "missing_share")
_POOLED = {"rms_rest": ("physical_rest", True), "perceived_rms": ("perceived", True),
           "perceived_rms_rest": ("perceived_rest", True), "false_share": ("false", False),
           "missing_share": ("missing", False)}
"""Column → (summed cue term of ``omi_stats``, whether the column is the root of the mean)."""
OMI_PMI_COLUMNS = ("block", "condition", "code", "scope", "group", "sections", "channel",
                   "unit", "r", "p", "n", "n_effective", "p_independent", "p_method",
                   "max_abs_omi", "note")


def rms_by_condition(stats: pd.DataFrame, conditions: Sequence[str],
                     sections: Sequence[int] | None = None) -> pd.DataFrame:
    """RMS per condition (rows) and channel (columns) from per-trial sums of squares."""
    rows = stats if sections is None else stats[stats["section"].isin(list(sections))]
    sums = rows.groupby("condition")[[f"sumsq_{c}" for c in CUE_CHANNELS] + ["n"]].sum()
    sums = sums.reindex(list(conditions))
    table = pd.DataFrame(np.sqrt(sums[[f"sumsq_{c}" for c in CUE_CHANNELS]].to_numpy()
                                 / sums[["n"]].to_numpy()),
                         index=pd.Index(list(conditions), name="condition"),
                         columns=list(CUE_CHANNELS))
    return table


def default_reference(table: pd.DataFrame) -> str:
    """Return the condition with the smallest OMI overall (see the module docstring)."""
    relative = table / table.mean(axis=0)
    return str(relative.mean(axis=1).idxmin())


def omi_rms(data: StudyData, reference: Mapping[str, str] | str | None = None) -> pd.DataFrame:
    """``omi_rms.csv``: rms per block, condition and channel with τ_OMI [%].

    Parameters
    ----------
    reference : str or mapping block → str, optional
        Reference condition (of every block that has it, or per block).

    Raises
    ------
    StudyDataError
        If a named reference is not a condition of the block.
    """
    rows = []
    codes = data.codes()
    for block in data.protocol.blocks:
        stats = data.omi_stats[data.omi_stats["block"] == block.name]
        conditions = [c for c in data.block_conditions(block.name)
                      if c in set(stats["condition"])]
        if not conditions:
            continue
        table = rms_by_condition(stats, conditions)
        wanted = reference.get(block.name) if isinstance(reference, Mapping) else reference
        if wanted is not None and wanted not in conditions:
            if isinstance(reference, Mapping):
                raise StudyDataError(f"OMI reference {wanted!r}: not a condition of block "
                                     f"{block.name!r} ({', '.join(conditions)})")
            wanted = None
        ref = wanted or default_reference(table)
        tau = relative_deviation(table, ref) if len(conditions) > 1 else table.iloc[:0]
        counts = stats.groupby("condition").agg(trials=("trial", "nunique"), samples=("n", "sum"))
        pooled = stats.groupby("condition")[[f"{term}_{c}" for term, _ in _POOLED.values()
                                             for c in CUE_CHANNELS]].sum()
        for condition in conditions:
            for channel in CUE_CHANNELS:
                rows.append({
                    "block": block.name, "condition": condition, "code": codes[condition],
                    "channel": channel, "unit": CHANNEL_UNITS[channel],
                    "rms": float(table.loc[condition, channel]), "reference": ref,
                    "tau_percent": (float(tau.loc[condition, channel])
                                    if condition in tau.index else np.nan),
                    "trials": int(stats[stats["condition"] == condition]
                                  .groupby(["participant", "trial"]).ngroups),
                    "samples": int(counts.loc[condition, "samples"]),
                    **{column: _pooled(pooled, counts, condition, term, channel, root)
                       for column, (term, root) in _POOLED.items()}})
    return pd.DataFrame(rows, columns=list(OMI_RMS_COLUMNS))


def _pooled(sums: pd.DataFrame, counts: pd.DataFrame, condition: str, term: str, channel: str,
            root: bool) -> float:
    mean = float(sums.loc[condition, f"{term}_{channel}"]) / int(counts.loc[condition, "samples"])
    return float(np.sqrt(mean)) if root else mean


def _groups(data: StudyData, block: str) -> dict[str, tuple[int, ...]]:
    groups = dict(data.protocol.section_groups)
    if groups:
        return groups
    present = sorted(s for s in data.cr.loc[data.cr["block"] == block, "section"].unique() if s)
    return {data.section_name(block, s): (int(s),) for s in present}


def mean_abs_omi(data: StudyData, block: str, condition: str,
                 participants: Sequence[str]) -> pd.DataFrame:
    """Mean over the condition's trials of |OMI| at 5 Hz: columns sample, section, channels."""
    own = data.omi[(data.omi["block"] == block) & (data.omi["condition"] == condition)
                   & data.omi["participant"].isin(participants)]
    length = int(own.groupby(["participant", "trial"])["sample"].max().min()) + 1
    own = own[own["sample"] < length]
    means = own[["sample", *CUE_CHANNELS]].assign(**{c: own[c].abs() for c in CUE_CHANNELS})
    table = means.groupby("sample")[list(CUE_CHANNELS)].mean()
    table["section"] = own.drop_duplicates("sample").set_index("sample")["section"]
    return table.reset_index()


def omi_pmi_correlation(data: StudyData, participants: Sequence[str]) -> pd.DataFrame:
    """``omi_pmi_corr.csv`` for the included participants (see the module docstring)."""
    rows = []
    codes = data.codes()
    for block in data.blocks("CR"):
        groups = _groups(data, block)
        stats = data.omi_stats[(data.omi_stats["block"] == block)
                               & data.omi_stats["participant"].isin(participants)]
        for condition in data.block_conditions(block):
            course = mean_course(data.cr[data.cr["block"] == block], condition, participants)
            if course.empty:
                continue
            omi = mean_abs_omi(data, block, condition, participants)
            both = course.merge(omi.drop(columns="section"), on="sample")
            scopes = [("group", name, members) for name, members in groups.items()]
            scopes += [("section", next((g for g, m in groups.items() if s in m), ""), (s,))
                       for s in sorted({s for m in groups.values() for s in m})]
            own_stats = stats[stats["condition"] == condition]
            for scope, name, members in scopes:
                inside = both[both["section"].isin(members)]
                peak = own_stats[own_stats["section"].isin(members)]
                for channel in CUE_CHANNELS:
                    row = {"block": block, "condition": condition, "code": codes[condition],
                           "scope": scope, "group": name,
                           "sections": " ".join(str(s) for s in members), "channel": channel,
                           "unit": CHANNEL_UNITS[channel], "n": len(inside),
                           "max_abs_omi": (float(peak[f"maxabs_{channel}"].max())
                                           if len(peak) else np.nan), "note": ""}
                    try:
                        result = pearson_autocorrelated(inside[channel], inside["mean"])
                        row.update(r=result.r, p=result.p, n_effective=result.n_effective,
                                   p_independent=result.p_independent,
                                   p_method=result.p_method)
                    except StatisticsInputError as error:
                        row.update(r=np.nan, p=np.nan, note=str(error))
                    rows.append(row)
    return pd.DataFrame(rows, columns=list(OMI_PMI_COLUMNS))
