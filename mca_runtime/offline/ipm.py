"""Primal-dual interior-point solver of MCA_OFF's optimal control problem (thesis appendix C.3.2).

The thesis solves eq. 4.6 with IPOPT (ch. 4.3); this is an interior-point method of the
same family, specialised to the problem's structure so that a 5-minute manoeuvre (270 000
variables, 3.2 million inequality constraints at 100 Hz) solves in about a minute:

* **Feasible iterates.** Every constraint is an inequality on a sample's 54 bounded
  quantities (:mod:`mca_runtime.offline.ocp`), and the neutral pose at rest satisfies all
  of them strictly. The iterates stay strictly inside every nonlinear DoF and actuator limit
  (the line search checks the actual inverse kinematics), so the constraint violation is
  zero at every iteration and the barrier ``-μ Σ log c`` of eq. C.25 needs no slack
  variables. Each constraint is normalised by the half-width of its bound.
* **Newton step.** With multipliers ``λ`` for the constraints ``c(z) >= 0``, the
  primal-dual Newton system of the barrier problem, condensed onto ``z``, is

      (W + Σ_j (λ_j / c_j) ∇c_j ∇c_jᵀ) Δz = -∇J + Σ_j (μ / c_j) ∇c_j

  with ``W`` the Gauss-Newton Hessian of eq. 4.6 (``2 Σ Jᵀ Q J + 2 R``; the second
  derivatives of the kinematics are left out, which keeps the matrix positive definite).
  Every term couples three consecutive spline blocks only, so the matrix is banded
  (bandwidth 26) and one banded Cholesky factorisation (LAPACK ``pbtrf``) solves it.
* **Barrier parameter.** Mehrotra's predictor-corrector: the affine step (complementarity
  targets 0, same factorisation) gives the centring ``σ = (μ_aff / μ)³``; the step then
  aims at ``λ_j c_j = σ μ - Δc_j Δλ_j`` (μ: mean of ``λ c``), never below a floor of
  ``tolerance / 10`` times the objective per constraint.
* **Line search.** Fraction-to-boundary rule on ``λ`` and on the actual constraint values
  (``c_new >= (1 - τ) c``), Armijo on the barrier merit function ``J - μ Σ log c``; a
  rejected first trial gets up to two second-order corrections (the actuator constraints
  curve with the yaw angles), then backtracking.
* **Stopping.** When the duality measure ``Σ λ_j c_j`` — for a convex problem a bound on
  ``J - J*`` — is below ``tolerance · (1 + |J|)`` and either the scaled stationarity
  residual ``‖∇J - Σ λ_j ∇c_j‖_∞ / max(1, ‖∇J‖_∞)`` is below ``sqrt(tolerance)`` or J has
  changed by less than ``tolerance · |J| / 10`` over the last three iterations (at the
  smallest barrier parameter the last digits of the multipliers only wander).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded

from mca_runtime.exceptions import OfflineSolverError
from mca_runtime.motion import N_DOF
from mca_runtime.offline.ocp import (
    HEXAPOD_INPUTS,
    TRIPOD_INPUTS,
    Linearisation,
    NormalMatrix,
    OfflineProblem,
    cue_values,
    free_gradient,
    linearise,
    objective,
    quantities,
    trajectory,
)
from mca_runtime.process_tuning import single_threaded_blas

__all__ = ["IpmResult", "IpmSettings", "IterationRecord", "solve_ipm"]

_N_DOF_TERMS = 3 * N_DOF  # DoF p, v, a among the 54 quantities
_TRIPOD = slice(_N_DOF_TERMS, _N_DOF_TERMS + 9)
_HEXAPOD = slice(_N_DOF_TERMS + 9, _N_DOF_TERMS + 27)
_DUAL_SAFEGUARD = 1e10  # κ_Σ of IPOPT: λ stays within [μ/(κ c), κ μ/c]
_MAX_BACKTRACKS = 40


@dataclass(frozen=True)
class IpmSettings:
    """Parameters of :func:`solve_ipm`.

    Attributes
    ----------
    tolerance : float
        Relative optimality tolerance (module docstring: duality measure / (1 + |J|)).
    max_iterations : int
        Iteration limit.
    fraction_to_boundary : float
        τ: a step keeps at least ``1 - τ`` of every constraint's and multiplier's distance to
        its bound.
    armijo : float
        Sufficient-decrease constant of the line search.
    """

    tolerance: float = 1e-6
    max_iterations: int = 150
    fraction_to_boundary: float = 0.995
    armijo: float = 1e-4


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of the solver (the convergence history in ``/mca/diagnostics``).

    Attributes
    ----------
    iteration : int
        0 is the starting point.
    objective : float
        J of eq. 4.6 at the iterate.
    violation : float
        Largest excess of any DoF or actuator limit, relative to the limit (0: feasible).
    stationarity : float
        Scaled ``‖∇J - Σ λ ∇c‖_∞`` (module docstring).
    gap : float
        Duality measure ``Σ λ c`` relative to ``1 + |J|``.
    mu : float
        Barrier parameter of the step that led here.
    step : float
        Primal step length of that step (1 = full Newton step).
    elapsed : float
        Wall time since the start of the solve [s].
    """

    iteration: int
    objective: float
    violation: float
    stationarity: float
    gap: float
    mu: float
    step: float
    elapsed: float


@dataclass(frozen=True, eq=False)
class IpmResult:
    """Result of :func:`solve_ipm`.

    Attributes
    ----------
    z : numpy.ndarray
        Free spline coefficients of the solution.
    pos, vel, acc : numpy.ndarray
        Its DoF trajectory, shape (N, 9) each.
    objective : float
        J of eq. 4.6.
    status : str
        ``converged`` or ``max_iterations``.
    history : tuple of IterationRecord
    """

    z: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    objective: float
    status: str
    history: tuple[IterationRecord, ...]

    @property
    def iterations(self) -> int:
        """Number of Newton iterations taken."""
        return len(self.history) - 1


def _margins(problem: OfflineProblem, values: np.ndarray) -> np.ndarray:
    """Normalised constraint values ``c`` (2, N, 54): distance to the lower and upper bound."""
    return np.stack(
        ((values - problem.lower) / problem.scale, (problem.upper - values) / problem.scale)
    )


def _violation(problem: OfflineProblem, values: np.ndarray) -> float:
    """Largest relative excess of the unreduced limits (0 if all hold)."""
    keep = 1.0 - problem.margin
    centre = 0.5 * (problem.upper + problem.lower)
    usage = np.abs(values - centre) / (problem.scale / keep)
    return float(max(0.0, usage.max() - 1.0))


_TRIPOD_INPUTS, _HEXAPOD_INPUTS = np.array(TRIPOD_INPUTS), np.array(HEXAPOD_INPUTS)
_ORDER = np.concatenate([_TRIPOD_INPUTS, _HEXAPOD_INPUTS])
"""Row order of the per-sample Newton matrices: the tripod's 9 quantities, then the hexapod's
18, so that each mechanism's actuator terms are one diagonal block."""
_N_TRIPOD = len(TRIPOD_INPUTS)


_CHUNK = 2048  # samples per block of the Newton-matrix assembly (keeps arrays in cache)


def _weighted_rows(jac_t: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``Σ_i w_i ∂x_i/∂s`` per sample, (N, n), for ``jac_t`` (m, n, N) and ``w`` (N, m)."""
    return np.einsum("ijk,ki->kj", jac_t, weights)


def _jacobian_times(jac_t: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``∂x/∂s · Δs`` per sample, (N, m), for ``jac_t`` (m, n, N) and ``Δs`` (N, n)."""
    return np.einsum("ijk,kj->ki", jac_t, step)


class _Iterate:
    """The primal iterate with its linearisation and the objective's gradient."""

    def __init__(self, problem: OfflineProblem, z: np.ndarray) -> None:
        self.problem = problem
        self.z = z
        self.lin: Linearisation = linearise(problem, z)
        self.c = _margins(problem, self.lin.values)
        lin = self.lin
        # the Jacobians are views of (m, n, N) arrays: work along the contiguous sample axis
        self._cue_t = np.moveaxis(lin.cue_jacobian, 0, -1)
        self._tripod_t = np.moveaxis(lin.tripod_jacobian, 0, -1)
        self._hexapod_t = np.moveaxis(lin.hexapod_jacobian, 0, -1)
        q = problem.weights.q
        self.grad = 2.0 * (
            _weighted_rows(self._cue_t, q * lin.residual) + problem.push_weights * lin.states
        )

    def along(self, per_quantity: np.ndarray) -> np.ndarray:
        """``Σ_x w_x ∇x`` per sample (N, 27) for weights ``w`` (N, 54) on the quantities."""
        out = per_quantity[:, :_N_DOF_TERMS].copy()
        out[:, _TRIPOD_INPUTS] += _weighted_rows(self._tripod_t, per_quantity[:, _TRIPOD])
        out[:, _HEXAPOD_INPUTS] += _weighted_rows(self._hexapod_t, per_quantity[:, _HEXAPOD])
        return out

    def change(self, states_step: np.ndarray) -> np.ndarray:
        """Linearised change of the 54 quantities (N, 54) for a step of the states (N, 27)."""
        return np.concatenate(
            [
                states_step,
                _jacobian_times(self._tripod_t, states_step[:, _TRIPOD_INPUTS]),
                _jacobian_times(self._hexapod_t, states_step[:, _HEXAPOD_INPUTS]),
            ],
            axis=1,
        )

    def newton_matrix(self, sigma: np.ndarray) -> np.ndarray:
        """Band of ``W + Σ_x σ_x ∇x ∇xᵀ`` over the free variables (W: Gauss-Newton Hessian).

        Per sample ``2 Jᵀ Q J + 2 R`` plus the constraint terms, in the row order
        :data:`_ORDER` (each mechanism's actuator block is contiguous), assembled a chunk of
        samples at a time.
        """
        problem, lin = self.problem, self.lin
        q = problem.weights.q
        diagonal = np.arange(len(_ORDER))
        push = 2.0 * problem.push_weights[_ORDER]
        normal = NormalMatrix(problem, _ORDER)
        for start in range(0, problem.n_samples, _CHUNK):
            part = slice(start, start + _CHUNK)
            cue = lin.cue_jacobian[part][:, :, _ORDER]
            m = 2.0 * np.matmul(cue.transpose(0, 2, 1), q[None, :, None] * cue)
            m[:, diagonal, diagonal] += push + sigma[part][:, _ORDER]
            for block, jac, columns in (
                (slice(0, _N_TRIPOD), lin.tripod_jacobian, _TRIPOD),
                (slice(_N_TRIPOD, None), lin.hexapod_jacobian, _HEXAPOD),
            ):
                g = np.ascontiguousarray(jac[part])
                m[:, block, block] += np.matmul(g.transpose(0, 2, 1),
                                                sigma[part][:, columns, None] * g)
            normal.add(start, m)
        return normal.band()


def _evaluate(problem: OfflineProblem, z: np.ndarray) -> tuple[float, np.ndarray]:
    """J and the normalised constraint values at ``z`` (no derivatives: the line search)."""
    pos, vel, acc = trajectory(z, problem.n_samples, problem.dt)
    values = quantities(problem, pos, vel, acc)
    return objective(problem, pos, vel, acc, cue_values(problem, pos, vel, acc)), _margins(
        problem, values
    )


def _fraction_to_boundary(x: np.ndarray, dx: np.ndarray, tau: float) -> float:
    """Largest α ≤ 1 with ``x + α dx >= (1 - τ) x`` (x > 0)."""
    shrinking = dx < 0
    if not np.any(shrinking):
        return 1.0
    return float(min(1.0, tau * np.min(-x[shrinking] / dx[shrinking])))


class _Newton:
    """The factorised Newton system of one iteration (module docstring)."""

    def __init__(self, problem: OfflineProblem, current: _Iterate, lam: np.ndarray,
                 iteration: int) -> None:
        self.problem, self.current, self.c = problem, current, current.c
        sigma = (lam[0] / self.c[0] + lam[1] / self.c[1]) / (problem.scale * problem.scale)
        matrix = current.newton_matrix(sigma)
        try:
            self.factor = cholesky_banded(matrix, lower=True, check_finite=False)
        except LinAlgError:
            raise OfflineSolverError(
                f"MCA off: Newton matrix not positive definite at iteration {iteration}"
            ) from None

    def step(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Primal step for the complementarity targets ``λ (c + Δc) = target``.

        Returns the step ``Δz``, the linearised constraint change ``Δc`` (2, N, 54) and the
        objective's directional derivative ``∇Jᵀ Δz``.
        """
        problem, c = self.problem, self.c
        barrier = (target[0] / c[0] - target[1] / c[1]) / problem.scale
        rhs = free_gradient(problem, self.current.along(barrier) - self.current.grad)
        dz = cho_solve_banded((self.factor, True), rhs, check_finite=False)
        dstates = np.concatenate(trajectory(dz, problem.n_samples, problem.dt), axis=1)
        dx = self.current.change(dstates)
        slope = float(np.sum(self.current.grad * dstates))
        return dz, np.stack((dx / problem.scale, -dx / problem.scale)), slope

    def targets(self, lam: np.ndarray, floor: float) -> tuple[float, np.ndarray]:
        """Barrier parameter and complementarity targets by Mehrotra's predictor-corrector.

        The affine step (targets 0) shows how far complementarity can fall this iteration:
        ``σ = (μ_aff / μ)³`` with ``μ`` the mean of ``λ c`` and ``μ_aff`` its mean after the
        longest affine step inside the bounds; the targets ``σ μ - Δc_aff Δλ_aff`` add
        Mehrotra's second-order term.
        """
        c = self.c
        _, dc, _ = self.step(np.zeros(c.shape))
        dlam = -lam - lam * dc / c
        alpha_primal = _fraction_to_boundary(c, dc, 1.0)
        alpha_dual = _fraction_to_boundary(lam, dlam, 1.0)
        mean = float(np.mean(lam * c))
        affine = float(np.mean((c + alpha_primal * dc) * (lam + alpha_dual * dlam)))
        mu = max((affine / mean) ** 3 * mean, floor)
        return mu, mu - dc * dlam


@dataclass(frozen=True, eq=False)
class _Step:
    """An accepted step: new point, its constraint values, the direction's Δc and targets."""

    z: np.ndarray
    c: np.ndarray
    alpha: float
    dc: np.ndarray
    target: np.ndarray


def _line_search(problem: OfflineProblem, newton: _Newton, lam: np.ndarray, mu: float,
                 target: np.ndarray, settings: IpmSettings, iteration: int) -> _Step:
    """Step along the Newton direction, with second-order corrections for curved constraints.

    The trial point must keep ``c_new >= (1 - τ) c`` for every constraint and decrease the
    barrier merit ``J - μ Σ log c`` (Armijo); a direction that does not descend on it
    (possible with Mehrotra's targets) is replaced by the centred one (targets μ). If the
    first trial fails, up to two second-order corrections are tried (the scheme of IPOPT,
    Wächter & Biegler 2006, sec. 2.4): the linearisation error of every constraint at the
    trial point, ``e = c(z + α Δz) - c - α ∇cᵀ Δz``, is moved into the complementarity
    targets, ``λ (c + ∇cᵀ Δz + e) = target``, and the system is solved again with the same
    factorisation, so that the step bends around the constraints' curvature (actuator
    lengths are not linear in the yaw angles). Then plain backtracking along the first
    direction.
    """
    tau = settings.fraction_to_boundary
    z, c = newton.current.z, newton.c
    dz, dc, objective_slope = newton.step(target)
    slope = objective_slope - mu * float(np.sum(dc / c))
    if slope >= 0.0:
        target = np.full(c.shape, mu)
        dz, dc, objective_slope = newton.step(target)
        slope = objective_slope - mu * float(np.sum(dc / c))
    merit = newton.current.lin.objective - mu * np.sum(np.log(c))
    alpha = _fraction_to_boundary(c, dc, tau)

    def trial(direction: np.ndarray, step: float, decrease: float) -> tuple[bool, np.ndarray]:
        value, c_trial = _evaluate(problem, z + step * direction)
        if not np.all(c_trial >= (1.0 - tau) * c):
            return False, c_trial
        merit_trial = value - mu * np.sum(np.log(c_trial))
        return bool(merit_trial <= merit + settings.armijo * decrease * slope), c_trial

    ok, c_trial = trial(dz, alpha, alpha)
    if ok:
        return _Step(z + alpha * dz, c_trial, alpha, dc, target)
    corrected, error = target, c_trial - c - alpha * dc
    for _ in range(2):
        corrected = corrected - lam * error
        dz_soc, dc_soc, _ = newton.step(corrected)
        step = _fraction_to_boundary(c, dc_soc, tau)
        ok, c_soc = trial(dz_soc, step, alpha)
        if ok:
            return _Step(z + step * dz_soc, c_soc, step, dc_soc, corrected)
        error = c_soc - c - step * dc_soc
    for _ in range(_MAX_BACKTRACKS):
        alpha *= 0.5
        ok, c_trial = trial(dz, alpha, alpha)
        if ok:
            return _Step(z + alpha * dz, c_trial, alpha, dc, target)
    raise OfflineSolverError(f"MCA off: line search found no step at iteration {iteration}")


def _stalled(history: list[IterationRecord], settings: IpmSettings) -> bool:
    """J changed by less than tolerance · |J| / 10 over the last three iterations."""
    if len(history) < 4:
        return False
    change = abs(history[-4].objective - history[-1].objective)
    return change <= 0.1 * settings.tolerance * abs(history[-1].objective)


def solve_ipm(
    problem: OfflineProblem,
    settings: IpmSettings | None = None,
    progress: Callable[[IterationRecord], None] | None = None,
) -> IpmResult:
    """Solve the optimal control problem from the neutral pose at rest (module docstring).

    BLAS runs single-threaded meanwhile: the solver's matrix products are many and small,
    and threaded BLAS spends more time synchronising than computing on them (a 5-minute
    manoeuvre took twice as long with two threads on the 2-core lab machine).

    Parameters
    ----------
    problem : OfflineProblem
    settings : IpmSettings, optional
    progress : callable, optional
        Called with each :class:`IterationRecord` as it is made (progress output).

    Returns
    -------
    IpmResult

    Raises
    ------
    OfflineSolverError
        If the Newton matrix is not positive definite or the line search finds no step.
    """
    with single_threaded_blas():
        return _solve(problem, settings or IpmSettings(), progress)


def _solve(
    problem: OfflineProblem,
    settings: IpmSettings,
    progress: Callable[[IterationRecord], None] | None,
) -> IpmResult:
    start = time.perf_counter()
    tau = settings.fraction_to_boundary
    scale = problem.scale
    current = _Iterate(problem, np.zeros(problem.n_variables))
    if np.any(current.c <= 0.0):
        raise OfflineSolverError(
            "MCA off: the neutral pose at rest violates a limit after the margin"
        )
    mu = max(1e-2, abs(current.lin.objective) / current.c.size)
    lam = mu / current.c
    history: list[IterationRecord] = []
    status = "max_iterations"
    step = 0.0

    def record(iteration: int, mu_used: float) -> IterationRecord:
        nu = (lam[0] - lam[1]) / scale
        gradient = free_gradient(problem, current.grad)
        residual = gradient - free_gradient(problem, current.along(nu))
        stationarity = float(np.abs(residual).max() / max(1.0, np.abs(gradient).max()))
        gap = float(np.sum(lam * current.c) / (1.0 + abs(current.lin.objective)))
        entry = IterationRecord(
            iteration=iteration,
            objective=current.lin.objective,
            violation=_violation(problem, current.lin.values),
            stationarity=stationarity,
            gap=gap,
            mu=mu_used,
            step=step,
            elapsed=time.perf_counter() - start,
        )
        history.append(entry)
        if progress is not None:
            progress(entry)
        return entry

    entry = record(0, mu)
    for iteration in range(1, settings.max_iterations + 1):
        c = current.c
        mu_floor = 0.1 * settings.tolerance * (1.0 + abs(current.lin.objective)) / c.size
        newton = _Newton(problem, current, lam, iteration)
        mu, target = newton.targets(lam, mu_floor)
        accepted = _line_search(problem, newton, lam, mu, target, settings, iteration)
        dlam = (accepted.target - lam * c - lam * accepted.dc) / c
        alpha_dual = _fraction_to_boundary(lam, dlam, tau)
        step = accepted.alpha
        current = _Iterate(problem, accepted.z)
        lam = lam + alpha_dual * dlam
        lam = np.clip(lam, mu / (_DUAL_SAFEGUARD * current.c), _DUAL_SAFEGUARD * mu / current.c)
        entry = record(iteration, mu)
        if entry.gap <= settings.tolerance and (
            entry.stationarity <= math.sqrt(settings.tolerance) or _stalled(history, settings)
        ):
            status = "converged"
            break
    pos, vel, acc = trajectory(current.z, problem.n_samples, problem.dt)
    return IpmResult(current.z, pos, vel, acc, entry.objective, status, tuple(history))
