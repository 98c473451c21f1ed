"""Rating model RM_M: the continuous rating predicted from the OMI (thesis ch. 6.4.4, 6.6.4).

The model of [37] (Fig. 6.4), as modified in ch. 6.4.4, predicts the rating from the six
absolute OMI channels through non-negative weights and a causal moving average::

    R̃[k] = H[z] Σ_i w_i |OMI_i[k]| + C,    H[z] = (1 + z⁻¹ + … + z⁻ᴺ⁺¹) / N     (eq. 6.1)

fitted by least squares with w ≥ 0 (eq. 6.2) on data sampled at 5 Hz (0.2 s, ch. 6.6.4).
The moving average is linear, so ``H Σ w_i |OMI_i| = Σ w_i (H |OMI_i|)``: for a fixed N the
problem is linear least squares in (w, C) with bounds, solved exactly by NNLS (the global
optimum the thesis approached with a multi-start search). N is chosen by grid search over
1…N_max by the rms of the fit (ch. 6.4.4; N_max = 10 in ch. 6.6.4).

Conventions (the thesis is silent):

* The moving average starts from zero (``H[z]`` with zero initial conditions, as MATLAB's
  ``filter``), separately for every series: no averaging across trial boundaries.
* The offset C is 0 in ch. 6 (``offset="zero"``). ``"free"`` fits an unconstrained C (RM_C
  of [37] has C = 0.087), ``"nonnegative"`` a C ≥ 0. C is added after the filter (Fig. 6.4).
* The rating scale is the caller's: ch. 6.6.4 fits ratings normalised by the scale maximum
  (CR / 10); weights scale with the rating.
* Several series (participants, conditions, repetitions) are pooled into one least-squares
  problem; rms values are over all pooled samples. Each series is first reduced to the
  triangular QR factor of its regressors and ratings (at most 8 rows, the same least-squares
  problem), so grid search and leave-one-participant-out refits stay cheap at study scale
  (``benchmarks/bench_rating_model.py``).

Diagnostics (the thesis reports none; settings in ``protocols/analysis/rating-model.toml``):

* **too few samples**: a fit with fewer than ``per_parameter`` samples per parameter (6
  weights, C if fitted, N if searched) is refused with an error;
* **collinearity** (:class:`FitDiagnostics`): Belsley-Kuh-Welsch condition indices of the
  regressors H|OMI| (and the constant for C) scaled to unit length; a condition index above
  30 is a near-dependency, the channels with a variance-decomposition proportion above 0.5
  on it are named as confounded (their split of the weight is arbitrary); channels without
  any OMI are named as silent;
* **grid edge**: N = N_max while the rms still falls from N_max − 1 (a larger N_max would
  fit better); **round-off**: rms values within 10⁻⁹ of the rating's rms are equal, the
  smallest such N is taken, and N is not identifiable when the whole curve is that flat (a
  constant rating);
* **confidence intervals** (:func:`bootstrap_weights`): participant bootstrap of the
  weights and of N, percentile intervals.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import optimize, signal

import protocols
from analysis.exceptions import AnalysisInputError
from mca_runtime.motion import CUE_CHANNELS
from ratings.scale import RATING_SAMPLE_TIME

__all__ = [
    "DEFAULT_N_MAX",
    "RM_C",
    "CrossCheck",
    "FitDiagnostics",
    "FitSettings",
    "LeaveOneOut",
    "LeaveOneOutFold",
    "RatedSeries",
    "RatingModel",
    "RatingModelFit",
    "WeightIntervals",
    "bootstrap_weights",
    "cross_check",
    "fit_rating_model",
    "fit_weights",
    "leave_one_participant_out",
    "load_fit_settings",
    "minimum_samples",
    "moving_average",
    "relative_deviation_rm",
]

DEFAULT_N_MAX = 10
"""Largest moving-average length of the grid search (ch. 6.6.4)."""

Offset = Literal["zero", "free", "nonnegative"]
_OFFSETS = ("zero", "free", "nonnegative")
SETTINGS_FILE = "rating-model.toml"


@dataclass(frozen=True)
class FitSettings:
    """Settings of the fit diagnostics (``protocols/analysis/rating-model.toml``)."""

    samples_per_parameter: int
    """Fewest 5 Hz samples per fitted parameter."""
    condition_index: float
    """Condition index above which a near-dependency is flagged (30)."""
    variance_proportion: float
    """Variance-decomposition proportion that names a regressor as involved (0.5)."""
    rms_tolerance: float
    """Relative rms difference treated as round-off in the grid search (1e-9)."""
    replicates: int
    """Participant-bootstrap replicates."""
    confidence: float
    """Level of the bootstrap intervals (0.95)."""
    seed: int
    """Seed of the bootstrap."""


@functools.cache
def load_fit_settings(path: str | Path | None = None) -> FitSettings:
    """Read the fit settings (default: the shipped ``rating-model.toml``).

    Raises
    ------
    AnalysisInputError
        A missing or malformed value, naming the file and key.
    """
    file = Path(path) if path is not None else protocols.data_path("analysis", SETTINGS_FILE)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise AnalysisInputError(f"{file}: cannot read the rating-model settings: {error}") \
            from None

    def value(table: str, key: str, kind: type, low: float, high: float = np.inf):
        found = data.get(table, {}).get(key)
        if (not isinstance(found, kind) or isinstance(found, bool)
                or not low <= float(found) <= high):
            raise AnalysisInputError(f"{file}: [{table}] {key}: expected a {kind.__name__} in "
                                     f"[{low:g}, {high:g}], found {found!r}")
        return found

    return FitSettings(
        samples_per_parameter=value("samples", "per_parameter", int, 1),
        condition_index=float(value("collinearity", "condition_index", float, 1.0)),
        variance_proportion=float(value("collinearity", "variance_proportion", float, 0, 1)),
        rms_tolerance=float(value("grid", "rms_tolerance", float, 0.0, 1e-3)),
        replicates=value("bootstrap", "replicates", int, 10),
        confidence=float(value("bootstrap", "confidence", float, 0.5, 0.999)),
        seed=value("bootstrap", "seed", int, 0),
    )


def _finite(value: np.ndarray, name: str, label: str) -> np.ndarray:
    if not np.all(np.isfinite(value)):
        bad = int(np.argwhere(~np.isfinite(value))[0][0])
        raise AnalysisInputError(f"{label}: non-finite {name} at sample {bad}")
    return value


def _omi_array(value: ArrayLike, label: str) -> np.ndarray:
    omi = np.array(value, dtype=float)
    if omi.ndim != 2 or omi.shape[1] != len(CUE_CHANNELS) or omi.shape[0] == 0:
        raise AnalysisInputError(f"{label}: omi must have shape (M, 6), got {omi.shape}")
    return _finite(omi, "omi", label)


@dataclass(frozen=True, eq=False)
class RatedSeries:
    """One rated drive at 5 Hz: OMI and the (mean) continuous rating.

    Attributes
    ----------
    omi : numpy.ndarray, shape (M, 6)
        OMI ``y_V - y_S`` in the channel order of :data:`analysis.omi.CHANNELS` [m/s², rad/s]
        at 5 Hz, e.g. :func:`analysis.data.resample.block_mean` of the 100 Hz OMI. Signed or
        absolute: the model takes |OMI| of these samples, as eq. 6.2 does.
    rating : numpy.ndarray, shape (M,)
        Rating at the same samples.
    participant, condition : str
        Labels for pooling, cross-checks and leave-one-participant-out.
    """

    omi: np.ndarray
    rating: np.ndarray
    participant: str = ""
    condition: str = ""

    def __post_init__(self) -> None:
        label = f"series {self.participant or '?'}/{self.condition or '?'}"
        omi = _omi_array(self.omi, label)
        rating = np.array(self.rating, dtype=float)
        if rating.shape != (omi.shape[0],):
            raise AnalysisInputError(
                f"{label}: rating must have shape ({omi.shape[0]},) like omi, got {rating.shape}"
            )
        _finite(rating, "rating", label)
        omi.flags.writeable = False
        rating.flags.writeable = False
        object.__setattr__(self, "omi", omi)
        object.__setattr__(self, "rating", rating)


def moving_average(x: ArrayLike, window: int) -> np.ndarray:
    """Causal moving average H[z] of eq. 6.1 along axis 0, zero initial conditions.

    Parameters
    ----------
    x : array_like, shape (M, ...)
    window : int
        N ≥ 1 samples.
    """
    if not isinstance(window, int | np.integer) or window < 1:
        raise AnalysisInputError(f"window: expected an integer N ≥ 1, got {window!r}")
    return signal.lfilter(np.full(int(window), 1.0 / window), [1.0], np.asarray(x, float), axis=0)


@dataclass(frozen=True)
class RatingModel:
    """A parametrised rating model R̃ = MA_N(Σ w_i |OMI_i|) + C (eq. 6.1, Fig. 6.4).

    Attributes
    ----------
    weights : tuple of 6 float
        w ≥ 0 per channel, order :data:`analysis.omi.CHANNELS` [rating unit per m/s², rad/s].
    window : int
        Moving-average length N [samples of :attr:`sample_time`].
    offset : float
        C [rating unit].
    name : str
        Label, e.g. ``"RM_M,BM"``.
    sample_time : float
        Sample time the model applies to [s].
    """

    weights: tuple[float, ...]
    window: int
    offset: float = 0.0
    name: str = "RM_M"
    sample_time: float = RATING_SAMPLE_TIME

    def __post_init__(self) -> None:
        w = tuple(float(v) for v in self.weights)
        if len(w) != len(CUE_CHANNELS) or not all(np.isfinite(w)) or min(w) < 0:
            raise AnalysisInputError(
                f"model {self.name!r}: weights must be 6 finite values ≥ 0, got {self.weights!r}"
            )
        if not isinstance(self.window, int | np.integer) or self.window < 1:
            raise AnalysisInputError(
                f"model {self.name!r}: window must be an integer N ≥ 1, got {self.window!r}"
            )
        if not np.isfinite(self.offset):
            raise AnalysisInputError(f"model {self.name!r}: offset must be finite")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "window", int(self.window))
        object.__setattr__(self, "offset", float(self.offset))

    def predict(self, omi: ArrayLike) -> np.ndarray:
        """Predicted rating R̃ for an OMI series (M, 6) at :attr:`sample_time`; shape (M,)."""
        x = np.abs(_omi_array(omi, f"model {self.name!r}"))
        return moving_average(x @ np.array(self.weights), self.window) + self.offset

    def rms(self, series: RatedSeries | Sequence[RatedSeries]) -> float:
        """Rms of ``R - R̃`` over all samples of the series (pooled)."""
        items = _series_list(series)
        residual = np.concatenate([s.rating - self.predict(s.omi) for s in items])
        return float(np.sqrt(np.mean(residual**2)))

    def to_row(self) -> dict[str, object]:
        """Parameters as one flat row: ``model, N, C, w_f_x … w_omega_z``."""
        return {"model": self.name, "N": self.window, "C": self.offset,
                **{f"w_{c}": w for c, w in zip(CUE_CHANNELS, self.weights, strict=True)}}


RM_C = RatingModel(
    # Table 6.5 lists Roll .047, Pitch .003, Yaw .012, X .000, Y .227, Z .389; mapped here
    # to the order f_x, f_y, f_z, ω_x (roll), ω_y (pitch), ω_z (yaw).
    weights=(0.000, 0.227, 0.389, 0.047, 0.003, 0.012),
    window=3,
    offset=0.087,
    name="RM_C",
)
"""Rating model of [37] with the published parameters (Table 6.5, ch. 6.4.4)."""


@dataclass(frozen=True)
class FitDiagnostics:
    """What limits a fit (module docstring): collinearity, silent channels, the grid of N.

    Attributes
    ----------
    condition_number : float
        Largest Belsley condition index of the scaled regressors (inf when singular).
    confounded : tuple of tuple of str
        Per near-dependency (condition index above the limit), the regressors involved
        (channels, and ``C`` for the offset's constant).
    silent : tuple of str
        Channels without any OMI in the data (their weight is not identifiable).
    n_at_edge : bool
        N = N_max while the rms still falls.
    n_identifiable : bool
        False when the rms does not depend on N beyond round-off.
    """

    condition_number: float
    confounded: tuple[tuple[str, ...], ...]
    silent: tuple[str, ...]
    n_at_edge: bool
    n_identifiable: bool

    @property
    def notes(self) -> str:
        """The warnings in words ("" when there are none)."""
        notes = [f"collinear: {' ~ '.join(group)} confounded (condition index "
                 f"{self.condition_number:.3g}); their split of the weight is arbitrary"
                 for group in self.confounded]
        if self.silent:
            notes.append(f"no OMI in {', '.join(self.silent)}: weight not identifiable")
        if self.n_at_edge:
            notes.append("N at the edge of the grid (N = N_max) while the rms still falls")
        if not self.n_identifiable:
            notes.append("N not identifiable: the rms does not depend on N (round-off)")
        return "; ".join(notes)

    def to_row(self) -> dict[str, object]:
        """Columns ``condition_number, confounded, n_at_edge, n_identifiable, diagnostics``."""
        return {"condition_number": self.condition_number,
                "confounded": "; ".join(" ~ ".join(g) for g in self.confounded),
                "n_at_edge": self.n_at_edge, "n_identifiable": self.n_identifiable,
                "diagnostics": self.notes}


@dataclass(frozen=True)
class RatingModelFit:
    """A fitted model with its goodness of fit.

    Attributes
    ----------
    model : RatingModel
    rms : float
        Rms of ``R - R̃`` over the fitted samples (model-fit value of Table 6.6).
    n_samples, n_series : int
        Pooled samples and series.
    offset_mode : {"zero", "free", "nonnegative"}
    rms_by_window : tuple of float
        Rms of the best fit for N = 1, 2, … (the grid search; one entry for a fixed N).
    diagnostics : FitDiagnostics or None
        Collinearity and grid warnings (None inside bootstrap and leave-one-out refits).
    """

    model: RatingModel
    rms: float
    n_samples: int
    n_series: int
    offset_mode: str
    rms_by_window: tuple[float, ...]
    diagnostics: FitDiagnostics | None = None

    def to_row(self) -> dict[str, object]:
        """One row for ``rating_model.csv``: parameters, rms of the fit and sample counts."""
        extra = self.diagnostics.to_row() if self.diagnostics is not None else {}
        return {**self.model.to_row(), "offset_mode": self.offset_mode, "rms_fit": self.rms,
                "n_samples": self.n_samples, "n_series": self.n_series, **extra}


def _series_list(series: RatedSeries | Sequence[RatedSeries]) -> list[RatedSeries]:
    items = [series] if isinstance(series, RatedSeries) else list(series)
    if not items or not all(isinstance(s, RatedSeries) for s in items):
        raise AnalysisInputError("series: expected one RatedSeries or a non-empty sequence of them")
    return items


def _factors(items: list[RatedSeries], window: int, offset: Offset) -> list[np.ndarray]:
    """Per series the triangular QR factor T of the augmented matrix ``[X (1) y]``.

    X = H|OMI| are the regressors, y the ratings. ``‖X w + C - y‖² = ‖T [w; C; -1]‖²`` for
    every (w, C), so least squares on the stacked
    factors is the pooled problem of eq. 6.2 exactly, with at most 8 rows per series: refits
    on subsets (leave-one-out) cost nothing and the conditioning is that of X itself.
    """
    factors = []
    for s in items:
        columns = [moving_average(np.abs(s.omi), window)]
        if offset != "zero":
            columns.append(np.ones((s.rating.size, 1)))
        columns.append(s.rating[:, np.newaxis])
        factors.append(np.linalg.qr(np.hstack(columns), mode="r"))  # (min(M, k), k)
    return factors


def _solve(factors: list[np.ndarray], offset: Offset) -> tuple[np.ndarray, float, float]:
    """Exact bounded least squares on stacked factors: w ≥ 0, C per ``offset``; and SSR.

    A free C is eliminated exactly: the QR factor of ``[1 X y]`` (constant column first)
    leaves, below its first row, the problem in w alone (NNLS); C follows from the first
    row. The same optimum as a bounded solver, without one.
    """
    R = np.vstack(factors)
    A, b = R[:, :-1], R[:, -1]
    if offset == "free":
        q = np.linalg.qr(np.column_stack([A[:, -1], A[:, :-1], b]), mode="r")
        w, _ = optimize.nnls(q[1:, 1:-1], q[1:, -1])
        x = np.r_[w, (q[0, -1] - q[0, 1:-1] @ w) / q[0, 0]]
    else:
        x, _ = optimize.nnls(A, b)
    ssr = float(np.sum((A @ x - b) ** 2))
    if offset == "zero":
        return x, 0.0, ssr
    return x[:-1], float(x[-1]), ssr


def _check_offset(offset: str) -> None:
    if offset not in _OFFSETS:
        raise AnalysisInputError(f"offset: expected one of {_OFFSETS}, got {offset!r}")


def _grid_fit(
    factors_by_window: list[list[np.ndarray]],
    windows: Sequence[int],
    n_samples: int,
    n_series: int,
    offset: Offset,
    name: str,
) -> RatingModelFit:
    """Best fit over the windows; rms over the pooled samples.

    Ties within round-off (module docstring) go to the smallest N.
    """
    solutions = [_solve(f, offset) for f in factors_by_window]
    curve = tuple(float(np.sqrt(ssr / n_samples)) for _, _, ssr in solutions)
    best = int(np.flatnonzero(np.asarray(curve) <= min(curve) + _tolerance(
        factors_by_window[0], n_samples))[0])
    w, c, _ = solutions[best]
    model = RatingModel(tuple(w), windows[best], c, name)
    return RatingModelFit(model, curve[best], n_samples, n_series, offset, curve)


def _tolerance(factors: list[np.ndarray], n_samples: int) -> float:
    """Round-off level of the rms: the tolerance share of the rating's rms."""
    rating_rms = float(np.sqrt(sum(float(np.sum(f[:, -1] ** 2)) for f in factors) / n_samples))
    return load_fit_settings().rms_tolerance * max(rating_rms, np.finfo(float).tiny)


def _diagnose(fit: RatingModelFit, factors: list[np.ndarray], offset: Offset,
              tolerance: float) -> RatingModelFit:
    """Attach :class:`FitDiagnostics` computed from the factors of the chosen N."""
    settings = load_fit_settings()
    design = np.vstack(factors)[:, :-1]           # RᵀR = XᵀX: the same singular values
    names = [*CUE_CHANNELS, *(["C"] if offset != "zero" else [])]
    norms = np.sqrt(np.sum(design**2, axis=0))
    silent = tuple(n for n, v in zip(names, norms, strict=True) if v == 0.0 and n != "C")
    used = norms > 0.0
    kept = [n for n, u in zip(names, used, strict=True) if u]
    _, singular, vt = np.linalg.svd(design[:, used] / norms[used], full_matrices=False)
    floor = singular.max() * np.finfo(float).eps
    singular = np.maximum(singular, floor)
    index = singular.max() / singular
    phi = (vt.T / singular) ** 2                  # rows: regressors, columns: dimensions
    proportion = phi / phi.sum(axis=1, keepdims=True)
    confounded = []
    for k in np.flatnonzero(index > settings.condition_index):
        group = tuple(kept[j] for j in np.flatnonzero(proportion[:, k]
                                                         > settings.variance_proportion))
        if len(group) >= 2:
            confounded.append(group)
    condition = float(index.max()) if singular.min() > floor else float("inf")
    curve = np.asarray(fit.rms_by_window)
    at_edge = (curve.size > 1 and fit.model.window == curve.size
               and curve[-1] < curve[-2] - tolerance)
    flat = curve.size > 1 and float(curve.max() - curve.min()) <= tolerance
    return replace(fit, diagnostics=FitDiagnostics(condition, tuple(confounded), silent,
                                                   bool(at_edge), not flat))


def _square_root(gram: np.ndarray) -> np.ndarray:
    """Return a factor T with TᵀT = ``gram`` (symmetric, positive semi-definite)."""
    eigenvalues, vectors = np.linalg.eigh(gram)
    return np.sqrt(np.clip(eigenvalues, 0.0, None))[:, np.newaxis] * vectors.T


def minimum_samples(offset: Offset, grid: bool = True) -> int:
    """Fewest 5 Hz samples a fit accepts: ``per_parameter`` × (6 weights, C, N as fitted)."""
    return load_fit_settings().samples_per_parameter * (len(CUE_CHANNELS) + (offset != "zero")
                                                        + grid)


def _check_samples(n_samples: int, offset: Offset, grid: bool, name: str) -> None:
    parameters = len(CUE_CHANNELS) + (offset != "zero") + grid
    need = minimum_samples(offset, grid)
    if n_samples < need:
        raise AnalysisInputError(
            f"{name}: {n_samples} samples for {parameters} parameters (6 weights"
            f"{', C' if offset != 'zero' else ''}{', N' if grid else ''}); a fit needs at "
            f"least {need} ({SETTINGS_FILE} [samples] per_parameter)")


def fit_weights(
    series: RatedSeries | Sequence[RatedSeries],
    window: int,
    *,
    offset: Offset = "zero",
    name: str = "RM_M",
) -> RatingModelFit:
    """Fit w ≥ 0 (and C) for a fixed moving-average length N (eq. 6.2), exactly.

    Parameters
    ----------
    series : RatedSeries or sequence of RatedSeries
        Pooled data at 5 Hz.
    window : int
        N [samples].
    offset : {"zero", "free", "nonnegative"}
        C = 0 (thesis ch. 6), unconstrained, or ≥ 0.
    name : str
        Name of the resulting model.
    """
    _check_offset(offset)
    items = _series_list(series)
    n_samples = sum(s.rating.size for s in items)
    _check_samples(n_samples, offset, False, name)
    factors = _factors(items, window, offset)
    fit = _grid_fit([factors], [window], n_samples, len(items), offset, name)
    return _diagnose(fit, factors, offset, _tolerance(factors, n_samples))


def fit_rating_model(
    series: RatedSeries | Sequence[RatedSeries],
    *,
    n_max: int = DEFAULT_N_MAX,
    offset: Offset = "zero",
    name: str = "RM_M",
) -> RatingModelFit:
    """Fit RM_M: the exact weights for every N = 1…n_max, keep the N of least rms (ch. 6.4.4).

    Ties within round-off go to the smaller N. ``rms_by_window[N - 1]`` is the rms for each
    N; ``diagnostics`` holds the warnings of the module docstring.

    Raises
    ------
    AnalysisInputError
        Too few samples for the parameters, or bad arguments.
    """
    _check_offset(offset)
    windows = _windows(n_max)
    items = _series_list(series)
    n_samples = sum(s.rating.size for s in items)
    _check_samples(n_samples, offset, len(windows) > 1, name)
    factors = [_factors(items, n, offset) for n in windows]
    fit = _grid_fit(factors, windows, n_samples, len(items), offset, name)
    return _diagnose(fit, factors[fit.model.window - 1], offset,
                     _tolerance(factors[0], n_samples))


@dataclass(frozen=True)
class WeightIntervals:
    """Participant-bootstrap percentile intervals of the weights and of N.

    Attributes
    ----------
    low, high : tuple of 6 float
        Interval ends per channel, order :data:`CUE_CHANNELS`.
    window_low, window_high : int
        Interval of N.
    replicates, participants : int
    confidence : float
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    window_low: int
    window_high: int
    replicates: int
    participants: int
    confidence: float

    def to_row(self) -> dict[str, object]:
        """Columns ``w_<channel>_ci_low``, ``w_<channel>_ci_high``, ``N_ci_low/high``."""
        row: dict[str, object] = {}
        for channel, lo, hi in zip(CUE_CHANNELS, self.low, self.high, strict=True):
            row[f"w_{channel}_ci_low"], row[f"w_{channel}_ci_high"] = lo, hi
        return {**row, "N_ci_low": self.window_low, "N_ci_high": self.window_high,
                "ci_replicates": self.replicates, "ci_confidence": self.confidence}


def bootstrap_weights(
    series: Sequence[RatedSeries],
    *,
    n_max: int = DEFAULT_N_MAX,
    offset: Offset = "zero",
    settings: FitSettings | None = None,
) -> WeightIntervals:
    """Participant bootstrap of :func:`fit_rating_model`: intervals of the weights and N.

    Each replicate draws the participants (:attr:`RatedSeries.participant`) with replacement
    and refits all their series, N by the grid search each time; the intervals are the
    percentiles of the replicates (``settings.confidence``, default from the data file).

    Raises
    ------
    AnalysisInputError
        Fewer than 2 participants.
    """
    settings = settings or load_fit_settings()
    _check_offset(offset)
    windows = _windows(n_max)
    items = _series_list(series)
    people = list(dict.fromkeys(s.participant for s in items))
    if len(people) < 2:
        raise AnalysisInputError(f"series: a participant bootstrap needs ≥ 2 participants, "
                                 f"got {people}")
    member = np.array([[s.participant == p for s in items] for p in people], dtype=float)
    sizes = np.array([s.rating.size for s in items], dtype=float)
    # a replicate's problem is the sum of its series' Gram matrices TᵀT (each series as
    # often as its participant was drawn): one k × k square root per N, not a stacked solve
    grams = [np.stack([f.T @ f for f in _factors(items, n, offset)]) for n in windows]
    rng = np.random.default_rng(settings.seed)
    weights, chosen = [], []
    for _ in range(settings.replicates):
        counts = np.bincount(rng.choice(len(people), len(people)), minlength=len(people))
        per_series = counts @ member
        factors = [[_square_root(np.tensordot(per_series, g, 1))] for g in grams]
        fit = _grid_fit(factors, windows, float(per_series @ sizes), int(per_series.sum()),
                        offset, "")
        weights.append(fit.model.weights)
        chosen.append(fit.model.window)
    tail = (1.0 - settings.confidence) / 2.0
    low, high = np.quantile(np.asarray(weights), [tail, 1.0 - tail], axis=0)
    n_low, n_high = np.quantile(chosen, [tail, 1.0 - tail], method="nearest")
    return WeightIntervals(tuple(map(float, low)), tuple(map(float, high)), int(n_low),
                           int(n_high), settings.replicates, len(people), settings.confidence)


def _windows(n_max: int) -> list[int]:
    if not isinstance(n_max, int | np.integer) or n_max < 1:
        raise AnalysisInputError(f"n_max: expected an integer ≥ 1, got {n_max!r}")
    return list(range(1, int(n_max) + 1))


def relative_deviation_rm(rms_fit: float, rms_cross: float) -> float:
    """Relative deviation r_RM of a cross-check from the model fit (Table 6.6) [%].

    ``r_RM = (rms_cross - rms_fit) / rms_fit · 100``, where ``rms_fit`` is the rms of the
    model fitted on a data set and ``rms_cross`` that of another model on the same data.
    """
    if not rms_fit > 0:
        raise AnalysisInputError(f"rms_fit: expected a value > 0, got {rms_fit!r}")
    return (rms_cross - rms_fit) / rms_fit * 100.0


@dataclass(frozen=True)
class CrossCheck:
    """Rms of every model on every data set (Table 6.6).

    Attributes
    ----------
    models : mapping str → RatingModel
        The models, by key. A model whose key equals a data set's key was fitted on it (the
        model-fit value, marked * in Table 6.6); the others on that data are cross-checks.
    rms : pandas.DataFrame
        Rows = model keys, columns = data set keys.
    """

    models: Mapping[str, RatingModel]
    rms: pd.DataFrame

    def relative(self) -> pd.DataFrame:
        """r_RM [%] of each model on each data set relative to that data set's own model.

        Columns without an own model, and the own model's cell, are NaN.
        """
        out = pd.DataFrame(np.nan, index=self.rms.index, columns=self.rms.columns)
        for data in self.rms.columns:
            if data in self.rms.index:
                own = self.rms.loc[data, data]
                for model in self.rms.index.drop(data):
                    out.loc[model, data] = relative_deviation_rm(own, self.rms.loc[model, data])
        return out

    def to_frame(self) -> pd.DataFrame:
        """Tidy rows for ``rating_model.csv``: one per (model, data) with the parameters.

        Columns ``model, name, N, C, w_f_x … w_omega_z, data, kind (fit/cross-check), rms,
        r_rm_percent``.
        """
        relative = self.relative()
        rows = []
        for key, model in self.models.items():
            params = {"model": key, "name": model.name,
                      **{k: v for k, v in model.to_row().items() if k != "model"}}
            for data in self.rms.columns:
                rows.append({**params, "data": data,
                             "kind": "fit" if key == data else "cross-check",
                             "rms": float(self.rms.loc[key, data]),
                             "r_rm_percent": float(relative.loc[key, data])})
        return pd.DataFrame(rows)


def cross_check(
    models: Mapping[str, RatingModel],
    data: Mapping[str, RatedSeries | Sequence[RatedSeries]],
) -> CrossCheck:
    """Apply every model to every data set (Table 6.6, Fig. 6.9 lower plots).

    Parameters
    ----------
    models : mapping str → RatingModel
        E.g. ``{"BM": fit_bm.model, "OPT": fit_opt.model, "RM_C": RM_C}``; use the data key
        for a model fitted on that data.
    data : mapping str → RatedSeries or sequence of RatedSeries
    """
    if not models or not data:
        raise AnalysisInputError("cross_check: expected at least one model and one data set")
    table = pd.DataFrame(
        [[models[m].rms(data[d]) for d in data] for m in models],
        index=pd.Index(list(models), name="model"),
        columns=pd.Index(list(data), name="data"),
    )
    return CrossCheck(dict(models), table)


@dataclass(frozen=True)
class LeaveOneOutFold:
    """Fit on all participants but one, rms on the one left out."""

    participant: str
    fit: RatingModelFit
    rms_left_out: float
    n_left_out: int


@dataclass(frozen=True)
class LeaveOneOut:
    """Leave-one-participant-out validation of the rating model."""

    folds: tuple[LeaveOneOutFold, ...]

    def to_frame(self) -> pd.DataFrame:
        """One row per fold: left-out participant, parameters, rms on training and left-out."""
        return pd.DataFrame([
            {"left_out": f.participant, **f.fit.to_row(), "rms_left_out": f.rms_left_out,
             "n_left_out": f.n_left_out}
            for f in self.folds
        ])

    def summary(self) -> dict[str, float]:
        """Mean, standard deviation (eq. 6.5) and maximum of the left-out rms; pooled rms."""
        rms = np.array([f.rms_left_out for f in self.folds])
        n = np.array([f.n_left_out for f in self.folds])
        return {"folds": float(rms.size), "rms_left_out_mean": float(rms.mean()),
                "rms_left_out_sd": float(rms.std()), "rms_left_out_max": float(rms.max()),
                "rms_left_out_pooled": float(np.sqrt(np.sum(n * rms**2) / n.sum()))}


def leave_one_participant_out(
    series: Sequence[RatedSeries],
    *,
    n_max: int = DEFAULT_N_MAX,
    offset: Offset = "zero",
) -> LeaveOneOut:
    """Leave-one-participant-out validation: refit (incl. N) without each participant.

    Parameters
    ----------
    series : sequence of RatedSeries
        Labelled with :attr:`RatedSeries.participant` (at least two participants).
    n_max, offset
        As :func:`fit_rating_model`.
    """
    _check_offset(offset)
    windows = _windows(n_max)
    items = _series_list(series)
    participants = list(dict.fromkeys(s.participant for s in items))
    if len(participants) < 2:
        raise AnalysisInputError(
            f"series: leave-one-participant-out needs ≥ 2 participants, got {participants}"
        )
    factors = [_factors(items, n, offset) for n in windows]  # once; folds pick subsets
    folds = []
    for p in participants:
        train = [i for i, s in enumerate(items) if s.participant != p]
        held = [s for s in items if s.participant == p]
        fit = _grid_fit([[f[i] for i in train] for f in factors], windows,
                        sum(items[i].rating.size for i in train), len(train), offset,
                        f"RM_M without {p}")
        folds.append(LeaveOneOutFold(p, fit, fit.model.rms(held),
                                     sum(s.rating.size for s in held)))
    return LeaveOneOut(tuple(folds))
