"""Where the paced MPC runner's rare deadline misses come from (issue 4 diagnosis).

Runs the first ``--ticks`` cycles of thesis-urban through the 100 Hz runner in real time
(MCA_MPC, defaults) in one of four variants and prints how many steps took over 5 ms and
over 9.5 ms, the misses, and for ``timed`` the worker's wake-up (submit → job start) and
job times:

* ``built``  — the runner as shipped: the step's job runs in the worker thread;
* ``timed``  — the same, with the job's start and end time-stamped in the worker;
* ``inline`` — the job runs in the loop thread (an executor that runs it on submit), so a
  late step cannot be replaced by the fallback: only the step times are meaningful;
* ``sleep``  — no MCA at all: a bare loop that sleeps to the next 10 ms tick and measures
  how late it woke (the floor any paced loop on this machine has); ``--busy-ms`` burns that
  much CPU per cycle first, as a step would;
* ``spin``   — no MCA and no sleeping: for ``--ticks`` × 10 ms the loop only reads the clock
  and counts the gaps between two reads (the floor of any back-to-back computation: a gap
  over 10 ms would make any step that contains it miss), with the thread's CPU time over
  each gap (if the guest charges the gap to the thread, it cannot see that it was stopped);
* ``spin-pair`` — a spinner pinned to each of the two CPUs at once, and how many of each
  one's gaps over 10 ms overlap a gap of the other (if the CPUs stopped independently, a
  watchdog process on the other CPU could send the fallback in time).

The load average and the steal time (``/proc/stat``) over the run are printed because the
machine is shared and virtual. Run each variant several times: the stalls come in bursts.
``--cpu-latency-us N`` holds a PM QoS CPU wake-up latency request during the run
(:mod:`mca_runtime.process_tuning`; 0 = idle CPUs poll instead of halting); comparing runs with
and without it shows how much of the lateness is the wake-up of halted virtual CPUs.

Usage::

    .venv/bin/python benchmarks/runner_stalls.py [--variant built|timed|inline|sleep|spin|spin-pair]
        [--ticks 9000] [--mlock] [--busy-ms 1.0] [--cpu-latency-us 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mca_runtime.realtime.runner as runner
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca
from mca_runtime.process_tuning import cpu_wakeup_latency
from mca_runtime.simulator.definition import load_simulator


class InlineExecutor:
    """Runs each job on submit, in the caller's (the loop's) thread."""

    def __init__(self, *args, **kwargs) -> None:
        pass

    def submit(self, job) -> Future:
        future: Future = Future()
        future.set_result(job())
        return future

    def shutdown(self, wait: bool = True) -> None:
        pass


class TimedExecutor(ThreadPoolExecutor):
    """The worker thread as shipped, with submit / start / end times of every job."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.times: list[list[float]] = []

    def submit(self, job) -> Future:
        stamps = [time.perf_counter()]
        self.times.append(stamps)

        def timed():
            stamps.append(time.perf_counter())
            try:
                return job()
            finally:
                stamps.append(time.perf_counter())

        return super().submit(timed)


def _lock_memory() -> None:
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(1 | 2) != 0:  # MCL_CURRENT | MCL_FUTURE
        raise OSError(ctypes.get_errno(), "mlockall failed (needs root or CAP_IPC_LOCK)")


def _major_faults() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_majflt


def _steal_jiffies() -> int:
    with open("/proc/stat") as stream:
        return int(stream.readline().split()[8])


def sleep_loop(ticks: int, busy_ms: float) -> np.ndarray:
    """Lateness of each wake-up of a bare loop sleeping to 10 ms ticks [ms]."""
    period = runner.SAMPLE_TIME
    origin = time.perf_counter()
    late = np.empty(ticks)
    for tick in range(ticks):
        start = time.perf_counter()
        while time.perf_counter() - start < 1e-3 * busy_ms:
            pass
        due = origin + (tick + 1) * period
        time.sleep(max(due - time.perf_counter(), 0.0))
        late[tick] = 1e3 * (time.perf_counter() - due)
    return late


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", choices=("built", "timed", "inline", "sleep", "spin",
                                                  "spin-pair"),
                        default="built")
    parser.add_argument("--ticks", type=int, default=9000)
    parser.add_argument("--mlock", action="store_true",
                        help="lock every mapped page in memory first (mlockall), so that no page "
                             "of the process can be evicted and fault back in during the run")
    parser.add_argument("--busy-ms", type=float, default=1.0,
                        help="sleep variant: CPU time burnt per cycle before sleeping [ms]")
    parser.add_argument("--cpu-latency-us", type=int, metavar="N",
                        help="hold a CPU wake-up latency request of N µs during the run")
    args = parser.parse_args()
    if args.mlock:
        _lock_memory()
    with cpu_wakeup_latency(args.cpu_latency_us):
        if args.variant == "sleep":
            measure_sleep(args)
        elif args.variant == "spin":
            measure_spin(args)
        elif args.variant == "spin-pair":
            measure_spin_pair(args)
        else:
            measure_runner(args)
    print("CPU wake-up latency request: "
          + ("none" if args.cpu_latency_us is None else f"{args.cpu_latency_us} µs"))


def measure_sleep(args: argparse.Namespace) -> None:
    load, steal = os.getloadavg()[0], _steal_jiffies()
    late = sleep_loop(args.ticks, args.busy_ms)
    steal = _steal_jiffies() - steal
    print(f"variant sleep ({args.busy_ms} ms busy per cycle), {args.ticks} cycles, load average "
          f"{load:.2f}, steal {steal} jiffies during the run")
    print(f"wake-up lateness ms: p50 {np.median(late):.3f}, p99 {np.percentile(late, 99):.3f}, "
          f"max {late.max():.2f}; over 0.5 ms: {(late > 0.5).sum()}, over 5 ms: "
          f"{(late > 5).sum()}, over {9.5 - args.busy_ms:.1f} ms (a step of --busy-ms would "
          f"miss): {(late > 9.5 - args.busy_ms).sum()}")


def measure_spin(args: argparse.Namespace) -> None:
    load, steal = os.getloadavg()[0], _steal_jiffies()
    gaps = spin_gaps(args.ticks * runner.SAMPLE_TIME)
    steal = _steal_jiffies() - steal
    wall = 1e3 * (gaps[:, 1] - gaps[:, 0])
    cpu = gaps[:, 2]
    seconds = args.ticks * runner.SAMPLE_TIME
    print(f"variant spin, {seconds:.0f} s, load average {load:.2f}, steal {steal} jiffies during "
          "the run")
    print(f"clock gaps over 1 ms: {(wall > 1).sum()}, over 5 ms: {(wall > 5).sum()}, over "
          f"10 ms: {(wall > 10).sum()}; longest {wall.max(initial=0):.2f} ms (thread CPU time "
          f"over it {cpu[wall.argmax()] if wall.size else 0:.2f} ms)")


def measure_spin_pair(args: argparse.Namespace) -> None:
    """A pinned spinner on each of two CPUs at once: do the CPUs stop together?"""
    import multiprocessing

    seconds = args.ticks * runner.SAMPLE_TIME
    steal = _steal_jiffies()
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pair = pool.starmap(_pinned_spin_gaps, [(0, seconds), (1, seconds)])
    steal = _steal_jiffies() - steal
    print(f"variant spin-pair, {seconds:.0f} s, a spinner pinned to each of CPUs 0 and 1, "
          f"steal {steal} jiffies during the run")
    for cpu, (mine, other) in enumerate((pair, pair[::-1])):
        wall = 1e3 * (mine[:, 1] - mine[:, 0])
        long = mine[wall > 10]
        shared = sum(bool(np.any((np.minimum(g[1], other[:, 1]) - np.maximum(g[0], other[:, 0]))
                                 > 0)) for g in long)
        print(f"CPU {cpu}: clock gaps over 5 ms: {(wall > 5).sum()}, over 10 ms: {len(long)} "
              f"({shared} of them while the other CPU was stopped too); longest "
              f"{wall.max(initial=0):.2f} ms")


def _pinned_spin_gaps(cpu: int, seconds: float) -> np.ndarray:
    os.sched_setaffinity(0, {cpu})
    return spin_gaps(seconds)


def spin_gaps(seconds: float) -> np.ndarray:
    """Every gap over 1 ms between two clock reads while spinning.

    Rows: start and end (``time.perf_counter``, the same monotonic clock in every process)
    [s], and the thread's CPU time over the gap [ms].
    """
    gaps = []
    clock, cpu_clock = time.perf_counter, time.thread_time
    last, last_cpu = clock(), cpu_clock()
    end = last + seconds
    while last < end:
        now = clock()
        if now - last > 1e-3:
            gaps.append((last, now, 1e3 * (cpu_clock() - last_cpu)))
        last, last_cpu = now, cpu_clock()
    return np.array(gaps, dtype=float).reshape(-1, 3)


def measure_runner(args: argparse.Namespace) -> None:
    executors: list[TimedExecutor] = []
    if args.variant == "inline":
        runner.ThreadPoolExecutor = InlineExecutor
    elif args.variant == "timed":
        def make(*a, **k):
            executors.append(TimedExecutor(*a, **k))
            return executors[-1]
        runner.ThreadPoolExecutor = make
    definition, vehicle = load_simulator("dim"), load_manoeuvre("thesis-urban")
    mca = make_mca("mpc", definition, {}, vehicle)
    load, steal, faults = os.getloadavg()[0], _steal_jiffies(), _major_faults()
    report = runner.run(mca, runner.ManoeuvreSource(vehicle),
                        config=runner.RunnerConfig(realtime=True), max_ticks=args.ticks)
    steal, faults = _steal_jiffies() - steal, _major_faults() - faults
    step_ms = np.array([r.step_ms for r in report.records if r.step_ms is not None])
    misses = sum(r.missed for r in report.records)
    print(f"variant {args.variant}, {len(report.records)} cycles, load average {load:.2f}, "
          f"steal {steal} jiffies and {faults} major page faults during the run"
          + (", memory locked" if args.mlock else ""))
    print(f"step ms: p50 {np.median(step_ms):.2f}, p99 {np.percentile(step_ms, 99):.2f}, "
          f"max {step_ms.max():.2f}; over 5 ms: {(step_ms > 5).sum()}, over 9.5 ms: "
          f"{(step_ms > 9.5).sum()}; misses (fallback sent): {misses}")
    for executor in executors:
        done = [s for s in executor.times if len(s) == 3]
        wake = 1e3 * np.array([s[1] - s[0] for s in done])
        job = 1e3 * np.array([s[2] - s[1] for s in done])
        print(f"worker wake-up ms: p50 {np.median(wake):.3f}, p99 {np.percentile(wake, 99):.3f}, "
              f"max {wake.max():.2f}; job ms: p50 {np.median(job):.3f}, "
              f"p99 {np.percentile(job, 99):.3f}, max {job.max():.2f}")


if __name__ == "__main__":
    main()
