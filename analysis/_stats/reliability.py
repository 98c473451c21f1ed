"""Internal consistency of repeated ratings: Cronbach's α and mean inter-item correlation.

Thesis ch. 6.6.1, 7.5.1, 8.7.1: for each participant the repeated trials of one condition
are the *items* (columns) and the resampled time samples of the continuous rating are the
*cases* (rows). α > 0.7 counts as acceptable; for 0.65-0.7 the mean inter-item correlation
must lie in 0.15-0.50 (the inclusion rules themselves live with the study protocol).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from analysis._stats.inputs import Table, as_table
from analysis.exceptions import StatisticsInputError

__all__ = ["cronbach_alpha", "mean_interitem_correlation"]


def _items(items: ArrayLike | pd.DataFrame, what: str, nan_policy: str) -> Table:
    return as_table(
        items, what=what, min_rows=2, min_columns=2, nan_policy=nan_policy,
        row_name="sample", column_name="item",
    )


def cronbach_alpha(items: ArrayLike | pd.DataFrame, *, nan_policy: str = "raise") -> float:
    r"""Cronbach's α of a cases × items table (Cronbach 1951).

    .. math:: \alpha = \frac{k}{k-1}\left(1 - \frac{\sum_i s_i^2}{s_T^2}\right)

    with the item variances :math:`s_i^2` and the variance :math:`s_T^2` of the row sums.
    Both use the divisor N − 1; α is a ratio, so the divisor N of eq. 6.5 gives the same
    value. Matches R ``psych::alpha`` ``raw_alpha`` and SPSS.

    Parameters
    ----------
    items : array_like or pandas.DataFrame
        Shape (cases, items): rows = time samples, columns = repeated trials; k ≥ 2.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops incomplete rows (listwise deletion); default stops with an error.

    Returns
    -------
    float
        α; may be negative when the items correlate negatively.

    Raises
    ------
    StatisticsInputError
        Bad shape or values, or zero variance of the row sums (α undefined).
    """
    values = _items(items, "cronbach_alpha", nan_policy).values
    k = values.shape[1]
    total_variance = values.sum(axis=1).var(ddof=1)
    if total_variance == 0.0:
        raise StatisticsInputError(
            "cronbach_alpha: the sum over items is constant over all cases; α is undefined"
        )
    return float(k / (k - 1) * (1.0 - values.var(axis=0, ddof=1).sum() / total_variance))


def mean_interitem_correlation(
    items: ArrayLike | pd.DataFrame, *, nan_policy: str = "raise"
) -> float:
    """Mean of the off-diagonal Pearson correlations between the items (columns).

    Thesis ch. 6.6.1 / 7.5.1: the mean of the side diagonals of the trials' correlation
    matrix; equals R ``psych::alpha`` ``average_r`` and ``performance::item_intercor``.

    Parameters
    ----------
    items : array_like or pandas.DataFrame
        Shape (cases, items), k ≥ 2.
    nan_policy : {"raise", "omit"}
        ``"omit"`` drops incomplete rows (listwise deletion).

    Raises
    ------
    StatisticsInputError
        Bad shape or values, or an item that is constant (its correlation is undefined).
    """
    table = _items(items, "mean_interitem_correlation", nan_policy)
    values = table.values
    constant = [table.columns[j] for j in np.flatnonzero(values.std(axis=0) == 0.0)]
    if constant:
        raise StatisticsInputError(
            f"mean_interitem_correlation: {', '.join(constant)} constant over all cases; "
            f"its correlation with the other items is undefined"
        )
    corr = np.corrcoef(values, rowvar=False)
    return float(corr[np.triu_indices_from(corr, k=1)].mean())
