import queue
import re
import struct
import threading
import time

import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.mca import McaStep, run_streaming
from mca_runtime.motion import SimCommand, SimMotion
from mca_runtime.mpc.config import mpc_config
from mca_runtime.mpc.mca import ConstantPrediction, MpcMca
from mca_runtime.realtime.runner import (
    ManoeuvreSource,
    QueueSource,
    RunnerConfig,
    run,
    run_driven,
)
from mca_runtime.simulator.definition import load_simulator
from tests.mca_runtime.mpc.test_mca import _assert_continuous
from tests.mca_runtime.mpc_drives import SMALL, pulse_drive
from tests.mca_runtime.test_process_tuning import holders, stand_in_device

DEFINITION = load_simulator("dim")


class SlowMpc(MpcMca):
    """MCA_MPC whose first job from step 30 on overruns until :attr:`release` is set.

    ``slow_tick`` is the step it was prepared for (30 unless the loaded machine already made
    the loop skip a preparation there). The job blocks on an event instead of sleeping a
    fixed time, so how long it overruns (in loop cycles) does not depend on how the loop
    thread is scheduled; ``give_up_s`` only ends the wait if the runner never gets there.
    """

    give_up_s = 30.0
    slow_tick = None

    def __init__(self, *args):
        super().__init__(*args)
        self.release = threading.Event()

    def prepare(self, sample):
        job = super().prepare(sample)
        if job.step < 30 or self.slow_tick is not None:
            return job
        self.slow_tick = job.step

        def slow():
            self.release.wait(self.give_up_s)
            return job()

        return slow


def _mpc(backend=None):
    return MpcMca(DEFINITION, mpc_config("mpc", SMALL), ConstantPrediction(), backend)


def _commands(steps):
    return np.array([np.concatenate((s.command.pos, s.command.vel, s.command.acc))
                     for s in steps])


def test_fast_mode_equals_run_streaming():
    vehicle = pulse_drive(120)
    batch = run_streaming(_mpc(), vehicle)
    report = run(_mpc(), ManoeuvreSource(vehicle), config=RunnerConfig(realtime=False))
    assert len(report.records) == vehicle.n
    np.testing.assert_array_equal(_commands(report.steps),
                                  np.hstack((batch.motion.pos, batch.motion.vel,
                                             batch.motion.acc)))
    assert report.events == batch.events
    assert all(r.step.diagnostics["step_ms"] > 0 for r in report.records)


def test_a_slow_solve_triggers_the_deadline_fallback_and_commands_stay_continuous():
    vehicle = pulse_drive(60)
    mca = SlowMpc(DEFINITION, mpc_config("mpc", SMALL), ConstantPrediction())
    overrun = 4  # cycles after the slow one that are sent before its job may finish
    sent, checked = [], []
    plan = {"inputs": None, "since": 0}

    def sink(record):  # runs in the loop thread right after the command is ready
        sent.append(record)
        if mca.slow_tick is not None and record.tick == mca.slow_tick + overrun:
            mca.release.set()
        if not record.missed:
            plan["inputs"], plan["since"] = mca.planned_inputs, 0
            return
        plan["since"] += 1  # a fallback sends the next element of the last committed plan
        inputs = plan["inputs"]
        if inputs is None:  # a (load-induced) miss before the first plan: the input is held
            previous = sent[-2].step.command if len(sent) > 1 else None
            expected = np.zeros(9) if previous is None else np.concatenate(
                (previous.vel[[6, 7, 8, 2]], previous.acc[[3, 4, 5, 0, 1]]))
        else:
            expected = inputs[min(plan["since"], len(inputs) - 1)]
        np.testing.assert_allclose(record.step.command.vel[[6, 7, 8, 2]], expected[:4],
                                   atol=1e-12)
        np.testing.assert_allclose(record.step.command.acc[[3, 4, 5, 0, 1]], expected[4:],
                                   atol=1e-12)
        checked.append(record.tick)

    report = run(mca, ManoeuvreSource(vehicle), sink=sink, config=RunnerConfig())
    assert len(sent) == 60 and sent == report.records
    missed = [r.tick for r in report.records if r.missed]
    slow = mca.slow_tick
    assert slow is not None and slow in missed and checked == missed
    events = {e.detail["tick"]: e for e in report.events if e.kind == "deadline_miss"}
    assert sorted(events) == missed
    assert events[slow].detail["reason"] == "step not done by the deadline"
    busy = [t for t in missed if events[t].detail["reason"] == "worker busy with a late step"]
    # The late job keeps the worker until it is released: those cycles send the fallback
    # without preparing a new job (load may add further misses after them).
    assert set(range(slow + 1, slow + overrun + 1)) <= set(busy)
    assert report.records[slow].step_ms is None
    _assert_continuous(SimMotion.from_commands([s.command for s in report.steps]))


class _SlowPlainMca:
    """A plain StreamingMca: constant-acceleration x motion; step 5 takes 30 ms."""

    kind = "plain"

    def reset(self):
        self.k = 0

    def step(self, sample):
        if self.k == 5:
            self.slow_tick = round(sample.t / 0.01)
            time.sleep(0.03)
        self.k += 1
        t = sample.t
        pos, vel, acc = np.zeros(9), np.zeros(9), np.zeros(9)
        pos[0], vel[0], acc[0] = 0.5 * t * t, t, 1.0
        return McaStep(SimCommand(t, pos, vel, acc))


def test_a_plain_mca_is_extrapolated_when_late():
    vehicle = pulse_drive(40)  # room for step 5 even if load makes earlier cycles miss
    mca = _SlowPlainMca()
    report = run(mca, ManoeuvreSource(vehicle), config=RunnerConfig())
    slow = mca.slow_tick  # 5 unless the loaded machine made an earlier step late too
    assert report.records[slow].missed
    first, before = report.steps[slow].command, report.steps[slow - 1].command
    dt = 0.01
    assert first.pos[0] == pytest.approx(before.pos[0] + dt * before.vel[0] + 0.5 * dt * dt)
    assert first.vel[0] == pytest.approx(before.vel[0] + dt)
    assert first.acc[0] == 1.0


def test_queue_source_returns_the_newest_sample():
    vehicle = pulse_drive(5)
    samples = queue.Queue()
    source = QueueSource(samples)
    for k in range(3):
        samples.put(vehicle.sample(k))
    assert source().t == vehicle.t[2]  # older samples dropped
    assert source().t == vehicle.t[2] and source.repeats == 1  # nothing new: repeat
    samples.put(vehicle.sample(3))
    samples.put(None)
    assert source().t == vehicle.t[3]
    assert source() is None


def test_runner_config_is_validated():
    with pytest.raises(McaConfigError, match="deadline <= period"):
        RunnerConfig(deadline=0.02)
    with pytest.raises(McaConfigError, match="cpu_latency_us must be >= 0"):
        RunnerConfig(cpu_latency_us=-1)


def test_a_realtime_run_holds_the_cpu_latency_request_only_while_it_runs(tmp_path, monkeypatch):
    device = stand_in_device(monkeypatch, tmp_path)
    held = []
    run(_SlowPlainMca(), ManoeuvreSource(pulse_drive(3)),
        lambda record: held.append(holders(device)), RunnerConfig(cpu_latency_us=0))
    assert held == [1, 1, 1]
    assert holders(device) == 0 and device.read_bytes() == struct.pack("=i", 0)
    held.clear()
    device.write_bytes(b"")
    run(_SlowPlainMca(), ManoeuvreSource(pulse_drive(3)),
        lambda record: held.append(holders(device)), RunnerConfig())
    assert held == [0, 0, 0] and device.read_bytes() == b""


def _arrivals(vehicle, arrived):
    """The drive's samples one by one, each with its arrival time ``arrived(k)`` [s]."""
    samples = iter(range(vehicle.n))

    def next_arrival():
        k = next(samples, None)
        return None if k is None else (vehicle.sample(k), arrived(k))

    return next_arrival


def test_driven_loop_answers_every_state_once_in_order_like_run_streaming():
    vehicle = pulse_drive(80)
    batch = run_streaming(_mpc(), vehicle)
    # Arrival stamps 10 s ahead: a deadline no stall of this VM reaches (this test is about
    # order and completeness; the deadline is the next tests' subject).
    report = run_driven(_mpc(), _arrivals(vehicle, lambda k: time.monotonic() + 10.0),
                        config=RunnerConfig(deadline=0.0095))
    assert len(report.records) == vehicle.n and report.misses == 0
    np.testing.assert_array_equal(_commands(report.steps),
                                  np.hstack((batch.motion.pos, batch.motion.vel,
                                             batch.motion.acc)))
    assert [s.command.t for s in report.steps] == list(vehicle.t)


def test_states_that_arrived_past_their_deadline_get_the_fallback_without_a_step():
    vehicle = pulse_drive(60)
    stale = set(range(20, 25))  # a backlog: these arrived 50 ms before they were read

    def arrived(k):  # the others 10 s ahead: no stall of a loaded machine makes them late
        return time.monotonic() + (-0.05 if k in stale else 10.0)

    report = run_driven(_mpc(), _arrivals(vehicle, arrived), config=RunnerConfig())
    missed = [r.tick for r in report.records if r.missed]
    assert missed == sorted(stale) and len(report.records) == vehicle.n
    reasons = [e.detail["reason"] for e in report.events if e.kind == "deadline_miss"]
    late_ms = [float(re.fullmatch(r"arrived (\d+\.\d) ms before it was read", r).group(1))
               for r in reasons]
    assert len(late_ms) == 5 and min(late_ms) >= 50.0
    assert [s.command.t for s in report.steps] == list(vehicle.t)  # none skipped or repeated
    _assert_continuous(SimMotion.from_commands([s.command for s in report.steps]))


def test_a_slow_step_in_the_driven_loop_falls_back_until_the_worker_is_free():
    vehicle = pulse_drive(60)
    mca = SlowMpc(DEFINITION, mpc_config("mpc", SMALL), ConstantPrediction())

    def arrived(k):  # the simulator's 10 ms clock; the slow job is released 4 states later
        if mca.slow_tick is not None and k == mca.slow_tick + 4:
            mca.release.set()
        time.sleep(0.01)
        return time.monotonic()

    report = run_driven(mca, _arrivals(vehicle, arrived), config=RunnerConfig())
    reasons = {e.detail["tick"]: e.detail["reason"] for e in report.events
               if e.kind == "deadline_miss"}
    slow = mca.slow_tick
    assert reasons[slow] == "step not done by the deadline"
    # while the slow job runs, every state is answered by the fallback at once (a loaded
    # machine may add misses elsewhere; these are certain)
    assert reasons[slow + 1] == reasons[slow + 2] == "worker busy with a late step"
    assert report.misses == len(reasons) and len(report.records) == vehicle.n
    _assert_continuous(SimMotion.from_commands([s.command for s in report.steps]))


def test_the_driven_loop_is_real_time_only():
    with pytest.raises(McaConfigError, match="run_driven is the real-time loop"):
        run_driven(_mpc(), lambda: None, config=RunnerConfig(realtime=False))
