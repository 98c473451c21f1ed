"""Sparse (non-condensed) vs condensed MPC formulation: cost per step, same objective.

The MCA uses the condensed QP (:mod:`mca_runtime.mpc.qp`). This script builds the sparse
form of the same objective (eq. 5.37) for the recorded steps of an MCA_MPC run: the 26
states of every prediction step and the Hu inputs are variables, the dynamics
``x_{i+1} = A_d x_i + B̄_d (M u_i + [0; c; 0])`` are equality rows (their values change with
M every step), outputs ``C x_i + D̄ v_i`` enter the objective directly. Only the input box is
kept as inequality rows (no DoF or actuator rows), so the sparse numbers are a *lower bound*
of what the full sparse problem would cost. It is solved with OSQP (set up once; per step the
values of P and A and the vectors are updated, warm-started), and the condensed problem with
cuelab's DAQP backend; both solutions are compared on the first input.

Run after ``benchmarks/mpc_qp_solvers.py --record-only``:
``.venv/bin/python benchmarks/mpc_sparse_vs_condensed.py [--steps 500]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import sparse
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca
from mca_runtime.mpc.backends import DaqpBackend, QpProblem
from mca_runtime.mpc.model import N_INPUT, N_OUTPUT, N_STATE, N_VIRTUAL
from mca_runtime.mpc.qp import vehicle_maps
from mca_runtime.simulator.definition import load_simulator


class SparseMpc:
    """The sparse QP of eq. 5.37 with input bounds only; one OSQP workspace for all steps."""

    def __init__(self, qp):
        import osqp

        self.qp, self.osqp = qp, osqp
        hp, hu = qp.horizons.prediction, qp.horizons.control
        self.hp, self.hu = hp, hu
        self.n_x, self.n = N_STATE * hp, N_STATE * hp + N_INPUT * hu
        self.solver = None

    def _u_index(self, i):  # input block used at step i (0-based), held beyond Hu
        j = min(i, self.hu - 1)
        return self.n_x + N_INPUT * j

    def matrices(self, lin, x0, u_prev, y_ref, u_max):
        model, w = self.qp.model, self.qp.weights
        hp, hu, n, n_x = self.hp, self.hu, self.n, self.n_x
        m, c_pred = lin.m, model.c_pred
        weights = np.concatenate((w.q, w.r))
        d_m = model.d_virtual @ m  # D̄ M (20, 9)
        offset_v = np.zeros(N_VIRTUAL)
        offset_v[3:6] = lin.offset
        p = sparse.lil_matrix((n, n))
        q = np.zeros(n)
        for i in range(hp):  # ‖C x_i + D̄M u_i + D̄ c̄ − r_i‖²_W
            xs = slice(N_STATE * i, N_STATE * (i + 1))
            us = slice(self._u_index(i), self._u_index(i) + N_INPUT)
            r = np.concatenate((y_ref[i], np.zeros(N_OUTPUT - 6))) - model.d_virtual @ offset_v
            wc, wd = weights[:, None] * c_pred, weights[:, None] * d_m
            p[xs, xs] += 2 * c_pred.T @ wc
            p[xs, us] += 2 * c_pred.T @ wd
            p[us, xs] += 2 * d_m.T @ wc
            p[us, us] += 2 * d_m.T @ wd
            q[xs] += -2 * wc.T @ r
            q[us] += -2 * wd.T @ r
        s, t = np.diag(w.s), np.diag(w.t)
        for j in range(hu):  # ‖u_j‖²_S + ‖u_j − u_{j−1}‖²_T
            us = slice(n_x + N_INPUT * j, n_x + N_INPUT * (j + 1))
            p[us, us] += 2 * (s + t)
            if j > 0:
                prev = slice(n_x + N_INPUT * (j - 1), n_x + N_INPUT * j)
                p[prev, prev] += 2 * t
                p[us, prev] += -2 * t
                p[prev, us] += -2 * t
            else:
                q[us] += -2 * t @ u_prev
        b_m = model.b_d @ m
        a = sparse.lil_matrix((n_x + N_INPUT * hu, n))
        lower = np.zeros(n_x + N_INPUT * hu)
        a[0:N_STATE, 0:N_STATE] = np.eye(N_STATE)  # x_1 = x0
        lower[0:N_STATE] = x0
        for i in range(hp - 1):  # x_{i+1} − A x_i − B̄M u_i = B̄ c̄
            row = slice(N_STATE * (i + 1), N_STATE * (i + 2))
            a[row, N_STATE * (i + 1) : N_STATE * (i + 2)] = np.eye(N_STATE)
            a[row, N_STATE * i : N_STATE * (i + 1)] = -model.a_d
            us = self._u_index(i)
            a[row, us : us + N_INPUT] = -b_m
            lower[row] = model.b_d @ offset_v
        a[n_x:, n_x:] = np.eye(N_INPUT * hu)  # input box
        upper = lower.copy()
        lower[n_x:], upper[n_x:] = -np.tile(u_max, hu), np.tile(u_max, hu)
        return sparse.triu(p.tocsc(), format="csc"), q, a.tocsc(), lower, upper

    def solve(self, lin, x0, u_prev, y_ref, u_max):
        start = time.perf_counter()
        p, q, a, lower, upper = self.matrices(lin, x0, u_prev, y_ref, u_max)
        built = time.perf_counter()
        if self.solver is None:
            self.solver = self.osqp.OSQP()
            self.solver.setup(p, q, a, lower, upper, verbose=False, eps_abs=1e-5, eps_rel=1e-5,
                              max_iter=20000, polishing=False)
            self.pattern = (p.indptr.copy(), p.indices.copy(), a.indptr.copy(), a.indices.copy())
        else:
            self.solver.update(q=q, l=lower, u=upper, Px=p.data, Ax=a.data)
        result = self.solver.solve(raise_error=False)
        end = time.perf_counter()
        u = None if result.x is None else result.x[self.n_x : self.n_x + N_INPUT]
        return u, str(result.info.status), 1e3 * (built - start), 1e3 * (end - built)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--file", type=Path, default=Path("/tmp/mpc_qp_sequence.npz"))
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--start", type=int, default=7200, help="first recorded step")
    args = parser.parse_args()
    threadpool_limits(1, "blas")
    with np.load(args.file) as archive:
        data = {key: archive[key] for key in archive.files}
    params = json.loads(str(data["params"]))
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(str(data["manoeuvre"]))
    qp = make_mca("mpc", definition, params, vehicle).qp
    u_max = 1.0 / qp._scale[qp.families[0].rows][:N_INPUT]
    sparse_mpc, daqp = SparseMpc(qp), DaqpBackend()
    psi_v, gamma_v = vehicle_maps(qp.model, qp.horizons.prediction)  # reference percepts
    times = {"condensed build+solve": [], "sparse build": [], "sparse solve": []}
    difference, statuses = [], {}
    for k in tqdm(range(args.start, args.start + args.steps), file=sys.stderr):
        x, u_prev = data["x"][k], data["u_prev"][k]
        x_vehicle, u_vehicle = data["x_vehicle"][k], data["u_vehicle"][k]
        start = time.perf_counter()
        lin = qp.linearise(x)
        full = qp.build(lin, x, u_prev, x_vehicle, u_vehicle)
        n_u = qp.n_u
        rows = qp.families[0].rows  # the input box
        inputs_only = QpProblem(full.h[:n_u, :n_u], full.g[:n_u], full.a[rows, :n_u],
                                full.lower[rows], full.upper[rows], full.lb[:n_u], full.ub[:n_u])
        condensed = daqp.solve(inputs_only)
        times["condensed build+solve"].append(1e3 * (time.perf_counter() - start))
        y_ref = (psi_v @ x_vehicle + gamma_v @ u_vehicle.ravel()).reshape(-1, 6)
        u_sparse, status, build_ms, solve_ms = sparse_mpc.solve(lin, x, u_prev, y_ref, u_max)
        statuses[status] = statuses.get(status, 0) + 1
        times["sparse build"].append(build_ms)
        times["sparse solve"].append(solve_ms)
        if u_sparse is not None and condensed.ok:
            u_condensed = u_prev + condensed.x[:N_INPUT]
            difference.append(float(np.abs(u_sparse - u_condensed).max()))
    print("input-box-only problems (the sparse form without its DoF/actuator rows):")
    for name, values in times.items():
        values = np.array(values)
        print(f"{name:<24} median {np.median(values):7.3f}  p99 {np.percentile(values, 99):7.3f}"
              f"  max {values.max():7.3f} ms")
    print(f"max |u_sparse − u_condensed| over {len(difference)} steps: {max(difference):.2e}; "
          f"OSQP status {statuses}")
    print(f"sparse: {sparse_mpc.n} variables, {sparse_mpc.n_x + N_INPUT * qp.horizons.control} "
          f"rows; condensed: {qp.n_u} variables, {qp.families[0].rows.stop} rows")


if __name__ == "__main__":
    main()
