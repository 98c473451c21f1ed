"""Block-mean resampling of uniformly sampled series (100 Hz → 5 Hz, thesis ch. 6.6.4).

The continuous rating and the OMI are compared at 5 Hz (t_samp = 0.2 s): each output sample
is the mean of ``factor`` consecutive input samples (20 at 100 Hz). Labels such as section
ids are resampled by majority instead. A last, incomplete block is kept as the mean (or
majority) of the samples it has, unless ``tail="drop"`` is asked for, so no data is lost.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from analysis.exceptions import AnalysisInputError

__all__ = ["block_factor", "block_majority", "block_mean"]

Tail = Literal["keep", "drop"]


def block_factor(dt_in: float, dt_out: float) -> int:
    """Return the samples per output sample, ``dt_out / dt_in``, which must be an integer.

    Parameters
    ----------
    dt_in, dt_out : float
        Input and output sample times [s], e.g. 0.01 and 0.2.
    """
    if not (dt_in > 0 and dt_out > 0 and math.isfinite(dt_in) and math.isfinite(dt_out)):
        raise AnalysisInputError(
            f"dt_in, dt_out: expected sample times > 0 [s], got {dt_in!r} and {dt_out!r}"
        )
    factor = round(dt_out / dt_in)
    if factor < 1 or abs(factor * dt_in - dt_out) > 1e-9 * dt_out:
        raise AnalysisInputError(
            f"dt_out: expected an integer multiple of dt_in = {dt_in} s, got {dt_out} s"
        )
    return factor


def _blocks(x: np.ndarray, factor: int, tail: Tail, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(factor, int | np.integer) or factor < 1:
        raise AnalysisInputError(f"factor: expected an integer ≥ 1, got {factor!r}")
    if tail not in ("keep", "drop"):
        raise AnalysisInputError(f"tail: expected 'keep' or 'drop', got {tail!r}")
    if x.ndim == 0 or x.shape[0] == 0:
        raise AnalysisInputError(f"{name}: expected at least one sample, got shape {x.shape}")
    full = x.shape[0] // factor
    head = x[: full * factor].reshape(full, factor, *x.shape[1:])
    rest = x[full * factor:] if tail == "keep" else x[:0]
    return head, rest


def block_mean(x: ArrayLike, factor: int, *, tail: Tail = "keep") -> np.ndarray:
    """Mean of consecutive blocks of ``factor`` samples along axis 0.

    Parameters
    ----------
    x : array_like, shape (N, ...)
        Time-first samples (ratings, OMI, time stamps: the mean time is the block centre).
    factor : int
        Samples per block (see :func:`block_factor`).
    tail : {"keep", "drop"}
        What to do with the last ``N % factor`` samples: one more, shorter block, or none.

    Returns
    -------
    numpy.ndarray
        Shape ``(ceil(N / factor), ...)`` for ``"keep"``, ``(N // factor, ...)`` for ``"drop"``.
    """
    head, rest = _blocks(np.asarray(x, dtype=float), factor, tail, "x")
    means = head.mean(axis=1)
    return np.concatenate([means, rest.mean(axis=0, keepdims=True)]) if rest.size else means


def block_majority(labels: ArrayLike, factor: int, *, tail: Tail = "keep") -> np.ndarray:
    """Most frequent label in each block of ``factor`` samples (ties: the smallest label).

    For section ids (N,) resampled alongside :func:`block_mean`.
    """
    ids = np.asarray(labels)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise AnalysisInputError(
            f"labels: expected a 1-D array of integer ids, got shape {ids.shape}, "
            f"dtype {ids.dtype}"
        )
    head, rest = _blocks(ids, factor, tail, "labels")
    majority = stats.mode(head, axis=1, keepdims=False).mode
    if rest.size:
        majority = np.append(majority, stats.mode(rest, keepdims=False).mode)
    return majority.astype(ids.dtype)
