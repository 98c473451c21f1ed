"""Per-step cost of MCA_FILT (filters + tilt + workspace supervision) at 100 Hz.

Each ``FilterMca.step`` is timed over a whole manoeuvre, garbage collector on as in a real
run, both as wall time (``perf_counter_ns``) and as the CPU time of the thread
(``thread_time_ns``: what the step costs, without the time the OS gave other processes —
the number that matters on a shared machine, where wall-time tails are preemption); reported
are p50 / p90 / p99 / max [µs] for

* ``filt``            the default configuration (Table 8.3 open-loop scaling);
* ``filt ch4.4``      scaling 0.3 on every channel (the MCA_MPC/OPT comparison);
* ``filt scaling=1``  unscaled input: the supervision intervenes often (stop/hold/fade);
* ``baseline``        what any supervised MCA pays per sample for its command: the
                      per-sample cues + inverse kinematics + limit check
                      (``cues_sample`` + ``actuator_sample`` + ``check_sample``) of the
                      same commands.

The target is p99 < 200 µs for ``filt``. Each case runs ``--repeats`` times (best p99 is
kept: the machine is shared).

Run: ``.venv/bin/python benchmarks/filter_mca_bench.py [--manoeuvre thesis-urban] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mca_runtime.filter.mca import make_filter_mca
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues_sample
from mca_runtime.simulator.workspace import check_sample

_CASES = {"filt": {}, "filt ch4.4": {"preset": "ch4.4"}, "filt scaling=1": {"scaling": "1"}}


def _time_mca(definition, params, samples):
    mca = make_filter_mca(definition, params)
    wall, cpu = np.empty(len(samples)), np.empty(len(samples))
    commands, stops = [], 0
    for k, sample in enumerate(samples):
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        result = mca.step(sample)
        cpu[k] = time.thread_time_ns() - start_cpu
        wall[k] = time.perf_counter_ns() - start
        commands.append(result.command)
        stops += sum(e.kind == "supervision_stop" for e in result.events)
    return wall / 1000.0, cpu / 1000.0, commands, stops


def _time_baseline(definition, commands):
    wall, cpu = np.empty(len(commands)), np.empty(len(commands))
    for k, c in enumerate(commands):
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        cues_sample(definition, c.pos, c.vel, c.acc)
        states = actuator_sample(definition, c.pos, c.vel, c.acc)
        check_sample(definition, c.pos, c.vel, c.acc, states)
        cpu[k] = time.thread_time_ns() - start_cpu
        wall[k] = time.perf_counter_ns() - start
    return wall / 1000.0, cpu / 1000.0


def _stats(wall, cpu):
    p50, p90, p99 = np.percentile(wall, [50, 90, 99])
    cpu50, cpu99 = np.percentile(cpu, [50, 99])
    return {"p50_us": p50, "p90_us": p90, "p99_us": p99, "max_us": wall.max(),
            "cpu_p50_us": cpu50, "cpu_p99_us": cpu99}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(args.manoeuvre)
    samples = [vehicle.sample(k) for k in range(vehicle.n)]
    results = {}
    for name, params in _CASES.items():
        best = None
        for _ in range(args.repeats):
            wall, cpu, commands, stops = _time_mca(definition, params, samples)
            stats = _stats(wall, cpu) | {"supervision_stops": stops}
            if best is None or stats["p99_us"] < best["p99_us"]:
                best = stats
        results[name] = best
        if name == "filt":
            baseline = min((_stats(*_time_baseline(definition, commands))
                            for _ in range(args.repeats)), key=lambda s: s["p99_us"])
    results["baseline"] = baseline
    if args.json:
        print(json.dumps({"manoeuvre": args.manoeuvre, "samples": vehicle.n,
                          "results": results}, indent=2))
        return
    print(f"MCA_FILT per-step time, {args.manoeuvre} ({vehicle.n} steps), best of "
          f"{args.repeats} runs [µs]")
    print(f"{'':16s} {'wall time':^35s}  {'CPU time':^17s}")
    print(f"{'case':16s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}  {'p50':>8s} "
          f"{'p99':>8s}  stops")
    for name, s in results.items():
        stops = s.get("supervision_stops", "")
        print(f"{name:16s} {s['p50_us']:8.1f} {s['p90_us']:8.1f} {s['p99_us']:8.1f} "
              f"{s['max_us']:8.1f}  {s['cpu_p50_us']:8.1f} {s['cpu_p99_us']:8.1f}  {stops}")


if __name__ == "__main__":
    main()
