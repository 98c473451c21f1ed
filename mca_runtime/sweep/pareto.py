"""The Pareto front of a sweep's points and its plot (OMI against false cues and workspace use).

Every objective is minimised: ``omi_score`` (mean over drives and the six channels of the
perceived OMI relative to that of a simulator at rest: 1 is no better than not moving),
``false_share_max`` (the largest false-cue time share over drives and channels) and
``workspace_use`` (the largest peak usage of any limit). A point is on the front when no
other point is at least as good in all three and better in one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["OBJECTIVES", "pareto_front", "plot_pareto"]

OBJECTIVES = ("omi_score", "false_share_max", "workspace_use")


def pareto_front(points: pd.DataFrame, objectives: tuple[str, ...] = OBJECTIVES) -> np.ndarray:
    """Boolean mask (one per row): the row is not dominated by any other row."""
    values = points[list(objectives)].to_numpy(dtype=float)
    front = np.ones(len(values), dtype=bool)
    for k, row in enumerate(values):
        no_worse = np.all(values <= row, axis=1)
        better = np.any(values < row, axis=1)
        front[k] = not np.any(no_worse & better)
    return front


def plot_pareto(points: pd.DataFrame, path: Path, title: str) -> None:
    """Write the Pareto plot: OMI score against false cues, coloured by workspace use.

    Points on the front are ringed; points meeting every target are drawn as filled
    circles, the others as crosses.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 5), constrained_layout=True)
    met = points["targets_met"].to_numpy(dtype=bool)
    front = points["pareto"].to_numpy(dtype=bool)
    x = 100 * points["false_share_max"].to_numpy(dtype=float)
    y = points["omi_score"].to_numpy(dtype=float)
    colour = points["workspace_use"].to_numpy(dtype=float)
    scale = {"cmap": "viridis", "vmin": float(colour.min()), "vmax": float(colour.max())}
    shown = axes.scatter(x[met], y[met], c=colour[met], marker="o", label="targets met",
                         **scale)
    axes.scatter(x[~met], y[~met], c=colour[~met], marker="x", label="targets missed", **scale)
    axes.scatter(x[front], y[front], s=160, facecolors="none", edgecolors="red",
                 label="Pareto front")
    for k in np.flatnonzero(front):
        axes.annotate(str(points.index[k]), (x[k], y[k]), textcoords="offset points",
                      xytext=(6, 4), fontsize=8)
    figure.colorbar(shown, ax=axes, label="workspace use (peak fraction of a limit)")
    axes.axhline(1.0, color="grey", linestyle=":", linewidth=1)
    axes.set_xlabel("largest false-cue time share over drives and channels [%]")
    axes.set_ylabel("perceived OMI / OMI at rest, mean over drives and channels")
    axes.set_title(title)
    axes.legend(loc="best", fontsize=8)
    figure.savefig(path, dpi=120)
    plt.close(figure)
