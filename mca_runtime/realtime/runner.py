"""The 100 Hz real-time loop that drives a live MCA (thesis ch. 7.2.2).

Every period the runner reads the newest vehicle sample from a *source*, steps the MCA and
hands the command to a *sink*, with wall-clock time stamps. A step that is not done by the
deadline is not waited for: the runner sends the MCA's fallback instead — for the MPC the
next element of its previous optimal sequence (ch. 7.2.2), for other MCAs the last command
extrapolated at constant acceleration — records a ``deadline_miss`` event, and discards the
late result when it arrives. The MCA's state always follows what was actually sent: the MPC
advances its prediction model with the fallback input, so ``u_prev`` and the state are those
of the command on the wire.

Work split (the two cores): :meth:`DeadlineMca.prepare` (a snapshot, in the loop thread)
returns the heavy job, which runs in a worker thread while the loop thread waits with a
timeout; so the loop keeps the 10 ms cadence whatever the job does. DAQP releases the GIL
in its solve, NumPy in its BLAS calls, OSQP in its solve — but OSQP's ``update`` of the
matrix values holds it while it refactorises (``benchmarks/solver_gil.py``: a 0.5 s update
stops every other Python thread for 0.5 s), so with ``solver=osqp`` a fallback can be late
by the length of that update. During a real-time run the interpreter's thread switch
interval is lowered to 0.5 ms so that a waiting loop thread gets the GIL back quickly from a
worker in Python code.

Modes: ``realtime=True`` paces ticks at the period and enforces the deadline;
``realtime=False`` runs as fast as possible, synchronously, never falls back (a step over
the deadline is only *counted*), and gives exactly the commands and events of
:func:`mca_runtime.mca.run_streaming` — for batch runs, benchmarks and tests. In both modes
automatic garbage collection is off during the run and the young generations are collected
between cycles, off the clock (over thesis-urban a generation-1 collection took up to 1.5 ms,
and it used to land inside a step; a full collection would traverse all the run's records).
"""

from __future__ import annotations

import gc
import queue
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from mca_runtime.exceptions import McaConfigError
from mca_runtime.mca import McaEvent, McaStep, StreamingMca
from mca_runtime.motion import SAMPLE_TIME, SimCommand, VehicleMotion, VehicleSample
from mca_runtime.process_tuning import (
    cpu_wakeup_latency,
    paused_gc,
    realtime_scheduling,
    switch_interval,
)

__all__ = [
    "DeadlineMca",
    "ManoeuvreSource",
    "QueueSource",
    "RunnerConfig",
    "RunnerReport",
    "TickRecord",
    "as_deadline_mca",
    "run",
    "run_driven",
]


@runtime_checkable
class DeadlineMca(Protocol):
    """An MCA split for the real-time loop (the MPC implements it; see :func:`as_deadline_mca`)."""

    kind: str

    def reset(self) -> None:
        """Return to the initial state."""

    def prepare(self, sample: VehicleSample) -> Callable[[], object]:
        """Snapshot for this step; the returned job must not touch the MCA's state."""

    def commit(self, result: object, sample: VehicleSample) -> McaStep:
        """Apply the job's result and return the step."""

    def fallback(self, sample: VehicleSample) -> McaStep:
        """Produce a command without the job (deadline missed) and keep state consistent."""


class _Extrapolating:
    """A plain :class:`~mca_runtime.mca.StreamingMca` seen as a :class:`DeadlineMca`.

    The job is the MCA's ``step``; the fallback extrapolates the last command sent at
    constant acceleration (``pos + T vel + T²/2 acc``, ``vel + T acc``), which keeps the cues
    continuous. A late ``step`` still updates the MCA (it consumed its sample), and the next
    commit sends whatever the MCA computes next.
    """

    def __init__(self, mca: StreamingMca, period: float) -> None:
        self.mca, self.kind, self.period = mca, mca.kind, period
        self._last: SimCommand | None = None

    def reset(self) -> None:
        self.mca.reset()
        self._last = None

    def prepare(self, sample: VehicleSample) -> Callable[[], object]:
        return lambda: self.mca.step(sample)

    def commit(self, result: object, sample: VehicleSample) -> McaStep:
        self._last = result.command  # result: the McaStep of the job made by prepare
        return result

    def fallback(self, sample: VehicleSample) -> McaStep:
        last, dt = self._last, self.period
        if last is None:
            zeros = np.zeros(9)
            command = SimCommand(sample.t, zeros, zeros.copy(), zeros.copy())
        else:
            command = SimCommand(
                sample.t, last.pos + dt * last.vel + 0.5 * dt * dt * last.acc,
                last.vel + dt * last.acc, last.acc.copy(),
            )
        self._last = command
        return McaStep(command, {"fallback": True}, ())


def as_deadline_mca(mca: StreamingMca | DeadlineMca, period: float = SAMPLE_TIME) -> DeadlineMca:
    """``mca`` itself if it implements :class:`DeadlineMca`, else the extrapolating adapter."""
    if all(callable(getattr(mca, name, None)) for name in ("prepare", "commit", "fallback")):
        return mca  # type: ignore[return-value]
    return _Extrapolating(mca, period)


class ManoeuvreSource:
    """The samples of a manoeuvre, one per call (the newest sample of a replayed drive)."""

    def __init__(self, vehicle: VehicleMotion) -> None:
        self.vehicle = vehicle
        self._next = 0

    def __call__(self) -> VehicleSample | None:
        """Return the next sample, ``None`` after the last."""
        if self._next >= self.vehicle.n:
            return None
        sample = self.vehicle.sample(self._next)
        self._next += 1
        return sample


class QueueSource:
    """The newest sample put on a :class:`queue.Queue` (e.g. by a network bridge thread).

    Older queued samples are dropped; with nothing new the previous sample is returned
    again (:attr:`repeats` counts how often); a ``None`` on the queue ends the stream.
    """

    def __init__(self, samples: queue.Queue) -> None:
        self.samples = samples
        self._last: VehicleSample | None = None
        self._ended = False
        self.repeats = 0

    def __call__(self) -> VehicleSample | None:
        """Return the newest sample (waits only for the very first)."""
        newest, got = self._last, False
        while not self._ended:
            try:
                item = self.samples.get_nowait()
            except queue.Empty:
                break
            if item is None:
                self._ended = True
            else:
                newest, got = item, True
        if self._ended and not got:
            return None
        if not got:
            if newest is None:  # nothing has arrived yet: wait for the first sample
                newest = self.samples.get()
                if newest is None:
                    return None
            else:
                self.repeats += 1
        self._last = newest
        return newest


@dataclass(frozen=True)
class RunnerConfig:
    """How the loop runs.

    Attributes
    ----------
    period : float
        Cycle time [s] (10 ms).
    deadline : float
        Time after the start of a cycle by which the command must be ready [s].
    realtime : bool
        Pace the cycles and enforce the deadline (else: as fast as possible, never falling
        back, identical to :func:`~mca_runtime.mca.run_streaming`).
    switch_interval : float
        ``sys.setswitchinterval`` during a real-time run [s].
    priority : int or None
        Run the loop (and its worker, which inherits it) under the Linux real-time policy
        ``SCHED_FIFO`` with this priority (1-99), as a simulator host would; ``None``: the
        normal policy. Needs the privilege to do so; on a shared machine other processes
        then cannot preempt the loop.
    cpu_latency_us : int or None
        Hold a CPU wake-up latency request of this many µs during a real-time run
        (:func:`~mca_runtime.process_tuning.cpu_wakeup_latency`; 0: idle CPUs poll instead of
        halting, so that a sleeping loop wakes on time, also in a virtual machine); ``None``:
        no request. Needs write access to ``/dev/cpu_dma_latency``.
    """

    period: float = SAMPLE_TIME
    deadline: float = 0.0095
    realtime: bool = True
    switch_interval: float = 0.0005
    priority: int | None = None
    cpu_latency_us: int | None = None

    def __post_init__(self) -> None:
        if not (self.period > 0 and 0 < self.deadline <= self.period):
            raise McaConfigError(
                f"runner: expected period > 0 and 0 < deadline <= period, got period "
                f"{self.period!r} s, deadline {self.deadline!r} s"
            )
        if self.priority is not None and not 1 <= self.priority <= 99:
            raise McaConfigError(f"runner: priority must be 1-99, got {self.priority!r}")
        if self.cpu_latency_us is not None and self.cpu_latency_us < 0:
            raise McaConfigError(
                f"runner: cpu_latency_us must be >= 0 µs, got {self.cpu_latency_us!r}"
            )


@dataclass(frozen=True)
class TickRecord:
    """One cycle.

    Attributes
    ----------
    tick : int
        Cycle index.
    step : McaStep
        What was sent; ``diagnostics["step_ms"]`` is the step time measured here.
    started, sent : float
        Wall clock of the cycle start and of the command hand-over, since the run start [s].
    step_ms : float or None
        prepare + job + commit time [ms]; ``None`` if the job missed the deadline.
    missed : bool
        The deadline was missed and the fallback sent (real-time mode).
    over_deadline : bool
        The step took longer than the deadline (in fast mode counted, not acted on).
    cpu_ms : float or None
        CPU time of the step's thread (fast mode; ``None`` in real-time mode) [ms]. On a
        shared machine the wall time also contains preemption; this does not.
    """

    tick: int
    step: McaStep
    started: float
    sent: float
    step_ms: float | None
    missed: bool
    over_deadline: bool
    cpu_ms: float | None = None


@dataclass
class RunnerReport:
    """All cycles of a run."""

    records: list[TickRecord] = field(default_factory=list)

    @property
    def steps(self) -> list[McaStep]:
        """The steps sent, in order."""
        return [r.step for r in self.records]

    @property
    def events(self) -> list[McaEvent]:
        """All events, in order."""
        return [e for r in self.records for e in r.step.events]

    @property
    def misses(self) -> int:
        """Cycles in which the fallback was sent."""
        return sum(r.missed for r in self.records)


def _timed_step(step: McaStep, step_ms: float | None) -> McaStep:
    return replace(step, diagnostics={**step.diagnostics, "step_ms": step_ms})


def run(
    mca: StreamingMca | DeadlineMca,
    source: Callable[[], VehicleSample | None],
    sink: Callable[[TickRecord], None] | None = None,
    config: RunnerConfig | None = None,
    max_ticks: int | None = None,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> RunnerReport:
    """Run the loop until the source ends (returns ``None``) or ``max_ticks`` cycles.

    Parameters
    ----------
    mca : StreamingMca or DeadlineMca
        Reset before the first cycle.
    source : callable
        Returns the newest vehicle sample, or ``None`` at the end of the stream.
    sink : callable, optional
        Receives every :class:`TickRecord` as soon as its command is ready.
    config : RunnerConfig, optional
    max_ticks : int, optional
    progress : callable, optional
        Wraps the tick counter (e.g. ``tqdm``).
    clock : callable
        Monotonic clock [s].
    """
    config = config or RunnerConfig()
    planner = as_deadline_mca(mca, config.period)
    planner.reset()
    report = RunnerReport()
    ticks: Iterator[int] = iter(range(max_ticks)) if max_ticks is not None else _count()
    if progress is not None:
        ticks = progress(ticks)
    # No automatic garbage collection during the run: a collection runs inside whatever step
    # allocates at the wrong moment (gen 1: up to 1.5 ms measured; a full one traverses every
    # record of the run). The young generations are collected between cycles instead
    # (_collect_young), the old one after the run.
    with realtime_scheduling(config.priority), paused_gc():
        if not config.realtime:
            _run_fast(planner, source, sink, config, ticks, report, clock)
            return report
        executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mca-job")
        try:
            with switch_interval(config.switch_interval), cpu_wakeup_latency(
                config.cpu_latency_us
            ):
                _run_realtime(planner, source, sink, config, ticks, report, clock, executor)
        finally:
            executor.shutdown(wait=True)
    return report


def _collect_young(tick: int) -> None:
    """Collect generation 0 every cycle and generation 1 every 100th (≈ 0.1 ms, off the clock)."""
    gc.collect(1 if tick % 100 == 99 else 0)


def _count() -> Iterator[int]:
    k = 0
    while True:
        yield k
        k += 1


def _run_fast(planner, source, sink, config, ticks, report, clock) -> None:
    origin = clock()
    for tick in ticks:
        started, cpu = clock(), time.thread_time()
        sample = source()
        if sample is None:
            return
        job = planner.prepare(sample)
        step = planner.commit(job(), sample)
        step_ms = 1e3 * (clock() - started)
        cpu_ms = 1e3 * (time.thread_time() - cpu)
        record = TickRecord(
            tick, _timed_step(step, step_ms), started - origin, clock() - origin, step_ms,
            missed=False, over_deadline=step_ms > 1e3 * config.deadline, cpu_ms=cpu_ms,
        )
        report.records.append(record)
        if sink is not None:
            sink(record)
        _collect_young(tick)


def _run_realtime(planner, source, sink, config, ticks, report, clock, executor) -> None:
    origin = clock()
    stepper = _DeadlineStepper(planner, executor, config, clock)
    for tick in ticks:
        due = origin + tick * config.period
        wait = due - clock()
        if wait > 0:
            time.sleep(wait)
        started = clock()
        sample = source()
        if sample is None:
            return
        step, step_ms = stepper.step(sample, tick, started, due + config.deadline)
        sent = clock()
        record = TickRecord(
            tick, _timed_step(step, step_ms), started - origin, sent - origin, step_ms,
            missed=step_ms is None, over_deadline=step_ms is None or (sent - due) > config.deadline,
        )
        report.records.append(record)
        if sink is not None:
            sink(record)
        _collect_young(tick)


class _DeadlineStepper:
    """One MCA step that must be ready by a deadline, else the fallback (both loops use it).

    The job runs in the worker thread while the calling thread waits until the deadline; a
    job still running from an earlier cycle makes this cycle fall back at once (its result is
    discarded when it arrives, its exception is not).
    """

    def __init__(self, planner: DeadlineMca, executor: ThreadPoolExecutor, config: RunnerConfig,
                 clock: Callable[[], float]) -> None:
        self.planner, self.executor, self.config, self.clock = planner, executor, config, clock
        self.busy: Future | None = None  # a late job still running in the worker

    def step(self, sample: VehicleSample, tick: int, started: float, deadline: float,
             late: str | None = None) -> tuple[McaStep, float | None]:
        """Return the step to send and its time [ms] (None: the fallback was sent).

        ``late`` names why the sample cannot be stepped at all (it arrived past its
        deadline): the fallback is sent with that reason.
        """
        if self.busy is not None and self.busy.done():
            self.busy.result()  # a late result is discarded, but its exceptions are not
            self.busy = None
        reason = late or "worker busy with a late step"
        if late is None and self.busy is None:
            job = self.planner.prepare(sample)
            future = self.executor.submit(job)
            try:
                result = future.result(timeout=max(deadline - self.clock(), 0.0))
            except TimeoutError:
                self.busy, reason = future, "step not done by the deadline"
            else:
                return self.planner.commit(result, sample), 1e3 * (self.clock() - started)
        fallback = self.planner.fallback(sample)
        event = McaEvent(sample.t, "deadline_miss", {
            "tick": tick, "reason": reason, "deadline_ms": 1e3 * self.config.deadline,
        })
        return replace(fallback, events=(*fallback.events, event)), None


def run_driven(
    mca: StreamingMca | DeadlineMca,
    arrivals: Callable[[], tuple[VehicleSample, float] | None],
    sink: Callable[[TickRecord], None] | None = None,
    config: RunnerConfig | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> RunnerReport:
    """Run the MCA in real time, one step per vehicle state, as the simulator's clock drives it.

    The driving simulation is the clock: every vehicle state it sends is answered once, in
    order, and its command is due ``config.deadline`` after the state *arrived* (host receive
    time). A step not done by then is answered with the fallback, as in :func:`run`. A state
    that arrives when its deadline has already passed (the process was held up, states
    queued) is answered with the fallback at once, without a step, so the loop catches up
    instead of falling further behind; each such cycle is a ``deadline_miss`` event with its
    reason. Nothing is skipped or repeated: the recording gets every state the simulator
    sent, each with the command that answered it (unlike :func:`run`'s own clock, which
    drifts against the simulator's and then skips or repeats states).

    Parameters
    ----------
    mca : StreamingMca or DeadlineMca
        Reset before the first state.
    arrivals : callable
        Blocks until the next vehicle state and returns ``(sample, arrived)`` — ``arrived``
        on ``clock``'s time base [s] — or ``None`` when the drive has ended.
    sink : callable, optional
        Receives every :class:`TickRecord` as soon as its command is ready.
    config : RunnerConfig, optional
        ``period`` is not used (the simulator paces); ``realtime`` must be True.
    clock : callable
        Monotonic clock [s], the time base of ``arrived`` (``time.monotonic``).
    """
    config = config or RunnerConfig()
    if not config.realtime:
        raise McaConfigError("runner: run_driven is the real-time loop; use run() with "
                             "realtime=False for synchronous runs")
    planner = as_deadline_mca(mca, config.period)
    planner.reset()
    report = RunnerReport()
    origin = clock()
    executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mca-job")
    try:
        with realtime_scheduling(config.priority), paused_gc(), switch_interval(
            config.switch_interval
        ), cpu_wakeup_latency(config.cpu_latency_us):
            stepper = _DeadlineStepper(planner, executor, config, clock)
            for tick in _count():
                arrival = arrivals()
                if arrival is None:
                    break
                sample, arrived = arrival
                started, deadline = clock(), arrival[1] + config.deadline
                late = None
                if started >= deadline:
                    late = f"arrived {1e3 * (started - arrived):.1f} ms before it was read"
                step, step_ms = stepper.step(sample, tick, started, deadline, late)
                sent = clock()
                record = TickRecord(
                    tick, _timed_step(step, step_ms), started - origin, sent - origin, step_ms,
                    missed=step_ms is None, over_deadline=step_ms is None or sent > deadline,
                )
                report.records.append(record)
                if sink is not None:
                    sink(record)
                _collect_young(tick)
    finally:
        executor.shutdown(wait=True)
    return report
