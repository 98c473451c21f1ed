"""The QP sequence of an MCA_MPC run replayed through qpOASES, DAQP and OSQP side by side.

1. *Record*: MCA_MPC (default parameters: Hp/Hu/Hc 150/10/30, all actuator constraints)
   runs over a manoeuvre; per step the inputs of the QP builder (model state, previous
   input, vehicle vestibular state, predicted vehicle inputs) and a SHA-256 of the QP
   (H, g, A, bounds) go to an ``.npz`` (default ``/tmp/mpc_qp_sequence.npz``). The QPs
   themselves would take ~0.9 MB per step; the builder regenerates them bit for bit, and the
   replay checks every hash.
2. *Replay*: every recorded QP is solved by each solver in turn (same process, same QP):

   ``daqp``         cuelab's backend as the MCA uses it: the unconstrained minimiser when it
                    is feasible, else LAPACK Cholesky + least-distance form + ``daqp.Model``
                    warm-started by its working set;
   ``daqp-ldp``     the same without the unconstrained shortcut (DAQP on every QP);
   ``daqp-direct``  ``daqp.Model`` given H and A itself (DAQP factorises in plain C);
   ``osqp``         cuelab's OSQP backend without the shortcut (P and A values updated per
                    step, shifted warm start);
   ``qpoases``      CasADi's ``conic("qpoases")`` (the thesis' solver, dense, hot-started
                    by CasADi), optional: ``pip install casadi`` (the ``bench`` extra);
   ``quadprog``     the reference solution (exact Goldfarb-Idnani, stateless).

   It prints per solver the median/p99/max wall time and thread CPU time per QP [ms] (on a
   shared machine the wall-time tails are preemption by other processes), the status counts, the
   largest deviation from the reference ``max |x − x_ref|`` (ΔU part, and relative to the
   largest |x_ref|), and the ratios of the median and p99 times to DAQP's.

Run: ``.venv/bin/python benchmarks/mpc_qp_solvers.py [--manoeuvre thesis-urban]
[--steps N] [--solvers daqp,daqp-ldp,...] [--record-only | --replay] [--out FILE.json]``
(qpOASES prints its licence banner on stdout; the JSON goes to ``--out``).
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca
from mca_runtime.mpc.backends import DaqpBackend, OsqpBackend, QpProblem
from mca_runtime.simulator.definition import load_simulator

SOLVERS = ("daqp", "daqp-ldp", "daqp-direct", "osqp", "qpoases", "quadprog")


def _digest(problem: QpProblem) -> str:
    hasher = hashlib.sha256()
    for array in (problem.h, problem.g, problem.a, problem.lower, problem.upper, problem.lb,
                  problem.ub):
        hasher.update(np.ascontiguousarray(array).tobytes())
    return hasher.hexdigest()


def record(manoeuvre: str, params: dict, steps: int | None, path: Path) -> None:
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(manoeuvre)
    mca = make_mca("mpc", definition, params, vehicle)
    n = vehicle.n if steps is None else min(steps, vehicle.n)
    inputs = {"x": [], "u_prev": [], "x_vehicle": [], "u_vehicle": []}
    digests = []
    mca.on_qp = lambda problem, _solution: digests.append(_digest(problem))
    mca.reset()
    for k in tqdm(range(n), desc="record", file=sys.stderr, mininterval=0.5):
        job = mca.prepare(vehicle.sample(k))
        for key in inputs:
            inputs[key].append(getattr(job, key))
        mca.commit(job(), vehicle.sample(k))
    np.savez_compressed(path, **{k: np.array(v) for k, v in inputs.items()},
                        digests=np.array(digests), manoeuvre=manoeuvre,
                        params=json.dumps(params))
    print(f"recorded {n} QPs of {manoeuvre} to {path}", file=sys.stderr)


class _DaqpDirect:
    """daqp.Model on the QP as given (H, simple bounds, A): DAQP factorises H and A R⁻¹."""

    name = "daqp-direct"

    def __init__(self):
        import daqp

        self._daqp, self._model = daqp, None

    def solve(self, p: QpProblem):
        upper = np.concatenate((p.ub, p.upper))
        lower = np.concatenate((p.lb, p.lower))
        if self._model is None:
            self._model = self._daqp.Model()
            self._model.setup(p.h, p.g, p.a, upper, lower)
        else:
            self._model.update(H=p.h, f=p.g, A=p.a, bupper=upper, blower=lower)
        x, _, flag, _ = self._model.solve()
        return (x if flag > 0 else None), ("solved" if flag > 0 else f"exitflag {flag}")


class _QpOases:
    """CasADi's qpOASES conic plugin, dense (CasADi hot-starts its SQProblem per call)."""

    name = "qpoases"

    def __init__(self, n: int, m: int):
        import casadi

        self._solver = casadi.conic("mpc", "qpoases", {
            "h": casadi.Sparsity.dense(n, n), "a": casadi.Sparsity.dense(m, n),
        }, {"printLevel": "none", "error_on_fail": False, "sparse": False})

    def solve(self, p: QpProblem):
        out = self._solver(h=p.h, g=p.g, a=p.a, lba=p.lower, uba=p.upper, lbx=p.lb, ubx=p.ub)
        stats = self._solver.stats()
        x = np.asarray(out["x"]).ravel()
        return (x if stats["success"] else None), str(stats.get("return_status", "?"))


class _QuadProg:
    name = "quadprog"

    def solve(self, p: QpProblem):
        import quadprog

        eye = np.eye(p.n)
        c = np.vstack((p.a, -p.a, eye, -eye)).T
        b = np.concatenate((p.lower, -p.upper, p.lb, -p.ub))
        try:
            return quadprog.solve_qp(p.h, -p.g, c, b, 0)[0], "solved"
        except ValueError as error:
            return None, str(error)


class _Backend:
    def __init__(self, backend, name=None):
        self.backend, self.name, self.last = backend, name or backend.name, None

    def solve(self, p: QpProblem):
        warm = None
        if self.last is not None and self.name == "osqp":  # shifted warm start
            warm = self.last.copy()
            n_u = p.n - p.diagonal_tail
            warm[: n_u - 9], warm[n_u - 9 : n_u] = warm[9:n_u], 0.0
        solution = self.backend.solve(p, warm)
        self.last = solution.x
        return solution.x, solution.status


def replay(path: Path, solvers: tuple[str, ...]) -> dict:
    with np.load(path) as archive:  # read once: an npz member is decompressed on every access
        data = {key: archive[key] for key in archive.files}
    params = json.loads(str(data["params"]))
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(str(data["manoeuvre"]))
    mca = make_mca("mpc", definition, params, vehicle)
    qp = mca.qp
    n = len(data["digests"])
    runners = {}
    for name in solvers:
        if name == "daqp":
            runners[name] = _Backend(DaqpBackend())
        elif name == "daqp-ldp":
            runners[name] = _Backend(DaqpBackend(shortcut=False), name)
        elif name == "osqp":
            runners[name] = _Backend(OsqpBackend(shortcut=False))
        elif name == "daqp-direct":
            runners[name] = _DaqpDirect()
        elif name == "qpoases":
            try:
                runners[name] = _QpOases(qp.n, qp.m)
            except ImportError:
                print("qpoases: casadi is not installed (pip install casadi); skipped",
                      file=sys.stderr)
        elif name == "quadprog":
            runners[name] = _QuadProg()
    times = {name: np.empty(n) for name in runners}
    cpu = {name: np.empty(n) for name in runners}
    status = {name: Counter() for name in runners}
    error = {name: np.full(n, np.nan) for name in runners}
    gc.disable()
    for k in tqdm(range(n), desc="replay", file=sys.stderr, mininterval=0.5):
        x = data["x"][k]
        problem = qp.build(qp.linearise(x), x, data["u_prev"][k], data["x_vehicle"][k],
                           data["u_vehicle"][k])
        if _digest(problem) != data["digests"][k]:
            raise SystemExit(f"step {k}: the rebuilt QP differs from the recorded one")
        solutions = {}
        for name, runner in runners.items():
            start, start_cpu = time.perf_counter(), time.thread_time()
            x_opt, state = runner.solve(problem)
            times[name][k] = 1e3 * (time.perf_counter() - start)
            cpu[name][k] = 1e3 * (time.thread_time() - start_cpu)
            status[name][state] += 1
            solutions[name] = x_opt
        reference = solutions.get("quadprog", solutions.get("daqp"))
        if reference is not None:
            scale = max(1.0, float(np.abs(reference[: qp.n_u]).max()))
            for name, x_opt in solutions.items():
                if x_opt is not None:
                    error[name][k] = np.abs(x_opt[: qp.n_u] - reference[: qp.n_u]).max() / scale
        if k % 1000 == 999:
            gc.collect()
    gc.enable()
    base = times.get("daqp")
    base_cpu = cpu.get("daqp")
    result = {"qps": n, "variables": qp.n, "rows": qp.m, "params": params, "solvers": {}}
    for name in runners:
        t, c = times[name], cpu[name]
        entry = {
            "median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
            "max_ms": float(t.max()),
            "cpu_median_ms": float(np.median(c)), "cpu_p99_ms": float(np.percentile(c, 99)),
            "cpu_max_ms": float(c.max()), "status": dict(status[name]),
            "max_rel_error": float(np.nanmax(error[name])) if np.any(np.isfinite(error[name]))
            else None,
            "median_rel_error": float(np.nanmedian(error[name]))
            if np.any(np.isfinite(error[name])) else None,
        }
        if base is not None:
            entry["median_ratio_to_daqp"] = entry["median_ms"] / float(np.median(base))
            entry["p99_ratio_to_daqp"] = entry["p99_ms"] / float(np.percentile(base, 99))
            entry["cpu_median_ratio_to_daqp"] = entry["cpu_median_ms"] / float(np.median(base_cpu))
            entry["cpu_p99_ratio_to_daqp"] = entry["cpu_p99_ms"] / float(
                np.percentile(base_cpu, 99))
        result["solvers"][name] = entry
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--steps", type=int, default=None, help="record only the first N steps")
    parser.add_argument("--solvers", default=",".join(SOLVERS),
                        help=f"comma-separated subset of {', '.join(SOLVERS)}")
    parser.add_argument("--file", type=Path, default=Path("/tmp/mpc_qp_sequence.npz"))
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, help="also write the result as JSON to this file")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--record-only", action="store_true")
    mode.add_argument("--replay", action="store_true", help="replay an existing recording")
    args = parser.parse_args()
    threadpool_limits(1, "blas")  # as in the MCA's steps; also makes the rebuilt QPs bitwise equal
    params = dict(item.split("=", 1) for item in args.param)
    if not args.replay:
        record(args.manoeuvre, params, args.steps, args.file)
    if args.record_only:
        return
    result = replay(args.file, tuple(s for s in args.solvers.split(",") if s))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2))
    for label, prefix, ratio in (("wall time", "", ""), ("thread CPU time", "cpu_", "cpu_")):
        print(f"\n{label} per QP [ms]")
        print(f"{'solver':<12} {'median':>8} {'p99':>8} {'max':>8}  {'×daqp p50':>9} "
              f"{'×daqp p99':>9}  {'max rel err':>11}  status")
        for name, e in result["solvers"].items():
            err = "-" if e["max_rel_error"] is None else f"{e['max_rel_error']:.1e}"
            print(f"{name:<12} {e[prefix + 'median_ms']:8.3f} {e[prefix + 'p99_ms']:8.3f} "
                  f"{e[prefix + 'max_ms']:8.3f}  "
                  f"{e.get(ratio + 'median_ratio_to_daqp', float('nan')):9.1f} "
                  f"{e.get(ratio + 'p99_ratio_to_daqp', float('nan')):9.1f}  {err:>11}  "
                  f"{e['status']}")


if __name__ == "__main__":
    main()
