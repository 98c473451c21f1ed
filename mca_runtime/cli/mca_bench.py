"""``cuelab mca bench``: real-time benchmark of an MCA over a whole manoeuvre."""

from __future__ import annotations

import argparse

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

_DESCRIPTION = """\
Run a whole manoeuvre through an MCA on the 100 Hz runner's stepping path and report the
step time (p50/p99/max in ms, split into model update, QP build and solve for the MPC
kinds), the steps over the 10 ms deadline, the solver status counts, the cue scores on all
six channels (OMI rms of vehicle reference minus simulator cues from the full kinematics,
and the perceived OMI through the vestibular models, each beside a simulator at rest;
false- and missing-cue time shares; the eq. 5.5 terms the MPC model neglects), the peak
usage of every DoF and actuator limit checked with the nonlinear inverse kinematics, and
the MCA's resolved configuration (with --json). By default the steps run back to back
(faster than real time, same commands as a batch run); --realtime paces them at 100 Hz and
sends the previous plan when a step misses its deadline. MCA parameters go with
--param KEY=VALUE (mpc/opt: horizons, solver, weights, normalise, prediction,
reference_limits, time_limit_ms, *_margin, slack_weight, slack_max, tilt_rate_max_deg_s,
angular_acceleration_max_deg_s2, single weights Q.f_x, R.hexapod_phi, ...)."""


def register(commands: CommandRegistry) -> None:
    """Add ``mca bench`` to the ``mca`` group."""
    parser = commands.group("mca").add_parser(
        "bench",
        help="time an MCA over a whole manoeuvre (step times, misses, OMI, limit usage)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--mca", default="mpc", metavar="KIND",
                        help="MCA kind: mpc, opt, filt, ... (default: mpc)")
    parser.add_argument("--manoeuvre", default="thesis-urban", metavar="NAME_OR_FILE",
                        help="shipped manoeuvre name (NAME@K for driver variant K) or file "
                             "(default: thesis-urban)")
    parser.add_argument("--sim", default="dim", metavar="FILE",
                        help="simulator definition (default: dim)")
    parser.add_argument("--horizons", metavar="HP,HU,HC",
                        help="MPC horizons in steps, e.g. 150,10,30 (same as --param horizons)")
    parser.add_argument("--solver", choices=("daqp", "osqp"),
                        help="MPC QP solver (same as --param solver)")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="MCA parameter (repeatable)")
    parser.add_argument("--realtime", action="store_true",
                        help="pace at 100 Hz and enforce the deadline (takes the drive's length)")
    parser.add_argument("--rt-priority", type=int, metavar="N",
                        help="run the loop under SCHED_FIFO priority N (1-99), as on a "
                             "simulator host (needs root or CAP_SYS_NICE)")
    parser.add_argument("--cpu-latency-us", type=int, metavar="N",
                        help="with --realtime: hold a CPU wake-up latency request of N µs "
                             "(/dev/cpu_dma_latency) during the run; 0 keeps idle CPUs "
                             "polling instead of halting, so that the paced loop wakes on time "
                             "(also in a virtual machine); needs root")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(func=_bench)


def _params(args: argparse.Namespace) -> dict[str, str]:
    from mca_runtime.exceptions import McaConfigError

    params: dict[str, str] = {}
    for item in args.param:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise McaConfigError(f"--param: expected KEY=VALUE, got {item!r}")
        params[key.strip()] = value.strip()
    if args.horizons is not None:
        params["horizons"] = args.horizons
    if args.solver is not None:
        params["solver"] = args.solver
    return params


def _bench(args: argparse.Namespace) -> int:
    import json
    import sys

    from tqdm import tqdm

    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.realtime.bench import bench_mca
    from mca_runtime.simulator.definition import load_simulator

    definition = load_simulator(args.sim)
    vehicle = load_manoeuvre(args.manoeuvre)
    params = _params(args)

    def progress(ticks):
        return tqdm(ticks, total=vehicle.n, desc=f"mca bench {args.mca}", unit="step",
                    file=sys.stderr, mininterval=0.5)

    if args.cpu_latency_us is not None and not args.realtime:
        from mca_runtime.exceptions import McaConfigError

        raise McaConfigError("--cpu-latency-us: only with --realtime (a paced run sleeps)")
    result = bench_mca(definition, vehicle, args.mca, params, args.realtime, progress,
                       args.rt_priority, args.cpu_latency_us)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for line in _lines(result):
        print(line)
    return 0


def _lines(result: dict) -> list[str]:
    from mca_runtime.cue_scores import score_lines

    lines = [f"{result['mca']} on {result['manoeuvre']} ({result['simulator']}), "
             f"{result['steps']} steps, {result['mode']} mode, {result['priority']} priority"
             + (f", CPU wake-up latency {result['cpu_latency_us']} µs"
                if result["cpu_latency_us"] is not None else "")]
    if result["qp"]:
        qp = result["qp"]
        lines.append(f"QP: horizons {qp['horizons']}, {qp['variables']} variables, "
                     f"{qp['constraints']} rows, solver {qp['solver']}, weights {qp['weights']}")
    for label in ("step_ms", "step_cpu_ms", "model_update_ms", "qp_build_ms", "solve_ms"):
        stats = result[label]
        if stats:
            lines.append(f"{label:>16}: p50 {stats['p50']:.3f}  p99 {stats['p99']:.3f}  "
                         f"max {stats['max']:.3f} ms")
    lines.append(f"deadline {result['deadline_ms']:.1f} ms: {result['deadline_misses']} "
                 f"steps over, {result['fallbacks_sent']} fallbacks sent")
    lines.append(f"solver status: {result['solver_status']}")
    lines += score_lines(result["scores"])
    limits = result["limits"]
    lines.append(f"limits: {'all within' if limits['in_limits'] else 'EXCEEDED'}; peak DoF "
                 f"usage {limits['max_dof_usage']}, actuator usage {limits['max_actuator_usage']}")
    if limits["first_violation"]:
        lines.append(f"first violation: {limits['first_violation']}")
    machine = result["machine"]
    lines.append(f"machine: {machine['cpus']} CPUs, load average {machine['load_average_1min']:.2f}"
                 + ("" if machine["steal_s"] is None
                    else f", {machine['steal_s']:.2f} s stolen by the hypervisor during the run"))
    return lines
