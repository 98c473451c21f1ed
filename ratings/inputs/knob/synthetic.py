"""A knob source that is a function of trial time: the knob of a simulated participant."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ratings.exceptions import RatingInputError

__all__ = ["SyntheticKnobSource"]


class SyntheticKnobSource:
    """Raw values from a function of trial time (simulated participants).

    Parameters
    ----------
    function : callable
        ``function(t) -> raw`` for trial time ``t`` [s]; may return None or NaN.
    block_function : callable, optional
        ``block_function(t) -> raw`` for an array of times (n,) [s]: the same values as an
        array (NaN allowed, no None), for :meth:`Knob.sample_block`.
    """

    def __init__(self, function: Callable[[float], float | None],
                 block_function: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.function = function
        self.block_function = block_function

    def read(self, t: float) -> float | None:
        """Return ``function(t)``."""
        return self.function(t)

    def read_block(self, t: np.ndarray) -> np.ndarray:
        """Return ``block_function(t)``.

        Raises
        ------
        RatingInputError
            No ``block_function`` was given.
        """
        if self.block_function is None:
            raise RatingInputError("synthetic knob: no block function given; it reads one "
                                   "sample at a time")
        return self.block_function(t)
