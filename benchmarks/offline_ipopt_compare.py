"""MCA_OFF: cuelab's banded interior-point solver against CasADi + IPOPT (the thesis' toolchain).

Both solve the *same* discretised problem (eq. 4.6 at 100 Hz on a manoeuvre excerpt, Table
D.5 weights by default, DoF and nonlinear actuator limits with the same margin), formulated
independently:

* cuelab (:mod:`mca_runtime.offline.ipm`): spline coefficients as variables (the Euler
  relations hold by construction), banded Gauss-Newton primal-dual interior point;
* CasADi/IPOPT: the thesis' multiple-shooting form — the 27 DoF positions, velocities and
  accelerations of every sample as variables, the discrete integration relations as
  equality constraints (``v[i] - v[i-1] = T a[i]``, ``p[i] - p[i-1] = T (v[i] + v[i-1])/2``,
  start at rest at the neutral pose, end at rest), the actuator states (eq. 4.2-4.5) as
  nonlinear constraints, exact Hessian by CasADi's algorithmic differentiation, MUMPS.

The cues and actuator states are built by the same kernels
(:func:`~mca_runtime.simulator.kinematics.cues_terms`,
:func:`~mca_runtime.simulator.actuators.actuator_terms`), evaluated on CasADi symbols. Prints both
objectives (re-evaluated by the same function), the constraint violations checked by
:func:`~mca_runtime.simulator.workspace.check_workspace`, and the wall times.

Needs the optional ``bench`` extra: ``pip install -c constraints.txt casadi``.

Usage::

    python benchmarks/offline_ipopt_compare.py [--manoeuvre thesis-urban] [--start 60]
        [--duration 60] [--preset D.5] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from types import SimpleNamespace

import numpy as np

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.motion import N_DOF, SAMPLE_TIME
from mca_runtime.offline.ipm import IpmSettings, solve_ipm
from mca_runtime.offline.ocp import load_offline_weights, objective, offline_problem
from mca_runtime.simulator.actuators import actuator_terms
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues_terms
from mca_runtime.simulator.workspace import check_workspace


def solve_ipopt(problem, tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    import casadi as ca

    xp = SimpleNamespace(cos=ca.cos, sin=ca.sin, sqrt=ca.sqrt)
    n, dt = problem.n_samples, problem.dt
    x = ca.SX.sym("x", 3 * N_DOF)
    p, v, a = ([x[i] for i in range(k * N_DOF, (k + 1) * N_DOF)] for k in range(3))
    f, omega = cues_terms(xp, problem.definition, p, v, a)
    states = actuator_terms(xp, problem.definition, p, v, a)
    cue = ca.Function("cue", [x], [ca.vertcat(*f, *omega)])
    actuators = ca.Function("act", [x], [ca.vertcat(*(s for level in states for s in level))])

    w = ca.MX.sym("w", 3 * N_DOF, n)
    q = ca.DM(problem.weights.q)
    r = ca.DM(problem.push_weights)
    error = cue.map(n)(w) - ca.DM(problem.reference.T)
    cost = ca.sum2(ca.sum1(ca.repmat(q, 1, n) * error**2)) + ca.sum2(
        ca.sum1(ca.repmat(r, 1, n) * w**2)
    )
    pos, vel, acc = w[0:9, :], w[9:18, :], w[18:27, :]
    integration = ca.vertcat(
        vel[:, 1:] - vel[:, :-1] - dt * acc[:, 1:],
        pos[:, 1:] - pos[:, :-1] - 0.5 * dt * (vel[:, 1:] + vel[:, :-1]),
    )
    act = actuators.map(n)(w)
    g = ca.vertcat(ca.vec(integration), ca.vec(act))
    low, high = problem.lower, problem.upper
    lbx = np.repeat(low[:27, None], n, axis=1)
    ubx = np.repeat(high[:27, None], n, axis=1)
    lbx[:, 0] = ubx[:, 0] = 0.0  # neutral pose at rest
    lbx[9:18, -1] = ubx[9:18, -1] = 0.0  # at rest at the end
    n_eq = 2 * N_DOF * (n - 1)
    lbg = np.concatenate([np.zeros(n_eq), np.repeat(low[27:, None], n, axis=1).T.ravel()])
    ubg = np.concatenate([np.zeros(n_eq), np.repeat(high[27:, None], n, axis=1).T.ravel()])
    solver = ca.nlpsol(
        "mca_off", "ipopt", {"x": ca.vec(w), "f": cost, "g": g},
        {"ipopt.tol": tolerance, "ipopt.max_iter": 3000, "ipopt.print_level": 5,
         "ipopt.linear_solver": "mumps", "print_time": False},
    )
    result = solver(x0=np.zeros(3 * N_DOF * n), lbx=lbx.T.ravel(),
                    ubx=ubx.T.ravel(), lbg=lbg, ubg=ubg)
    stats = solver.stats()
    solution = np.asarray(result["x"]).reshape(n, 3 * N_DOF)
    return solution[:, :9], solution[:, 9:18], solution[:, 18:], stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--start", type=float, default=60.0, help="excerpt start [s]")
    parser.add_argument("--duration", type=float, default=60.0, help="excerpt length [s]")
    parser.add_argument("--preset", default="D.5", help="MCA_OFF weights (D.4, D.5, D.6)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        import casadi  # noqa: F401
    except ImportError:
        print("needs casadi: pip install -c constraints.txt casadi", file=sys.stderr)
        return 2
    definition = load_simulator("dim")
    motion = load_manoeuvre(args.manoeuvre)
    first = round(args.start / SAMPLE_TIME)
    part = slice(first, first + round(args.duration / SAMPLE_TIME))
    reference = np.column_stack([motion.f[part], motion.omega[part]])
    problem = offline_problem(definition, reference, load_offline_weights(args.preset))

    started = time.perf_counter()
    ours = solve_ipm(problem, IpmSettings(tolerance=1e-7))
    ours_time = time.perf_counter() - started
    started = time.perf_counter()
    pos, vel, acc, stats = solve_ipopt(problem, 1e-8)
    ipopt_time = time.perf_counter() - started

    rows = {}
    for name, trajectory, seconds, detail in (
        ("cuelab-ipm", (ours.pos, ours.vel, ours.acc), ours_time,
         f"{ours.iterations} iterations, {ours.status}"),
        ("casadi-ipopt", (pos, vel, acc), ipopt_time,
         f"{stats['iter_count']} iterations, {stats['return_status']}"),
    ):
        check = check_workspace(definition, *trajectory)
        peak = max(check.peak_usage().values())
        rows[name] = {
            "objective": objective(problem, *trajectory),
            "violation": max(0.0, peak - 1.0),
            "peak_usage": peak,
            "in_limits": check.all_in_limits,
            "time_s": seconds,
            "detail": detail,
        }
    difference = rows["cuelab-ipm"]["objective"] / rows["casadi-ipopt"]["objective"] - 1.0
    integration = float(np.max(np.abs(np.diff(vel, axis=0) - SAMPLE_TIME * acc[1:])))
    summary = {
        "manoeuvre": args.manoeuvre, "excerpt_s": [args.start, args.start + args.duration],
        "samples": problem.n_samples, "weights": args.preset, "solvers": rows,
        "objective_difference": difference, "ipopt_integration_residual": integration,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{args.manoeuvre} {args.start:g}-{args.start + args.duration:g} s "
          f"({problem.n_samples} samples), weights {args.preset}")
    print(f"{'solver':14s} {'objective J':>14s} {'violation':>10s} {'peak usage':>10s} "
          f"{'time [s]':>9s}  detail")
    for name, row in rows.items():
        print(f"{name:14s} {row['objective']:14.6f} {row['violation']:10.2e} "
              f"{row['peak_usage']:10.6f} {row['time_s']:9.1f}  {row['detail']}")
    print(f"objective difference (cuelab / IPOPT - 1): {100 * difference:+.4f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
