"""Mauchly's test of sphericity and the Greenhouse-Geisser / Huynh-Feldt ε.

Thesis ch. 6.6 / 7.5: a repeated-measures ANOVA is used when Mauchly's test does not reject
sphericity (p > 0.05), the Friedman test otherwise. SciPy and statsmodels have neither the
test nor ε, so they are written here (and tested against MATLAB, R and ezANOVA outputs).

With k conditions, d = k − 1 orthonormal contrasts C (k × d) and the sample covariance Σ̂
(n − 1 degrees of freedom), S = Cᵀ Σ̂ C with eigenvalues λ₁…λ_d:

* W = det S / (tr S / d)^d = Πλ / (mean λ)^d (Mauchly 1940);
* χ² = −(n − 1) ρ ln W, ρ = 1 − (2d² + d + 2)/(6d(n − 1)), df = d(d + 1)/2 − 1, and
  p = P(χ²_df > χ²): the **first-order** value MATLAB's ``mauchly`` and SPSS report; this
  is the p used to choose the test;
* ``p_second_order`` = p + ω₂ [P(χ²_{df+4} > χ²) − p] with
  ω₂ = (d + 2)(d − 1)(d − 2)(2d³ + 6d² + 3k + 2) / (288 ((n − 1) d ρ)²): Anderson's
  second-order term exactly as R's ``stats::mauchly.test`` (and car, ez, afex) evaluate it.
  R writes 3k where Anderson (1958) has 3d; the R form is kept so the value can be checked
  against R. For k ≤ 3 the term vanishes and both p agree;
* ε_GG = (Σλ)² / (d Σλ²) (Greenhouse & Geisser 1959, Box 1954);
* ε_HF = (n d ε_GG − 2) / (d (n − 1 − d ε_GG)) (Huynh & Feldt 1976), capped at 1 as SPSS
  and ez report it; ε_LB = 1/d.

Special cases are explicit, never silently routed: k = 2 gives one contrast, W = 1, p = 1,
ε = 1 and ``trivial=True``; n − 1 < k − 1 (fewer subjects than conditions) makes S
singular for every sample, so :func:`mauchly` raises :class:`SphericityUndefinedError`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import linalg, stats

from analysis._stats.inputs import as_table
from analysis._stats.results import SphericityResult
from analysis.exceptions import SphericityUndefinedError, StatisticsInputError

__all__ = ["contrast_eigenvalues", "epsilons", "mauchly", "mauchly_from_residuals"]

_ROUND_OFF = 1e-20


def contrast_eigenvalues(residuals: np.ndarray, dof: int) -> np.ndarray:
    """Eigenvalues of S = Cᵀ (RᵀR / dof) C for orthonormal contrasts C orthogonal to 1.

    Parameters
    ----------
    residuals : numpy.ndarray
        Shape (n, k): data minus the (group) means of each column.
    dof : int
        Residual degrees of freedom (n − 1 without between-subject groups).

    Returns
    -------
    numpy.ndarray
        The d = k − 1 eigenvalues in ascending order. The residuals are projected on the
        contrasts before squaring, so subject offsets cancel exactly up to round-off of
        order (10⁻¹⁶)² of the total variance; values below 10⁻²⁰ of it are set to 0.
    """
    contrasts = linalg.null_space(np.ones((1, residuals.shape[1])))
    projected = residuals @ contrasts
    eigenvalues = np.linalg.eigvalsh(projected.T @ projected / dof)
    total_variance = float(np.sum(residuals**2)) / dof
    return np.where(eigenvalues <= _ROUND_OFF * total_variance, 0.0, eigenvalues)


def epsilons(eigenvalues: np.ndarray, dof: int) -> tuple[float, float | None]:
    """Greenhouse-Geisser ε and capped Huynh-Feldt ε from the contrast eigenvalues.

    ε_HF = ((dof + 1) d ε_GG − 2) / (d (dof − d ε_GG)), the form of R ``car``/ez, which for
    one group (dof = n − 1) is the Huynh-Feldt formula of the module docstring; it is
    capped at 1 and None when dof < d (its formula is meaningless there).
    """
    d = eigenvalues.size
    gg = float(eigenvalues.sum() ** 2 / (d * np.sum(eigenvalues**2)))
    if dof < d:
        return gg, None
    denominator = d * (dof - d * gg)
    hf = 1.0 if denominator <= 0.0 else min(1.0, ((dof + 1) * d * gg - 2.0) / denominator)
    return gg, float(hf)


def mauchly_from_residuals(residuals: np.ndarray, dof: int) -> SphericityResult:
    """Mauchly's test from residuals with ``dof`` degrees of freedom.

    :func:`mauchly` calls this with the column-centred data and dof = n − 1. With
    between-subject groups, pass the residuals from the group means and dof = n − groups
    (the form of MATLAB ``fitrm``/``mauchly`` and R ``mauchly.test`` on an mlm).
    """
    n, k = residuals.shape
    d = k - 1
    if d < 1:
        raise StatisticsInputError(f"mauchly: needs at least 2 conditions, found {k}")
    if d == 1:
        return SphericityResult(
            W=1.0, chi2=0.0, df=0, p=1.0, p_second_order=1.0, epsilon_gg=1.0,
            epsilon_hf=1.0, epsilon_lb=1.0, n=n, k=k, trivial=True,
            note="k = 2 conditions: a single contrast, so sphericity holds trivially (W = 1)",
        )
    if dof < d:
        raise SphericityUndefinedError(
            f"mauchly: {n} subjects for {k} conditions: Mauchly's test needs n − 1 ≥ k − 1 "
            f"(residual df {dof} < {d}), otherwise the {d}×{d} contrast covariance is "
            f"singular for every sample"
        )
    eigenvalues = contrast_eigenvalues(residuals, dof)
    if eigenvalues.max() <= 0.0:
        raise StatisticsInputError(
            "mauchly: no subject × condition variance (every subject has the same profile "
            "up to an offset); sphericity is undefined"
        )
    gg, hf = epsilons(eigenvalues, dof)
    df = d * (d + 1) // 2 - 1
    rho = 1.0 - (2.0 * d**2 + d + 2.0) / (6.0 * d * dof)
    if eigenvalues.min() <= 0.0:
        w, chi2, p, p2 = 0.0, np.inf, 0.0, 0.0
    else:
        log_w = float(np.sum(np.log(eigenvalues)) - d * np.log(eigenvalues.mean()))
        w, chi2 = float(np.exp(log_w)), -dof * rho * log_w
        p = float(stats.chi2.sf(chi2, df))
        omega2 = ((d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * k + 2)
                  / (288.0 * (dof * d * rho) ** 2))
        p2 = float(p + omega2 * (stats.chi2.sf(chi2, df + 4) - p))
    return SphericityResult(
        W=w, chi2=float(chi2), df=df, p=p, p_second_order=p2, epsilon_gg=gg,
        epsilon_hf=float(hf), epsilon_lb=1.0 / d, n=n, k=k, trivial=False,
        note=f"Mauchly's test of {k} conditions over {n} subjects",
    )


def mauchly(data: ArrayLike | pd.DataFrame, *, nan_policy: str = "raise") -> SphericityResult:
    """Mauchly's test of sphericity of a subjects × conditions table.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        Shape (n subjects, k conditions), k ≥ 2.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops subjects with a missing value (listwise deletion).

    Returns
    -------
    SphericityResult
        ``W``, ``chi2``, ``df``, ``p`` (first order, MATLAB/SPSS), ``p_second_order`` (R),
        ``epsilon_gg``, ``epsilon_hf``, ``epsilon_lb``; ``trivial=True`` for k = 2.

    Raises
    ------
    SphericityUndefinedError
        n − 1 < k − 1: fewer subjects than conditions.
    StatisticsInputError
        Bad shape or values, or no subject × condition variance.
    """
    table = as_table(
        data, what="mauchly", min_rows=2, min_columns=2, nan_policy=nan_policy,
        row_name="subject", column_name="condition",
    )
    values = table.values
    return mauchly_from_residuals(values - values.mean(axis=0), values.shape[0] - 1)
