"""The evidence for the leader's training decision: the CR of the training drives (ch. 6.4.2).

After the training the leader judges whether the participant rated consistently (thesis
ch. 6.4.2: "visual inspection" of the continuous ratings of the two training drives) and, if
not, adds a training drive. The console shows per drive the CR's mean, range and share of
valid samples, and the Pearson correlation r of the 5 Hz CR between the last two drives — where
it is defined. It is not defined with one drive, or when a drive's rating is constant (a knob
never turned): the console then says so instead of showing a number.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from mca_runtime.motion import SAMPLE_TIME
from ratings.scale import RATING_SAMPLE_TIME

__all__ = ["TrainingEvidence", "training_evidence"]

_BLOCK = round(RATING_SAMPLE_TIME / SAMPLE_TIME)  # 100 Hz samples per 5 Hz rating sample


@dataclass(frozen=True)
class TrainingEvidence:
    """What the console shows with the training question.

    Attributes
    ----------
    lines : tuple of str
        One line per drive, then the correlation line.
    r : float or None
        r of the last two drives' 5 Hz CR; None where it is not defined.
    summary : str
        The correlation in a few words (``r = 0.83``, ``r not defined: constant rating``).
    """

    lines: tuple[str, ...]
    r: float | None
    summary: str


def _five_hz(values: np.ndarray) -> np.ndarray:
    """Block means of the valid 100 Hz CR (NaN = no valid value) on the 5 Hz rating grid."""
    full = values.shape[0] // _BLOCK
    with warnings.catch_warnings():  # a block without a valid sample is NaN, said so below
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values[: full * _BLOCK].reshape(full, _BLOCK), axis=1)


def training_evidence(drives: Sequence[tuple[str, int, np.ndarray]]) -> TrainingEvidence:
    """Summarise the CR of the training drives ``(code, attempt, 100 Hz values)``, in order.

    Values are the recorded ratings (0-10), NaN where the knob gave no valid value.
    """
    lines = []
    for code, attempt, values in drives:
        valid = values[np.isfinite(values)]
        if valid.size == 0:
            lines.append(f"training drive {code} (attempt {attempt}): no valid CR sample")
            continue
        share = 100.0 * valid.size / max(values.size, 1)
        lines.append(f"training drive {code} (attempt {attempt}): CR mean {valid.mean():.1f}, "
                     f"range {valid.min():.1f}-{valid.max():.1f}, {share:.0f} % of the samples "
                     "valid")
    r, summary = None, "r not defined: one training drive"
    if len(drives) >= 2:
        a, b = (_five_hz(values) for _, _, values in drives[-2:])
        n = min(a.size, b.size)
        both = np.isfinite(a[:n]) & np.isfinite(b[:n])
        x, y = a[:n][both], b[:n][both]
        if x.size < 3:
            summary = "r not defined: fewer than 3 common valid rating samples"
        elif np.ptp(x) == 0 or np.ptp(y) == 0:
            which = drives[-2][0] if np.ptp(x) == 0 else drives[-1][0]
            summary = f"r not defined: constant rating in drive {which}"
        else:
            r = float(stats.pearsonr(x, y).statistic)
            summary = f"r = {r:.2f} between the last two drives (5 Hz CR)"
    lines.append(summary)
    return TrainingEvidence(tuple(lines), r, summary)
