"""Quadratic-programming backends of the MPC: one small interface, DAQP and OSQP behind it.

A :class:`QpProblem` is the condensed problem of eq. 7.2 with the slack variables of
eq. 7.3 already appended to the variables::

    min ½ xᵀ H x + gᵀ x    s.t.   lb <= x <= ub,   lower <= A x <= upper

A backend is set up once for a fixed problem shape and then solves one problem per 10 ms
step, reusing what it can (:class:`QpBackend`). It never raises on a bad problem: the result
says whether the solution may be used (:attr:`QpSolution.ok`), and the MPC falls back to its
previous plan when it may not.

* :class:`DaqpBackend` (default) — DAQP, a dual active-set solver made for MPC
  (``daqp.Model``, warm-started by its working set), called only when the unconstrained
  minimiser violates a constraint (:func:`unconstrained_optimum`; ~1 % of the steps).
  DAQP works on the least-distance form ``min ½‖z‖²`` with ``z = R x``, ``H = RᵀR``; it
  computes ``M = A R⁻¹`` row by row in plain C (2.8 ms for 1320 × 104 here). This backend
  does the factorisation itself with LAPACK/BLAS (Cholesky, triangular inverse, one matrix
  product) and hands DAQP the problem with ``H = I``, which DAQP detects as diagonal and
  then only copies and normalises the rows.
  A diagonal, uncoupled trailing block of H (the slack variables) is inverted element-wise.
* :class:`OsqpBackend` — OSQP 1.x (ADMM), set up once; per step only the changed data are
  passed (``q``, ``l``, ``u`` and the values of ``P`` and ``A`` on their fixed sparsity
  pattern), warm-started with the shifted previous solution, bounded by ``time_limit`` and
  ``max_iter``; anything but ``solved`` is reported as not ok. A new ``P`` or ``A`` makes
  OSQP refactorise its KKT matrix, and ``update`` holds the GIL while it does (measured).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import linalg

from mca_runtime.exceptions import McaConfigError

__all__ = [
    "BACKENDS",
    "DaqpBackend",
    "OsqpBackend",
    "QpBackend",
    "QpProblem",
    "QpSolution",
    "make_backend",
    "unconstrained_optimum",
]

_INFINITY = 1e20
"""Bounds beyond this magnitude are treated as absent."""


@dataclass(frozen=True, eq=False)
class QpProblem:
    """One QP: ``min ½ xᵀHx + gᵀx`` s.t. ``lb <= x <= ub``, ``lower <= A x <= upper``.

    Attributes
    ----------
    h : numpy.ndarray
        (n, n) symmetric positive definite Hessian.
    g : numpy.ndarray
        (n,) gradient.
    a : numpy.ndarray
        (m, n) dense constraint matrix.
    lower, upper : numpy.ndarray
        (m,) row bounds.
    lb, ub : numpy.ndarray
        (n,) variable bounds.
    diagonal_tail : int
        Number of trailing variables whose Hessian block is diagonal and uncoupled from the
        others (the slack variables); backends may exploit it.
    a_pattern : numpy.ndarray or None
        (m, n) bool: the entries of ``A`` that can ever be non-zero (fixed over a run; OSQP
        needs a fixed sparsity pattern). ``None``: all.
    """

    h: np.ndarray
    g: np.ndarray
    a: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    diagonal_tail: int = 0
    a_pattern: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.g.size)

    @property
    def m(self) -> int:
        """Number of general constraint rows."""
        return int(self.lower.size)

    def copy(self) -> QpProblem:
        """Return a deep copy (builders reuse their arrays between steps)."""
        return QpProblem(
            self.h.copy(), self.g.copy(), self.a.copy(), self.lower.copy(), self.upper.copy(),
            self.lb.copy(), self.ub.copy(), self.diagonal_tail, self.a_pattern,
        )


@dataclass(frozen=True)
class QpSolution:
    """Result of one solve.

    Attributes
    ----------
    x : numpy.ndarray or None
        The solution (``None`` if none was produced).
    ok : bool
        The solution is optimal (to the solver's tolerances) and may be used.
    status : str
        Solver status in words (``"solved"``, ``"infeasible"``, ``"time_limit"``, ...).
    iterations : int
        Solver iterations.
    solve_ms : float
        Wall time of the backend call (factorisation and solver) [ms].
    """

    x: np.ndarray | None
    ok: bool
    status: str
    iterations: int
    solve_ms: float


class QpBackend(Protocol):
    """A QP solver reused over a run of problems of one shape."""

    name: str

    def solve(self, problem: QpProblem, warm_start: np.ndarray | None = None) -> QpSolution:
        """Solve ``problem``; ``warm_start`` is a guess of ``x`` (may be ignored)."""


def unconstrained_optimum(
    problem: QpProblem, r_inv: np.ndarray, r_inv_tail: np.ndarray
) -> np.ndarray | None:
    """``x = −H⁻¹ g`` if it satisfies every bound and row, else ``None``.

    A feasible unconstrained minimiser of a convex QP is its solution, so an active-set
    solver is needed only when some constraint is violated there. In the MPC that is the
    rule, not the exception: over thesis-urban the constraints were active in ~1 % of the
    steps (they are the safety net; R and S keep the motion inside), and this check
    (two triangular products and one product with A) replaces the whole transform + solve
    in the others.

    Parameters
    ----------
    problem : QpProblem
    r_inv, r_inv_tail : numpy.ndarray
        ``R⁻¹`` of the leading block (``H = RᵀR``) and ``1/√h_ii`` of the diagonal tail.
    """
    lead = problem.n - problem.diagonal_tail
    x = np.empty(problem.n)
    x[:lead] = -(r_inv @ (r_inv.T @ problem.g[:lead]))
    x[lead:] = -(r_inv_tail**2) * problem.g[lead:]
    if np.any(x < problem.lb) or np.any(x > problem.ub):
        return None
    values = problem.a @ x
    if np.any(values < problem.lower) or np.any(values > problem.upper):
        return None
    return x


# --- DAQP ----------------------------------------------------------------------------------

_DAQP_STATUS = {
    1: "solved", 2: "solved", -1: "infeasible", -2: "cycling", -3: "unbounded",
    -4: "iteration_limit", -5: "nonconvex", -6: "initial_infeasible", -7: "time_limit",
}


class DaqpBackend:
    """DAQP on the least-distance form, factorised here with LAPACK (see the module note).

    Parameters
    ----------
    time_limit : float or None
        Solver time limit [s] (DAQP ``time_limit``); ``None``: none.
    iter_limit : int
        DAQP ``iter_limit``.
    shortcut : bool
        Return the unconstrained minimiser when it is feasible (:func:`unconstrained_optimum`)
        without calling DAQP.
    """

    name = "daqp"

    def __init__(
        self, time_limit: float | None = None, iter_limit: int = 1000, shortcut: bool = True
    ) -> None:
        import daqp

        self._daqp = daqp
        self.shortcut = shortcut
        self._model = None
        self._settings: dict[str, float] = {"iter_limit": iter_limit}
        if time_limit is not None:
            self._settings["time_limit"] = float(time_limit)
        self._shape: tuple[int, int] | None = None

    def _allocate(self, problem: QpProblem) -> None:
        finite = (np.abs(problem.lb) < _INFINITY) | (np.abs(problem.ub) < _INFINITY)
        bounded = np.flatnonzero(finite)
        self._bounded = bounded
        self._shape = (problem.m, problem.n)
        rows = bounded.size + problem.m
        self._a_ldp = np.zeros((rows, problem.n))
        self._upper = np.empty(rows)
        self._lower = np.empty(rows)
        self._f = np.empty(problem.n)
        self._model = None

    def solve(self, problem: QpProblem, warm_start: np.ndarray | None = None) -> QpSolution:
        """Factorise, transform and solve; warm start by DAQP's retained working set."""
        start = time.perf_counter()
        if self._shape != (problem.m, problem.n):
            self._allocate(problem)
        n, tail = problem.n, problem.diagonal_tail
        lead = n - tail
        try:
            r_lead = linalg.cholesky(problem.h[:lead, :lead], lower=False, check_finite=False)
        except linalg.LinAlgError:
            return QpSolution(None, False, "nonconvex", 0, _ms(start))
        r_inv, info = linalg.lapack.dtrtri(r_lead, lower=0)
        d_tail = np.diag(problem.h)[lead:]
        if info != 0 or np.any(d_tail <= 0):
            return QpSolution(None, False, "nonconvex", 0, _ms(start))
        r_inv_tail = 1.0 / np.sqrt(d_tail)
        if self.shortcut:
            x = unconstrained_optimum(problem, r_inv, r_inv_tail)
            if x is not None:
                return QpSolution(x, True, "solved", 0, _ms(start))
        # z = R x: objective ½‖z‖² + fᵀz with f = R⁻ᵀ g; rows A R⁻¹; variable bounds: rows
        # of R⁻¹ (R⁻¹ upper triangular, so only its columns from the row's index on).
        f, a_ldp, bounded = self._f, self._a_ldp, self._bounded
        np.matmul(r_inv.T, problem.g[:lead], out=f[:lead])
        np.multiply(r_inv_tail, problem.g[lead:], out=f[lead:])
        k = bounded.size
        lead_rows = bounded[bounded < lead]
        a_ldp[: lead_rows.size, :lead] = r_inv[lead_rows]
        tail_rows = bounded[bounded >= lead]
        a_ldp[np.arange(lead_rows.size, k), tail_rows] = r_inv_tail[tail_rows - lead]
        np.matmul(problem.a[:, :lead], r_inv, out=a_ldp[k:, :lead])
        np.multiply(problem.a[:, lead:], r_inv_tail, out=a_ldp[k:, lead:])
        upper, lower = self._upper, self._lower
        upper[:k], upper[k:] = problem.ub[bounded], problem.upper
        lower[:k], lower[k:] = problem.lb[bounded], problem.lower
        np.clip(upper, -_INFINITY, _INFINITY, out=upper)
        np.clip(lower, -_INFINITY, _INFINITY, out=lower)
        if self._model is None:
            self._model = self._daqp.Model()
            exitflag, _ = self._model.setup(np.eye(n), f, a_ldp, upper, lower)
            self._model.settings = self._settings
        else:  # H stays the identity: only f, the rows and the bounds change
            exitflag = self._model.update(f=f, A=a_ldp, bupper=upper, blower=lower)
        if exitflag < 0:
            status = _DAQP_STATUS.get(exitflag, f"exitflag {exitflag}")
            return QpSolution(None, False, status, 0, _ms(start))
        z, _, exitflag, info = self._model.solve()
        status = _DAQP_STATUS.get(int(exitflag), f"exitflag {int(exitflag)}")
        ok = exitflag > 0 and bool(np.all(np.isfinite(z)))
        x = np.concatenate((r_inv @ z[:lead], r_inv_tail * z[lead:])) if ok else None
        return QpSolution(x, ok, status, int(info["iterations"]), _ms(start))


# --- OSQP ----------------------------------------------------------------------------------


class OsqpBackend:
    """OSQP on the condensed problem (see the module note).

    Parameters
    ----------
    time_limit : float or None
        OSQP ``time_limit`` [s] (the solve phase; the refactorisation in ``update`` is not
        bounded by it); ``None``: none.
    max_iter : int
        OSQP ``max_iter``.
    eps : float
        ``eps_abs = eps_rel``.
    scaling : int
        OSQP Ruiz scaling iterations.
    shortcut : bool
        Return the unconstrained minimiser when it is feasible (:func:`unconstrained_optimum`)
        without calling OSQP.
    """

    name = "osqp"

    def __init__(
        self,
        time_limit: float | None = None,
        max_iter: int = 4000,
        eps: float = 1e-5,
        scaling: int = 10,
        shortcut: bool = True,
    ) -> None:
        import osqp
        from scipy import sparse

        self.shortcut = shortcut
        self._osqp = osqp
        self._sparse = sparse
        self._solver = None
        self._settings = {
            "verbose": False, "eps_abs": eps, "eps_rel": eps, "max_iter": max_iter,
            "scaling": scaling, "polishing": False, "warm_starting": True,
        }
        if time_limit is not None:
            self._settings["time_limit"] = float(time_limit)
        self._shape: tuple[int, int] | None = None

    def _pattern(self, problem: QpProblem):
        n = problem.n
        p_mask = np.triu(np.ones((n, n), dtype=bool))
        a_mask = np.ones((problem.m, n), dtype=bool) if problem.a_pattern is None \
            else problem.a_pattern
        a_mask = np.vstack((np.eye(n, dtype=bool), a_mask))
        p = self._sparse.csc_matrix(p_mask.astype(float))
        a = self._sparse.csc_matrix(a_mask.astype(float))
        p.sort_indices()
        a.sort_indices()
        p_index = (p.indices, np.repeat(np.arange(n), np.diff(p.indptr)))
        a_index = (a.indices, np.repeat(np.arange(n), np.diff(a.indptr)))
        return p, a, p_index, a_index

    def solve(self, problem: QpProblem, warm_start: np.ndarray | None = None) -> QpSolution:
        """Update the changed data, warm start and solve."""
        start = time.perf_counter()
        n = problem.n
        if self.shortcut:
            x = _unconstrained_by_cholesky(problem)
            if x is not None:
                return QpSolution(x, True, "solved", 0, _ms(start))
        a_full = np.vstack((np.eye(n), problem.a))
        lower = np.clip(np.concatenate((problem.lb, problem.lower)), -math.inf, math.inf)
        upper = np.concatenate((problem.ub, problem.upper))
        lower[lower < -_INFINITY] = -math.inf
        upper[upper > _INFINITY] = math.inf
        if self._solver is None or self._shape != (problem.m, n):
            p, a, self._p_index, self._a_index = self._pattern(problem)
            p.data = problem.h[self._p_index]
            a.data = a_full[self._a_index]
            self._solver = self._osqp.OSQP()
            self._solver.setup(p, problem.g, a, lower, upper, **self._settings)
            self._shape = (problem.m, n)
            self._last_h = problem.h.copy()
            self._last_a = a_full
        else:
            update: dict[str, np.ndarray] = {"q": problem.g, "l": lower, "u": upper}
            if not np.array_equal(problem.h, self._last_h):
                update["Px"] = problem.h[self._p_index]
                self._last_h = problem.h.copy()
            if not np.array_equal(a_full, self._last_a):
                update["Ax"] = a_full[self._a_index]
                self._last_a = a_full
            self._solver.update(**update)
        if warm_start is not None:
            self._solver.warm_start(x=warm_start)
        result = self._solver.solve(raise_error=False)
        status = str(result.info.status).lower().replace(" ", "_")
        ok = result.info.status_val == self._osqp.SolverStatus.OSQP_SOLVED
        x = np.array(result.x) if ok else None
        return QpSolution(x, bool(ok), status, int(result.info.iter), _ms(start))


def _unconstrained_by_cholesky(problem: QpProblem) -> np.ndarray | None:
    lead = problem.n - problem.diagonal_tail
    try:
        r = linalg.cholesky(problem.h[:lead, :lead], lower=False, check_finite=False)
    except linalg.LinAlgError:
        return None
    d_tail = np.diag(problem.h)[lead:]
    if np.any(d_tail <= 0):
        return None
    r_inv = linalg.solve_triangular(r, np.eye(lead), check_finite=False)
    return unconstrained_optimum(problem, r_inv, 1.0 / np.sqrt(d_tail))


def _ms(start: float) -> float:
    return 1e3 * (time.perf_counter() - start)


BACKENDS = ("daqp", "osqp")
"""Names accepted by :func:`make_backend`."""


def make_backend(name: str, time_limit: float | None = None) -> QpBackend:
    """Construct the backend ``name`` (one of :data:`BACKENDS`) with a time limit [s]."""
    if name == "daqp":
        return DaqpBackend(time_limit=time_limit)
    if name == "osqp":
        return OsqpBackend(time_limit=time_limit)
    raise McaConfigError(f"solver: expected one of {', '.join(BACKENDS)}, got {name!r}")
