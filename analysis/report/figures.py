"""Figures of the study report (matplotlib, Agg backend; PNG for the page, SVG and PDF for a paper).

One function per figure of the thesis; each takes the analysis tables, draws one figure,
writes it into ``folder`` as ``NAME.png``, ``NAME.svg`` and ``NAME.pdf`` and returns the PNG's
file name. Ratings on the 0-10 scale are drawn on a fixed 0-10 axis (PR, which may exceed
10, from 0 to at least 10), so figures of different blocks and studies compare; legends sit
outside the axes, never over the traces:

* :func:`reliability_figure` — α and mean inter-item r per participant, coloured by the
  inclusion decision (Fig. 6.6, 7.4, 8.15);
* :func:`mean_cr_figure` — mean CR course with the standard-error band per condition,
  dashed section dividers, the mean PR as dashed horizontal lines (Fig. 6.7, 7.5, 8.16);
* :func:`pr_figure` — mean PR overall and per repetition with σ* (Fig. 6.8, 7.6, 8.17);
* :func:`spr_figure` — SPR box plots per section and condition, whiskers at minimum and
  maximum (Fig. 8.19);
* :func:`omi_figure` — rms OMI per channel and condition (Tables 6.2, 7.1 as bars);
* :func:`rating_model_figure` — measured mean CR with the model fit and the cross-checks
  (Fig. 6.9);
* :func:`planted_figure` — fitted against planted weights (synthetic participants).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.omi import CHANNEL_UNITS
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["mean_cr_figure", "omi_figure", "planted_figure", "pr_figure",
           "rating_model_figure", "reliability_figure", "spr_figure"]

CATEGORY_COLOURS = {"included": "#2a9d3f", "borderline": "#f08c00", "excluded": "#d62828"}
DPI = 110


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; no display needed
    import matplotlib.pyplot as plt

    return plt


def _subplots(*args, **kwargs):
    return _pyplot().subplots(*args, layout="constrained", **kwargs)


FORMATS = ("png", "svg", "pdf")
"""Every figure is written in these formats (PNG shown in index.html)."""
SCALE = (0.0, 10.0)
"""The rating scale's axis range [points]."""


def _save(fig, folder: Path, name: str) -> str:
    stem = name.removesuffix(".png")
    for extension in FORMATS:
        fig.savefig(folder / f"{stem}.{extension}", dpi=DPI)
    _pyplot().close(fig)
    return f"{stem}.png"


def _legend(ax, **kwargs) -> None:
    """Put the legend to the right of the axes (constrained layout makes room for it)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8,
              **kwargs)


def reliability_figure(table: pd.DataFrame, rules, folder: Path) -> str:
    """α and mean inter-item r per participant (Fig. 6.6 / 7.4), colour = decision."""
    fig, axes = _subplots(1, 2, figsize=(11, 3.8))
    x = np.arange(len(table))
    for ax, column, label in ((axes[0], "alpha", "Cronbach's α"),
                              (axes[1], "mean_interitem_r", "mean inter-item r")):
        for category, colour in CATEGORY_COLOURS.items():
            mask = (table["category"] == category).to_numpy()
            ax.scatter(x[mask], table[column].to_numpy(dtype=float)[mask], color=colour,
                       label=category, zorder=3)
        ax.set_xticks(x, table["participant"], rotation=90, fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    lines = {"alpha": [rules.alpha_min, *(rules.alpha_borderline or ())],
             "interitem_r": [rules.interitem_r_critical, *(rules.interitem_r_inspect or ())],
             "pearson_r": [rules.pearson_r_critical]}.get(rules.measure, [])
    target = axes[0] if rules.measure == "alpha" else axes[1]
    for value in lines:
        if value is not None:
            target.axhline(value, color="grey", linestyle="--", linewidth=0.8)
    if rules.measure == "alpha" and rules.interitem_r_range:
        for value in rules.interitem_r_range:
            axes[1].axhline(value, color="grey", linestyle=":", linewidth=0.8)
    _legend(axes[1])
    fig.suptitle(f"Reliability per participant (rule: {rules.measure})")
    return _save(fig, folder, "reliability.png")


def _section_edges(course: pd.DataFrame) -> list[tuple[float, int]]:
    ids = course["section"].to_numpy()
    t = course["t"].to_numpy()
    change = np.flatnonzero(np.diff(ids) != 0) + 1
    first = [(float(t[0]), int(ids[0]))] if ids.size and ids[0] else []
    return first + [(float(t[k]), int(ids[k])) for k in change]


def mean_cr_figure(block: str, courses: dict[str, pd.DataFrame], pr_means: dict[str, float],
                   codes: dict[str, str], folder: Path) -> str:
    """Mean CR with σ* band per condition, section dividers and mean PR (Fig. 6.7 / 7.5)."""
    plt = _pyplot()
    fig, ax = _subplots(figsize=(11, 4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (condition, course) in enumerate(courses.items()):
        colour = colours[k % len(colours)]
        t, mean, se = (course[c].to_numpy(dtype=float) for c in ("t", "mean", "se"))
        ax.plot(t, mean, color=colour, label=f"{condition} ({codes[condition]}) CR")
        ax.fill_between(t, mean - se, mean + se, color=colour, alpha=0.25, linewidth=0)
        if condition in pr_means and np.isfinite(pr_means[condition]):
            ax.axhline(pr_means[condition], color=colour, linestyle="--", linewidth=1,
                       label=f"{condition} mean PR")
    first = next(iter(courses.values()))
    for t, section in _section_edges(first):
        ax.axvline(t, color="grey", linestyle="--", linewidth=0.6)
        if section:
            ax.text(t, 1.0, str(section), transform=ax.get_xaxis_transform(), fontsize=7,
                    va="bottom", ha="left", color="grey")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rating [0-10]")
    ax.set_ylim(*SCALE)
    ax.set_title(f"Mean CR with standard error, block {block} (numbers: section ids)",
                 pad=14)
    _legend(ax)
    ax.grid(alpha=0.3)
    return _save(fig, folder, f"mean_cr_{block}.png")


def pr_figure(block: str, descriptives: pd.DataFrame, conditions: Sequence[str],
              codes: dict[str, str], folder: Path) -> str:
    """Mean PR with σ* overall and per repetition (Fig. 6.8 / 7.6)."""
    own = descriptives[(descriptives["block"] == block) & (descriptives["measure"] == "PR")]
    groups = ["all", *sorted({r for r in own["repetition"] if r != "all"}, key=int)]
    fig, ax = _subplots(figsize=(7, 3.8))
    width = 0.8 / max(len(conditions), 1)
    for k, condition in enumerate(conditions):
        rows = own[own["condition"] == condition].set_index("repetition").reindex(groups)
        x = np.arange(len(groups)) + (k - (len(conditions) - 1) / 2) * width
        ax.errorbar(x, rows["mean"], yerr=rows["se"], fmt="o", capsize=3,
                    label=f"{condition} ({codes[condition]})")
    ax.set_xticks(np.arange(len(groups)), ["overall" if g == "all" else f"trial {g}"
                                            for g in groups])
    ax.set_ylabel("PR (mean ± σ*)")
    ax.set_ylim(0.0, max(SCALE[1], float(np.nanmax((own["mean"] + own["se"]).to_numpy(
        dtype=float), initial=0.0)) * 1.05))
    ax.set_title(f"Post-hoc rating, block {block}")
    _legend(ax)
    ax.grid(alpha=0.3)
    return _save(fig, folder, f"pr_{block}.png")


def spr_figure(block: str, spr: pd.DataFrame, sections: Sequence[int],
               names: dict[int, str], conditions: Sequence[str], folder: Path) -> str:
    """SPR box plots per section (median, quartiles, min-max whiskers; Fig. 8.19)."""
    plt = _pyplot()
    fig, ax = _subplots(figsize=(11, 4))
    width = 0.8 / max(len(conditions), 1)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, condition in enumerate(conditions):
        own = spr[spr["condition"] == condition]
        values = [own.loc[own["section"] == s, "value"].dropna().to_numpy() for s in sections]
        x = np.arange(len(sections)) + (k - (len(conditions) - 1) / 2) * width
        parts = ax.boxplot(values, positions=x, widths=width * 0.9, whis=(0, 100),
                           patch_artist=True, manage_ticks=False,
                           medianprops={"color": "black"})
        for box in parts["boxes"]:
            box.set_facecolor(colours[k % len(colours)])
            box.set_alpha(0.6)
        ax.plot([], [], color=colours[k % len(colours)], linewidth=6, alpha=0.6,
                label=condition)
    ax.set_xticks(np.arange(len(sections)), [names.get(s, str(s)) for s in sections],
                  rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("SPR [0-10]")
    ax.set_ylim(*SCALE)
    ax.set_title(f"Section-wise post-hoc rating, block {block}")
    _legend(ax)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, folder, f"spr_{block}.png")


def omi_figure(block: str, rms: pd.DataFrame, folder: Path) -> str:
    """RMS OMI per channel and condition (Tables 6.2 / 7.1 as grouped bars)."""
    own = rms[rms["block"] == block]
    conditions = list(dict.fromkeys(own["condition"]))
    fig, axes = _subplots(1, 2, figsize=(10, 3.5))
    width = 0.8 / max(len(conditions), 1)
    for ax, channels in ((axes[0], CUE_CHANNELS[:3]), (axes[1], CUE_CHANNELS[3:])):
        for k, condition in enumerate(conditions):
            values = own[own["condition"] == condition].set_index("channel")["rms"]
            x = np.arange(3) + (k - (len(conditions) - 1) / 2) * width
            ax.bar(x, values.reindex(channels), width=width, label=condition)
        ax.set_xticks(np.arange(3), channels)
        ax.set_ylabel(f"rms OMI [{CHANNEL_UNITS[channels[0]]}]")
        ax.grid(alpha=0.3, axis="y")
    _legend(axes[1])
    fig.suptitle(f"OMI rms per channel, block {block}")
    return _save(fig, folder, f"omi_{block}.png")


def rating_model_figure(block: str, courses: pd.DataFrame, folder: Path) -> str:
    """Measured mean CR with model fit (left) and cross-checks (right) per condition (6.9)."""
    own = courses[courses["block"] == block]
    conditions = list(dict.fromkeys(own["condition"]))
    fig, axes = _subplots(len(conditions), 2, figsize=(11, 2.6 * len(conditions)),
                             squeeze=False, sharex=True)
    for row, condition in enumerate(conditions):
        mine = own[own["condition"] == condition]
        measured = mine[mine["model"] == "measured"]
        for ax in axes[row]:
            ax.plot(measured["t"], measured["rating"], color="black", linewidth=1.2,
                    label="measured mean CR")
            ax.set_ylabel(f"{condition}\nrating [0-10]")
            ax.set_ylim(*SCALE)
            ax.grid(alpha=0.3)
        fit_name = f"RM_M,{condition}"
        for model, lines in mine[mine["model"] != "measured"].groupby("model", sort=False):
            ax = axes[row][0] if model == fit_name else axes[row][1]
            label = f"{model} (fit)" if model == fit_name else model
            ax.plot(lines["t"], lines["rating"], linewidth=1, label=label)
        for ax in axes[row]:
            _legend(ax)
    axes[0][0].set_title("model fit")
    axes[0][1].set_title("cross-check")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    return _save(fig, folder, f"rating_model_{block}.png")


def planted_figure(planted: pd.DataFrame, folder: Path) -> str:
    """Fitted against planted weights of every synthetic participant and the pooled fit."""
    weights = planted[planted["quantity"].str.startswith("w_") & planted["included"]]
    fig, axes = _subplots(1, 2, figsize=(10, 4))
    for ax, channels in ((axes[0], CUE_CHANNELS[:3]), (axes[1], CUE_CHANNELS[3:])):
        shown = weights[weights["quantity"].isin([f"w_{c}" for c in channels])]
        for channel in channels:
            rows = shown[shown["quantity"] == f"w_{channel}"]
            ax.scatter(rows["planted"], rows["fitted"], label=channel, s=18)
        high = float(max(shown["planted"].max(), shown["fitted"].max()) * 1.05)
        ax.plot([0.0, high], [0.0, high], color="grey", linestyle="--", linewidth=0.8)
        ax.set_xlabel("planted weight")
        ax.set_ylabel("fitted weight")
        _legend(ax)
        ax.grid(alpha=0.3)
    fig.suptitle("Rating model: fitted vs planted weights (included synthetic participants "
                 "and pooled)")
    return _save(fig, folder, "planted_vs_fitted.png")
