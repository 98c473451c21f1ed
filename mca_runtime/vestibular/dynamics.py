"""State space, discretisation and responses of the vestibular models (thesis eq. 5.11-5.36).

The models themselves (transfer functions, thesis constants) are in
:mod:`mca_runtime.vestibular.models`.

State space (eq. 5.11-5.19): every axis is realised in controllable canonical form, for a
second-order axis exactly the thesis structure ::

    A_k = [[0, 1], [-1/(τ1 τ2), -(τ1 + τ2)/(τ1 τ2)]],   B_k = [0, 1]ᵀ
    semicircular:  C_k = [-1/(τ1 τ2), -(τ1 + τ2)/(τ1 τ2)],          D_k = 1
    otolith:       C_k = [κ/(τ_L τ_S), κ τ_A/(τ_L τ_S)],              D_k = 0

The typesetting of C in eq. 5.14 and 5.18 is garbled in the thesis (fractions split across
rows; κ lost in the first otolith element); the rows above are derived from the transfer
functions (``H = C (sI - A)⁻¹ B + D``) and verified against ``scipy.signal.ss2tf`` in the
tests. Third- and first-order models (H_semi,1, H_oto,3) use the same canonical form of their
order. The three axes are stacked block-diagonally as ``blkdiag(A_x, A_y, A_z)`` etc., with
the state order ``[x_x, x_y, x_z]`` (each block the canonical states of one axis).

Discretisation is exact for piecewise-constant input (zero-order hold, eq. 5.28-5.29, via
``scipy.signal.cont2discrete``). Outputs at sample k are ``y[k] = C_d x[k] + D_d u[k]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg, signal

from mca_runtime.exceptions import VestibularModelError
from mca_runtime.motion import SAMPLE_TIME
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR, VestibularModel

__all__ = [
    "Start",
    "VestibularFilter",
    "axis_state_space",
    "discretize",
    "euler_max_sample_time",
    "frequency_response",
    "perceive",
    "state_space",
]

Start = Literal["zero", "steady"]
"""Initial state of a filter: at rest, or steady for the first input sample."""


def axis_state_space(
    model: VestibularModel, axis: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state space of one axis in controllable canonical form (eq. 5.12-5.19).

    For ``H(s) = (b_n sⁿ + … + b_0) / (sⁿ + a_{n-1} sⁿ⁻¹ + … + a_0)``::

        A = companion matrix with last row [-a_0, …, -a_{n-1}],   B = [0, …, 0, 1]ᵀ,
        C = [b_0 - b_n a_0, …, b_{n-1} - b_n a_{n-1}],              D = b_n.

    Returns
    -------
    A, B, C, D : numpy.ndarray
        Shapes (n, n), (n, 1), (1, n), (1, 1).
    """
    num, den = model.transfer_function(axis)
    n = den.size - 1
    a = den[:0:-1]  # a_0 … a_{n-1}
    b = num[:0:-1]  # b_0 … b_{n-1}
    A = np.eye(n, k=1)
    A[-1, :] = -a
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    C = (b - num[0] * a)[np.newaxis, :]
    D = np.array([[num[0]]])
    return A, B, C, D


def state_space(model: VestibularModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous 3-axis state space, block-diagonal over x, y, z (eq. 5.11-5.19).

    Returns
    -------
    A, B, C, D : numpy.ndarray
        Shapes (3n, 3n), (3n, 3), (3, 3n), (3, 3) with n = :attr:`VestibularModel.order`;
        ``A_semi`` … ``D_semi`` of eq. 5.12-5.15 for :data:`MPC_SEMICIRCULAR`, ``A_oto`` …
        ``D_oto`` of eq. 5.16-5.19 for :data:`MPC_OTOLITH`.
    """
    blocks = [axis_state_space(model, k) for k in range(3)]
    return tuple(linalg.block_diag(*(blk[i] for blk in blocks)) for i in range(4))  # type: ignore[return-value]


def _check_dt(dt: float) -> float:
    try:
        value = float(dt)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise VestibularModelError(f"dt: expected a sample time > 0 [s], got {dt!r}")
    return value


def discretize(
    model: VestibularModel, dt: float = SAMPLE_TIME
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact (zero-order-hold) discretisation of :func:`state_space` (eq. 5.28-5.29).

    Parameters
    ----------
    model : VestibularModel
    dt : float
        Sample time [s].

    Returns
    -------
    Ad, Bd, Cd, Dd : numpy.ndarray
        ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = Cd x[k] + Dd u[k]``; shapes as
        :func:`state_space`.
    """
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete(state_space(model), _check_dt(dt), method="zoh")
    return Ad, Bd, Cd, Dd


def _signal(value: ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise VestibularModelError(f"{name}: expected an array of shape (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.argwhere(~np.isfinite(array))[0][0])
        raise VestibularModelError(f"{name}: non-finite value at sample {bad}")
    return array


def _simulate(
    system: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], u: np.ndarray, x0: np.ndarray
) -> np.ndarray:
    """Response of ``x[k+1] = Ad x + Bd u, y = Cd x + Dd u`` to the rows of ``u``, vectorised.

    In the Schur basis ``Ad = Q T Qᴴ`` (Q unitary, T upper triangular) each state is a
    first-order recursion driven by the input and the states below it, so the states are
    solved bottom-up, each with one ``scipy.signal.lfilter`` call. Unlike a transfer-function
    filter this keeps the accuracy of the state-space recursion for poles close to z = 1.
    """
    Ad, Bd, Cd, Dd = system
    T, Q = linalg.schur(Ad, output="real")
    if np.any(np.diag(T, k=-1)):  # complex pole pairs: 2x2 blocks, go to the complex form
        T, Q = linalg.rsf2csf(T, Q)
    drive = (Q.conj().T @ Bd) @ u.T  # (n, N): one contiguous row per state
    z0 = Q.conj().T @ x0
    z = np.empty_like(drive)
    for i in range(T.shape[0] - 1, -1, -1):
        g = drive[i] + T[i, i + 1:] @ z[i + 1:]
        z[i], _ = signal.lfilter([0.0, 1.0], [1.0, -T[i, i]], g, zi=z0[i : i + 1])
    return ((Cd @ Q) @ z).real.T + u @ Dd.T


def _steady_state(Ad: np.ndarray, Bd: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """State held by a constant input u0 since ever: ``x = (I - Ad)⁻¹ Bd u0``."""
    return np.linalg.solve(np.eye(Ad.shape[0]) - Ad, Bd @ u0)


def perceive(
    model: VestibularModel,
    physical: ArrayLike,
    dt: float = SAMPLE_TIME,
    *,
    start: Start = "zero",
) -> np.ndarray:
    """Perceived signal of a whole, uniformly sampled signal (vectorised, causal).

    Equals stepping a :class:`VestibularFilter` through the samples (same ZOH-discretised
    state space, eq. 5.26-5.29), computed for all samples at once.

    Parameters
    ----------
    model : VestibularModel
    physical : array_like, shape (N, 3)
        Angular velocity [rad/s] (semicircular) or specific force [m/s²] (otolith).
    dt : float
        Sample time [s].
    start : {"zero", "steady"}
        Initial state: at rest with zero input (``"zero"``), or in steady state for the first
        sample held since ever (``"steady"``; e.g. the otolith under gravity).

    Returns
    -------
    numpy.ndarray
        Perceived signal, shape (N, 3), same unit as the input.
    """
    u = _signal(physical, "physical")
    if start not in ("zero", "steady"):
        raise VestibularModelError(f"start: expected 'zero' or 'steady', got {start!r}")
    system = discretize(model, dt)
    if u.shape[0] == 0:
        return np.empty_like(u)
    x0 = _steady_state(system[0], system[1], u[0]) if start == "steady" else \
        np.zeros(system[0].shape[0])
    return _simulate(system, u, x0)


class VestibularFilter:
    """Stateful, exactly discretised 3-axis vestibular filter for the real-time loop.

    ``step`` does one matrix-vector product ``[x⁺; y] = [[Ad, Bd], [Cd, Dd]] [x; u]``.

    Parameters
    ----------
    model : VestibularModel
    dt : float
        Sample time [s] (default the 100 Hz cycle).
    """

    def __init__(self, model: VestibularModel, dt: float = SAMPLE_TIME) -> None:
        self.model = model
        self.dt = _check_dt(dt)
        Ad, Bd, Cd, Dd = discretize(model, self.dt)
        self._Ad, self._Bd = Ad, Bd
        self._n = Ad.shape[0]
        self._system = np.block([[Ad, Bd], [Cd, Dd]])
        self._xu = np.zeros(self._n + 3)
        self._out = np.empty(self._n + 3)

    @property
    def state(self) -> np.ndarray:
        """Copy of the current state x[k], shape (3n,) (order of :func:`state_space`)."""
        return self._xu[: self._n].copy()

    def reset(self, physical: ArrayLike | None = None) -> None:
        """Reset to rest (``None``) or to the steady state of a constant input, shape (3,)."""
        if physical is None:
            self._xu[:] = 0.0
            return
        u = _signal(np.reshape(np.asarray(physical, dtype=float), (1, -1)), "physical")[0]
        self._xu[: self._n] = _steady_state(self._Ad, self._Bd, u)
        self._xu[self._n:] = 0.0

    def step(self, physical: ArrayLike) -> np.ndarray:
        """Advance one sample.

        Parameters
        ----------
        physical : array_like, shape (3,)
            Input u[k] [rad/s or m/s²].

        Returns
        -------
        numpy.ndarray
            Perceived value y[k], shape (3,).
        """
        if np.shape(physical) != (3,):
            raise VestibularModelError(
                f"physical: expected one sample of shape (3,), got {np.shape(physical)}"
            )
        xu, out = self._xu, self._out
        xu[self._n:] = physical
        np.dot(self._system, xu, out=out)
        xu[: self._n] = out[: self._n]
        return out[self._n:].copy()


def frequency_response(model: VestibularModel, omega: ArrayLike) -> np.ndarray:
    """Complex frequency response H(jω) per axis (Bode diagrams, Fig. 2.12-2.13).

    Parameters
    ----------
    model : VestibularModel
    omega : array_like, shape (M,)
        Angular frequencies [rad/s].

    Returns
    -------
    numpy.ndarray
        Shape (M, 3), complex.
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    return np.column_stack([signal.freqs(*model.transfer_function(k), worN=w)[1]
                            for k in range(3)])


def euler_max_sample_time(
    models: Sequence[VestibularModel] = (MPC_SEMICIRCULAR, MPC_OTOLITH),
) -> float:
    """Largest sample time for which explicit Euler is stable (eq. 5.32-5.36).

    Euler is stable for an eigenvalue λ iff ``|1 + λ T| ≤ 1`` (eq. 5.34), i.e.
    ``T ≤ -2 Re λ / |λ|²``, which is ``2 / |λ|`` for real λ (eq. 5.35). The bound is the
    minimum over the eigenvalues of the combined block-diagonal model (eq. 5.11a). The
    kinematic integrators of eq. 5.25 add eigenvalues 0, which do not restrict T.

    Returns
    -------
    float
        T_samp,max [s]; 0.032 s for the eq. 5.10 defaults (λ = -1/τ_S,oto = -62.5 1/s).
    """
    eigenvalues = np.concatenate([np.linalg.eigvals(state_space(m)[0]) for m in models])
    nonzero = eigenvalues[np.abs(eigenvalues) > 0]
    return float(np.min(-2.0 * nonzero.real / np.abs(nonzero) ** 2))
