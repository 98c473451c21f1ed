"""Confidence intervals of the effect sizes of the tests (the report's APA-style sentences).

Two-sided intervals at ``confidence`` (0.95), each by the method the effect size calls for:

* Cohen's d_z: inversion of the non-central t distribution of t = d_z √n with n − 1 df
  (Steiger & Fouladi 1997; as R ``MBESS::ci.smd`` and ``effectsize::cohens_d`` for paired
  data);
* matched-pairs rank-biserial r: Fisher z with SE = √((2n³ + 3n² + n)/6) / (n(n + 1)/2)
  over the n non-zero differences (King & Minium; as R ``effectsize::rank_biserial``);
* partial η²: inversion of the non-central F distribution for λ, η²_p = λ/(λ + df₁ + df₂ + 1)
  (as ``effectsize::F_to_eta2``, two-sided here);
* Kendall's W: percentile bootstrap over subjects (the ranks within a subject do not
  change when subjects are resampled, so each replicate is a weighted sum; fixed seed).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import optimize, stats

__all__ = ["dz_interval", "kendall_w_interval", "partial_eta_interval",
           "rank_biserial_interval"]

W_REPLICATES = 2000
"""Bootstrap replicates of Kendall's W interval."""
_W_SEED = 20


def _root(function, low: float, high: float) -> float:
    """Find the root of a monotone ``function`` in [low, high] (NaN if it has none there).

    The bracket is found on a grid first: SciPy's non-central distributions return NaN far
    in their tails, where a plain bisection would stop.
    """
    grid = np.linspace(low, high, 401)
    values = np.asarray(function(grid), dtype=float)        # vectorised over the grid
    finite = np.flatnonzero(np.isfinite(values))
    changes = [(a, k) for a, k in itertools.pairwise(finite)
               if np.sign(values[a]) != np.sign(values[k])]
    if not changes:
        return float("nan")
    a, k = changes[0]
    return float(optimize.brentq(function, grid[a], grid[k], xtol=1e-10))


def dz_interval(dz: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Interval of d_z from the non-central t distribution (module docstring)."""
    t, df, tail = dz * np.sqrt(n), n - 1, (1.0 - confidence) / 2.0
    span = 1.0 + 6.0 * np.sqrt(1.0 + t * t / (2.0 * df))   # ≥ 6 standard errors of the ncp
    low = _root(lambda ncp: stats.nct.cdf(t, df, ncp) - (1.0 - tail), t - span, t + span)
    high = _root(lambda ncp: stats.nct.cdf(t, df, ncp) - tail, t - span, t + span)
    return low / np.sqrt(n), high / np.sqrt(n)


def rank_biserial_interval(r: float, n_nonzero: int,
                           confidence: float = 0.95) -> tuple[float, float]:
    """Interval of the matched-pairs rank-biserial r by Fisher z (module docstring)."""
    if n_nonzero < 1:
        return -1.0, 1.0
    n = n_nonzero
    se = np.sqrt((2 * n**3 + 3 * n**2 + n) / 6.0) / (n * (n + 1) / 2.0)
    z = np.arctanh(np.clip(r, -1 + 1e-12, 1 - 1e-12))
    half = stats.norm.ppf(0.5 + confidence / 2.0) * se
    return float(np.tanh(z - half)), float(np.tanh(z + half))


def partial_eta_interval(f: float, df1: float, df2: float,
                         confidence: float = 0.95) -> tuple[float, float]:
    """Interval of partial η² from the non-central F distribution (module docstring)."""
    tail = (1.0 - confidence) / 2.0

    def bound(level: float) -> float:
        if stats.f.cdf(f, df1, df2) <= level:   # even λ = 0 puts F above this quantile
            return 0.0
        return _root(lambda lam: stats.ncf.cdf(f, df1, df2, lam) - level, 0.0,
                     max(10.0, 3.0 * f * df1 + 60.0 * np.sqrt(f * df1 + 1.0)))

    total = df1 + df2 + 1.0
    low, high = bound(1.0 - tail), bound(tail)
    low = 0.0 if np.isnan(low) else low
    return low / (low + total), (1.0 if np.isnan(high) else high / (high + total))


def _friedman_w(ranks: np.ndarray, ties: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Kendall's W of weighted subjects: rows of ``weights`` are replicates."""
    n = weights.sum(axis=1)
    k = ranks.shape[1]
    sums = weights @ ranks
    chi2 = 12.0 / (n * k * (k + 1)) * np.sum(sums**2, axis=1) - 3.0 * n * (k + 1)
    correction = 1.0 - (weights @ ties) / (n * (k**3 - k))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(correction > 0, chi2 / correction / (n * (k - 1)), 0.0)


def kendall_w_interval(values: np.ndarray, confidence: float = 0.95,
                       replicates: int = W_REPLICATES) -> tuple[float, float]:
    """Percentile-bootstrap interval of Kendall's W of a subjects × conditions table."""
    ranks = np.apply_along_axis(stats.rankdata, 1, values)
    ties = np.array([float(np.sum(c**3 - c)) for c in
                     (np.unique(row, return_counts=True)[1] for row in values)])
    n = values.shape[0]
    rng = np.random.default_rng(_W_SEED)
    weights = np.stack([np.bincount(rng.integers(0, n, n), minlength=n)
                        for _ in range(replicates)]).astype(float)
    w = _friedman_w(ranks, ties, weights)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(w, [tail, 1.0 - tail])
    return float(low), float(high)
