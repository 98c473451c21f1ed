"""Cost of the simulator kinematics per 100 Hz sample: cues + inverse kinematics + check.

Three ways to evaluate one command (cues at the CRP eq. 2.10/2.17, actuator lengths,
velocities and accelerations eq. 2.22-2.32, workspace check of DoF and actuator limits):

* per-sample path   ``cues_sample`` + ``actuator_sample`` + ``check_sample`` (Python floats);
* baseline          the batch functions called with one sample (numpy arrays of shape (1, 9));
* batch amortised   the batch functions on a whole trajectory, divided by its length.

Run: ``.venv/bin/python benchmarks/kinematics_bench.py [--samples N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mca_runtime.simulator.actuators import actuator_sample, actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import angular_velocity, cues_sample, specific_force
from mca_runtime.simulator.workspace import check_sample, check_workspace


def _commands(definition, n, seed=0):
    rng = np.random.default_rng(seed)
    limits = definition.dof_limits
    return tuple(
        0.3 * rng.uniform(-1, 1, (n, 9)) * level
        for level in (limits.position, limits.velocity, limits.acceleration)
    )


def _per_sample(definition, pos, vel, acc):
    times = np.empty(len(pos))
    for k in range(len(pos)):
        p, v, a = pos[k], vel[k], acc[k]  # numpy rows, as a SimCommand carries them
        start = time.perf_counter_ns()
        cues_sample(definition, p, v, a)
        states = actuator_sample(definition, p, v, a)
        check_sample(definition, p, v, a, states)
        times[k] = time.perf_counter_ns() - start
    return times / 1000.0


def _batch_one_sample(definition, pos, vel, acc):
    times = np.empty(len(pos))
    for k in range(len(pos)):
        p, v, a = pos[k : k + 1], vel[k : k + 1], acc[k : k + 1]
        start = time.perf_counter_ns()
        specific_force(definition, p, v, a)
        angular_velocity(p, v)
        states = actuator_states(definition, p, v, a)
        check_workspace(definition, p, v, a, states)
        times[k] = time.perf_counter_ns() - start
    return times / 1000.0


def _batch(definition, pos, vel, acc, repeats=5):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter_ns()
        specific_force(definition, pos, vel, acc)
        angular_velocity(pos, vel)
        states = actuator_states(definition, pos, vel, acc)
        check_workspace(definition, pos, vel, acc, states)
        best = min(best, time.perf_counter_ns() - start)
    return best / 1000.0 / len(pos)


def _parts(definition, pos, vel, acc):
    results = {}
    n = len(pos)
    for name, call in (
        ("cues_sample", lambda p, v, a: cues_sample(definition, p, v, a)),
        ("actuator_sample", lambda p, v, a: actuator_sample(definition, p, v, a)),
    ):
        times = np.empty(n)
        for k in range(n):
            start = time.perf_counter_ns()
            call(pos[k], vel[k], acc[k])
            times[k] = time.perf_counter_ns() - start
        results[name] = times / 1000.0
    states = [actuator_sample(definition, pos[k], vel[k], acc[k]) for k in range(n)]
    times = np.empty(n)
    for k in range(n):
        start = time.perf_counter_ns()
        check_sample(definition, pos[k], vel[k], acc[k], states[k])
        times[k] = time.perf_counter_ns() - start
    results["check_sample"] = times / 1000.0
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000, help="commands to time")
    args = parser.parse_args()
    definition = load_simulator("dim")
    pos, vel, acc = _commands(definition, args.samples)
    _per_sample(definition, pos[:500], vel[:500], acc[:500])  # warm-up (caches, imports)
    _batch_one_sample(definition, pos[:200], vel[:200], acc[:200])

    def row(label, times):
        p50, p99 = np.percentile(times, [50, 99])
        print(f"  {label:<34} p50 {p50:7.1f} µs   p99 {p99:7.1f} µs   mean {times.mean():7.1f} µs")

    print(f"cues + IK + check per sample, {args.samples} random commands (simulator 'dim'):")
    row("per-sample path (floats)", _per_sample(definition, pos, vel, acc))
    n_baseline = min(args.samples, 5000)
    row(
        "baseline: batch functions, N = 1",
        _batch_one_sample(definition, pos[:n_baseline], vel[:n_baseline], acc[:n_baseline]),
    )
    print(
        f"  {'batch, amortised over N = ' + str(args.samples):<34} "
        f"{_batch(definition, pos, vel, acc):.2f} µs per sample"
    )
    print("parts of the per-sample path:")
    for name, times in _parts(definition, pos, vel, acc).items():
        row(name, times)


if __name__ == "__main__":
    main()
