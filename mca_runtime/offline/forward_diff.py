"""Forward-mode automatic differentiation over NumPy arrays, for the kinematic kernels.

The kernels of :mod:`mca_runtime.simulator.kinematics` and :mod:`mca_runtime.simulator.actuators`
are written on components with a math namespace ``xp``
(:func:`~mca_runtime.simulator.kinematics.cues_terms`,
:func:`~mca_runtime.simulator.actuators.actuator_terms`). Evaluated on :class:`Dual` numbers with
:data:`DUAL_MATH` they return, besides the values, their exact partial derivatives with respect to
the seeded inputs — the linearisation MCA_OFF needs (the role CasADi's symbolic derivatives play in
the thesis, ch. 4.2) from the very formulas that compute the cues and actuator states, so the two
cannot disagree.

A :class:`Dual` holds a value array of shape (N,) and its gradient as a sparse mapping
``input index → partial derivative`` (an array of shape (N,) or a float): most intermediate
quantities depend on a few of the 27 inputs only, so the sparse form does little work.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np

__all__ = ["DUAL_MATH", "Dual", "jacobian", "seed"]

_ONE, _MINUS_ONE = 1.0, -1.0  # identity-compared unit weights of _merge


def _merge(a: dict, b: dict, wa, wb) -> dict:
    """``wa * a + wb * b`` for sparse gradients (weights: arrays or ±1.0).

    Partials are never modified in place, so unit weights share them instead of copying.
    """
    out = dict(a) if wa is _ONE else {key: wa * value for key, value in a.items()}
    for key, value in b.items():
        term = value if wb is _ONE else (-value if wb is _MINUS_ONE else wb * value)
        out[key] = out[key] + term if key in out else term
    return out


class Dual:
    """A value with its partial derivatives with respect to seeded inputs.

    Parameters
    ----------
    value : numpy.ndarray or float
        The value(s), shape (N,).
    grad : dict of int to numpy.ndarray or float
        ``grad[j]`` = ∂value/∂input_j (absent: zero).
    """

    __slots__ = ("grad", "value")

    def __init__(self, value, grad: dict) -> None:
        self.value = value
        self.grad = grad

    def _scaled(self, weight) -> Dual:
        return Dual(self.value * weight, {k: weight * g for k, g in self.grad.items()})

    def __add__(self, other) -> Dual:
        if isinstance(other, Dual):
            return Dual(self.value + other.value, _merge(self.grad, other.grad, _ONE, _ONE))
        return Dual(self.value + other, self.grad)

    __radd__ = __add__

    def __sub__(self, other) -> Dual:
        if isinstance(other, Dual):
            return Dual(self.value - other.value, _merge(self.grad, other.grad, _ONE, _MINUS_ONE))
        return Dual(self.value - other, self.grad)

    def __rsub__(self, other) -> Dual:
        return Dual(other - self.value, {k: -g for k, g in self.grad.items()})

    def __neg__(self) -> Dual:
        return Dual(-self.value, {k: -g for k, g in self.grad.items()})

    def __mul__(self, other) -> Dual:
        if isinstance(other, Dual):
            return Dual(
                self.value * other.value,
                _merge(self.grad, other.grad, other.value, self.value),
            )
        return self._scaled(other)

    __rmul__ = __mul__

    def __truediv__(self, other) -> Dual:
        if isinstance(other, Dual):
            inverse = 1.0 / other.value
            value = self.value * inverse
            return Dual(value, _merge(self.grad, other.grad, inverse, -value * inverse))
        return self._scaled(1.0 / other)

    def __rtruediv__(self, other) -> Dual:
        inverse = 1.0 / self.value
        return Dual(other * inverse, {k: -other * inverse * inverse * g
                                      for k, g in self.grad.items()})


def _unary(function, derivative):
    def apply(x):
        if isinstance(x, Dual):
            slope = derivative(x.value)
            return Dual(function(x.value), {k: slope * g for k, g in x.grad.items()})
        return function(x) if isinstance(x, np.ndarray) else getattr(math, function.__name__)(x)

    return apply


DUAL_MATH = SimpleNamespace(
    cos=_unary(np.cos, lambda x: -np.sin(x)),
    sin=_unary(np.sin, np.cos),
    sqrt=_unary(np.sqrt, lambda x: 0.5 / np.sqrt(x)),
)
"""The ``xp`` namespace of the kernels for :class:`Dual` arguments (cos, sin, sqrt)."""


def seed(values: np.ndarray, offset: int) -> list[Dual]:
    """Independent inputs: column ``j`` of ``values`` (N, n) becomes input ``offset + j``."""
    return [Dual(values[:, j], {offset + j: 1.0}) for j in range(values.shape[1])]


def jacobian(
    outputs: Sequence, inputs: Sequence[int], n_samples: int
) -> tuple[np.ndarray, np.ndarray]:
    """Values and Jacobian of kernel outputs (Duals or constants) w.r.t. selected inputs.

    Parameters
    ----------
    outputs : sequence of Dual or float or numpy.ndarray
        m kernel outputs.
    inputs : sequence of int
        The seeded input indices to differentiate by (their order is the column order); the
        outputs must not depend on any other input.
    n_samples : int
        N.

    Returns
    -------
    values : numpy.ndarray
        Shape (N, m).
    jac : numpy.ndarray
        Shape (N, m, len(inputs)).
    """
    column_of = {index: column for column, index in enumerate(inputs)}
    values = np.empty((len(outputs), n_samples))
    jac = np.zeros((len(outputs), len(inputs), n_samples))  # filled along contiguous rows
    for row, output in enumerate(outputs):
        if isinstance(output, Dual):
            values[row] = output.value
            for index, partial in output.grad.items():
                jac[row, column_of[index]] = partial
        else:
            values[row] = output
    return values.T, np.moveaxis(jac, -1, 0)
