"""MCA_OFF on a whole manoeuvre: convergence, wall time, limits, OMI against the online MCAs.

Solves eq. 4.6 for ``--manoeuvre`` (default thesis-urban, 5 min, 30 000 samples) with each
``--preset`` from the neutral pose (no cache), prints the convergence table (objective J,
constraint violation, scaled stationarity, duality measure, barrier parameter, step, time
per iteration), the wall time against the target (≤ 120 s, aim 60 s), the check of the
result with the nonlinear inverse kinematics, and the OMI rms per channel (vehicle minus
simulator cues at the CRP, unscaled reference, Table 4.1 / 7.1) of MCA_OFF next to those of
the online MCAs registered in this checkout (``filt``, ``mpc`` with their defaults).

Run: ``.venv/bin/python benchmarks/offline_bench.py [--manoeuvre thesis-urban]
[--preset D.4 --preset D.5] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import MCA_FACTORIES, make_mca, run_streaming
from mca_runtime.offline.mca import OfflineMcaConfig, solve_offline, vehicle_reference
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace

_CHANNELS = ("f_x", "f_y", "f_z", "omega_x", "omega_y", "omega_z")


def _omi(definition, vehicle, motion) -> list[float]:
    c = cues(definition, motion)
    error = vehicle_reference(vehicle) - np.column_stack([c.f, c.omega])
    return np.sqrt(np.mean(error**2, axis=0)).tolist()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--preset", action="append", help="MCA_OFF weights (repeatable)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    presets = args.preset or ["D.4", "D.5"]
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(args.manoeuvre)
    load = os.getloadavg()[0]
    solves, omi = {}, {}
    for preset in presets:
        started = time.perf_counter()
        solution = solve_offline(definition, vehicle_reference(vehicle), vehicle.t,
                                 OfflineMcaConfig(preset=preset, cache=False),
                                 label=f"MCA off {preset}", progress=not args.json)
        wall = time.perf_counter() - started
        motion = solution.motion
        check = check_workspace(definition, motion.pos, motion.vel, motion.acc)
        solves[preset] = {
            "wall_s": wall, "status": solution.status, "iterations": len(solution.history) - 1,
            "objective": solution.objective, "in_limits": check.all_in_limits,
            "peak_usage": max(check.peak_usage().values()),
            "history": [vars(record) for record in solution.history],
        }
        omi[f"MCA_OFF {preset}"] = _omi(definition, vehicle, motion)
    for kind in ("filt", "mpc"):
        if kind in MCA_FACTORIES:
            run = run_streaming(make_mca(kind, definition, {}, vehicle), vehicle)
            omi[f"MCA_{kind.upper()}"] = _omi(definition, vehicle, run.motion)
    summary = {"manoeuvre": args.manoeuvre, "samples": vehicle.n, "load_average": load,
               "solves": solves, "omi_rms": {k: dict(zip(_CHANNELS, v, strict=True))
                                             for k, v in omi.items()},
               "pending": [k for k in ("filt", "mpc") if k not in MCA_FACTORIES]}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{args.manoeuvre}: {vehicle.n} samples ({vehicle.duration:.1f} s), "
          f"load average {load:.1f} at the start")
    for preset, solve in solves.items():
        print(f"\nMCA_OFF {preset}: {solve['status']} after {solve['iterations']} iterations, "
              f"{solve['wall_s']:.1f} s wall (target <= 120 s, aim 60 s); limits "
              f"{'all held' if solve['in_limits'] else 'EXCEEDED'}, peak usage "
              f"{solve['peak_usage']:.4f}")
        print(f"{'it':>3s} {'objective J':>14s} {'violation':>9s} {'stationar.':>10s} "
              f"{'gap':>9s} {'mu':>9s} {'step':>6s} {'time [s]':>8s}")
        for r in solve["history"]:
            print(f"{r['iteration']:3d} {r['objective']:14.6f} {r['violation']:9.1e} "
                  f"{r['stationarity']:10.2e} {r['gap']:9.2e} {r['mu']:9.2e} {r['step']:6.3f} "
                  f"{r['elapsed']:8.1f}")
    print("\nOMI rms (vehicle - simulator at the CRP) [m/s², rad/s]:")
    print(f"{'':14s}" + "".join(f"{c:>9s}" for c in _CHANNELS))
    for name, values in omi.items():
        print(f"{name:14s}" + "".join(f"{v:9.3f}" for v in values))
    if summary["pending"]:
        print(f"not registered in this checkout: {', '.join(summary['pending'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
