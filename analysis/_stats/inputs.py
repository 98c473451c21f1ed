"""Coercion and validation of the tables given to :mod:`analysis.stats`.

Every statistic takes "rows = cases (subjects or time samples), columns = conditions (or
items)" as a 2-D array or :class:`pandas.DataFrame`. This module turns that into a float
matrix plus the column and row labels, and rejects bad input with a one-line message that
names the function, what was expected and what was found. Missing values are never dropped
silently: ``nan_policy="raise"`` (default) stops with the labels of the incomplete rows,
``nan_policy="omit"`` drops them and hands their labels back so the result can state it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from analysis.exceptions import StatisticsInputError

__all__ = ["NAN_POLICIES", "Table", "as_pair", "as_table"]

NAN_POLICIES = ("raise", "omit")
_MAX_LISTED = 5


@dataclass(frozen=True)
class Table:
    """A validated, finite float matrix with its labels."""

    values: np.ndarray
    """Shape ``(n_rows, n_columns)``, all finite."""
    columns: tuple[str, ...]
    """Column (condition or item) names."""
    rows: tuple[str, ...]
    """Row (subject or sample) labels."""
    excluded: tuple[str, ...] = ()
    """Labels of the rows dropped for missing values (``nan_policy="omit"``)."""


def _listed(labels: list[str]) -> str:
    shown = ", ".join(labels[:_MAX_LISTED])
    more = len(labels) - _MAX_LISTED
    return shown + (f" and {more} more" if more > 0 else "")


def as_table(
    data: ArrayLike | pd.DataFrame,
    *,
    what: str,
    min_rows: int,
    min_columns: int,
    nan_policy: str = "raise",
    row_name: str = "row",
    column_name: str = "column",
) -> Table:
    """Validate ``data`` (rows = cases, columns = conditions) and return a :class:`Table`.

    Parameters
    ----------
    data : array_like or pandas.DataFrame
        2-D numeric data. DataFrame columns give the column names and its index the row
        labels; for arrays they are ``"<column_name> 1"``, … and ``"<row_name> 0"``, ….
    what : str
        Name of the calling function, used in error messages.
    min_rows, min_columns : int
        Smallest admissible shape (after dropping incomplete rows).
    nan_policy : {"raise", "omit"}
        What to do with rows containing NaN: stop with their labels, or drop them and
        record them in :attr:`Table.excluded`.
    row_name, column_name : str
        Words for rows and columns in messages ("subject", "condition", "sample", "item").

    Raises
    ------
    StatisticsInputError
        Not 2-D, not numeric, infinite values, NaN with ``nan_policy="raise"``, duplicate
        column names, or fewer rows/columns than required.
    """
    if nan_policy not in NAN_POLICIES:
        raise StatisticsInputError(
            f"{what}: nan_policy must be one of {NAN_POLICIES}, got {nan_policy!r}"
        )
    if isinstance(data, pd.DataFrame):
        columns = tuple(str(c) for c in data.columns)
        rows = tuple(str(r) for r in data.index)
        raw = data.to_numpy()
    else:
        raw = np.asarray(data)
        columns = rows = ()
    try:
        values = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise StatisticsInputError(
            f"{what}: expected numeric data, found dtype {np.asarray(raw).dtype}"
        ) from None
    if values.ndim != 2:
        raise StatisticsInputError(
            f"{what}: expected a 2-D table ({row_name}s × {column_name}s), "
            f"found an array of shape {values.shape}"
        )
    if not columns:
        columns = tuple(f"{column_name} {j + 1}" for j in range(values.shape[1]))
        rows = tuple(f"{row_name} {i}" for i in range(values.shape[0]))
    if len(set(columns)) != len(columns):
        raise StatisticsInputError(f"{what}: {column_name} names must be unique, got {columns}")
    if np.isinf(values).any():
        bad = [rows[i] for i in np.flatnonzero(np.isinf(values).any(axis=1))]
        raise StatisticsInputError(f"{what}: infinite values in {row_name}s {_listed(bad)}")
    incomplete = np.isnan(values).any(axis=1)
    excluded: tuple[str, ...] = ()
    if incomplete.any():
        bad = [rows[i] for i in np.flatnonzero(incomplete)]
        if nan_policy == "raise":
            raise StatisticsInputError(
                f"{what}: missing values (NaN) in {row_name}s {_listed(bad)}; complete or "
                f"drop them, or pass nan_policy='omit' to exclude them with a note"
            )
        excluded = tuple(bad)
        values = values[~incomplete]
        rows = tuple(r for r, drop in zip(rows, incomplete, strict=True) if not drop)
    n_rows, n_columns = values.shape
    if n_columns < min_columns:
        raise StatisticsInputError(
            f"{what}: needs at least {min_columns} {column_name}s, found {n_columns}"
        )
    if n_rows < min_rows:
        dropped = f" after excluding {len(excluded)} incomplete" if excluded else ""
        raise StatisticsInputError(
            f"{what}: needs at least {min_rows} {row_name}s, found {n_rows}{dropped}"
        )
    return Table(values=values, columns=columns, rows=rows, excluded=excluded)


def as_pair(
    a: ArrayLike | pd.Series,
    b: ArrayLike | pd.Series,
    *,
    what: str,
    min_rows: int,
    nan_policy: str = "raise",
) -> Table:
    """Validate two paired samples and return them as a two-column :class:`Table`.

    The pairs are matched by position. Series names become the condition names (default
    ``"a"`` and ``"b"``); the index of ``a`` (if a Series) labels the subjects.
    """
    arrays = [np.asarray(x) for x in (a, b)]
    for name, x in zip("ab", arrays, strict=True):
        if x.ndim != 1:
            raise StatisticsInputError(
                f"{what}: {name} must be 1-D (one value per subject), found shape {x.shape}"
            )
    if arrays[0].shape != arrays[1].shape:
        raise StatisticsInputError(
            f"{what}: a and b must be paired (same length), found {arrays[0].size} and "
            f"{arrays[1].size} values"
        )
    names = [
        str(x.name) if isinstance(x, pd.Series) and x.name is not None else default
        for x, default in ((a, "a"), (b, "b"))
    ]
    if names[0] == names[1]:
        names = [f"{names[0]} (a)", f"{names[1]} (b)"]
    index = a.index if isinstance(a, pd.Series) else [f"pair {i}" for i in range(arrays[0].size)]
    frame = pd.DataFrame({names[0]: arrays[0], names[1]: arrays[1]}, index=index)
    return as_table(
        frame, what=what, min_rows=min_rows, min_columns=2, nan_policy=nan_policy,
        row_name="pair", column_name="condition",
    )
