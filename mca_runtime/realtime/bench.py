"""Real-time benchmark of an MCA over a whole manoeuvre (``cuelab mca bench``).

The manoeuvre runs through the 100 Hz runner's stepping path (:mod:`mca_runtime.realtime.runner`;
fast mode by default: no pacing, every step timed, steps over the deadline counted; real-time
mode paces the cycles and sends fallbacks). The result is a JSON-serialisable dict: step-time
percentiles (wall time, and in fast mode the thread's CPU time, which on a shared machine
leaves out preemption) split into model update / QP build / solve (for MCAs that report
them), deadline
misses, solver status counts, the six-channel cue scores of :mod:`mca_runtime.cue_scores`
(``scores``: physical and perceived OMI beside a simulator at rest, false/missing cues, the
eq. 5.5 terms neglected by the MPC model; ``omi_rms`` the physical OMI alone), the MCA's
resolved configuration (``mca_config``) and the peak usage of every DoF and actuator limit checked
with the nonlinear inverse kinematics. ``machine`` states the CPUs, the load average and the
time the hypervisor gave to others while the run waited for its virtual CPUs (``steal_s``,
from ``/proc/stat``; None where the system does not report it): a paced run's misses are
only meaningful next to it.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Iterator, Mapping

import numpy as np

from mca_runtime.cue_scores import score_run
from mca_runtime.mca import make_mca
from mca_runtime.motion import CUE_CHANNELS, SimMotion, VehicleMotion
from mca_runtime.realtime.runner import ManoeuvreSource, RunnerConfig, run
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import LEVELS, check_workspace

__all__ = ["bench_mca", "omi_rms"]

"""OMI channels: specific force [m/s²], angular velocity [rad/s]."""
_TIMINGS = (("step_ms", "step_ms"), ("model_update_ms", "model_ms"),
            ("qp_build_ms", "build_ms"), ("solve_ms", "solve_ms"))


def omi_rms(vehicle: VehicleMotion, definition: SimulatorDefinition,
            motion: SimMotion) -> dict[str, float]:
    """Rms of ``y_V − y_S`` per channel, ``y_S`` the cues of the full kinematics."""
    simulated = cues(definition, motion)
    error = np.hstack((vehicle.f - simulated.f, vehicle.omega - simulated.omega))
    return dict(zip(CUE_CHANNELS, np.sqrt(np.mean(error**2, axis=0)).tolist(), strict=True))


def _steal_s() -> float | None:
    """CPU time stolen by the hypervisor since boot, all CPUs [s] (``/proc/stat``)."""
    try:
        with open("/proc/stat") as stream:
            fields = stream.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _percentiles(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    array = np.asarray(values, dtype=float)
    return {
        "p50": float(np.percentile(array, 50)),
        "p99": float(np.percentile(array, 99)),
        "max": float(array.max()),
        "mean": float(array.mean()),
    }


def bench_mca(
    definition: SimulatorDefinition,
    vehicle: VehicleMotion,
    kind: str,
    params: Mapping[str, str] | None = None,
    realtime: bool = False,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
    priority: int | None = None,
    cpu_latency_us: int | None = None,
) -> dict[str, object]:
    """Run ``vehicle`` through MCA ``kind`` and summarise timing, OMI and limit usage.

    Parameters
    ----------
    definition : SimulatorDefinition
    vehicle : VehicleMotion
        The manoeuvre (also given to the factory, for MCAs that use its future).
    kind : str
        MCA kind (``mpc``, ``opt``, ``filt``, ...).
    params : mapping, optional
        MCA parameters (strings).
    realtime : bool
        Pace at 100 Hz and enforce the deadline (takes the manoeuvre's duration).
    progress : callable, optional
        Wraps the tick iterator (a progress bar).
    priority : int, optional
        SCHED_FIFO priority of the loop (:class:`~mca_runtime.realtime.runner.RunnerConfig`).
    cpu_latency_us : int, optional
        CPU wake-up latency request held during a real-time run [µs]
        (:class:`~mca_runtime.realtime.runner.RunnerConfig`).

    Returns
    -------
    dict
        JSON-serialisable summary (see the module docstring).
    """
    params = dict(params or {})
    mca = make_mca(kind, definition, params, vehicle)
    config = RunnerConfig(realtime=realtime, priority=priority, cpu_latency_us=cpu_latency_us)
    steal_before = _steal_s()
    report = run(mca, ManoeuvreSource(vehicle), config=config, max_ticks=vehicle.n,
                 progress=progress)
    steal_after = _steal_s()
    steps = report.steps
    diagnostics = [s.diagnostics for s in steps]
    motion = SimMotion.from_commands([s.command for s in steps])
    timings = {
        label: _percentiles([d[key] for d in diagnostics if d.get(key) is not None])
        for label, key in _TIMINGS
    }
    timings["step_cpu_ms"] = _percentiles([r.cpu_ms for r in report.records
                                           if r.cpu_ms is not None])
    status = Counter(str(d["status"]) for d in diagnostics if "status" in d)
    check = check_workspace(definition, motion.pos, motion.vel, motion.acc)
    scores = score_run(definition, vehicle, motion)
    peak_usage = check.peak_usage()
    worst = sorted(peak_usage.items(), key=lambda item: -item[1])[:5]
    qp = getattr(mca, "qp", None)
    return {
        "mca": kind,
        "manoeuvre": vehicle.name,
        "simulator": definition.name,
        "simulator_sha256": definition.sha256,
        "params": params,
        "qp": None if qp is None else {
            "horizons": [qp.horizons.prediction, qp.horizons.control, qp.horizons.constraint],
            "variables": qp.n, "constraints": qp.m, "slack_variables": qp.n_slack,
            "solver": getattr(mca.backend, "name", None), "weights": qp.weights.name,
        },
        "mode": "realtime" if realtime else "fast",
        "priority": "normal" if priority is None else f"SCHED_FIFO {priority}",
        "cpu_latency_us": cpu_latency_us if realtime else None,
        "steps": len(steps),
        **timings,
        "deadline_ms": 1e3 * config.deadline,
        "deadline_misses": sum(r.over_deadline for r in report.records),
        "fallbacks_sent": report.misses + sum(bool(d.get("fallback")) for d in diagnostics
                                              if d.get("status") != "deadline"),
        "solver_status": dict(status),
        "events": dict(Counter(e.kind for e in report.events)),
        "omi_rms": omi_rms(vehicle, definition, motion),
        "scores": scores.as_dict(),
        "mca_config": mca.resolved_config(),
        "limits": {
            "in_limits": check.all_in_limits,
            "samples_out_of_limits": int(np.sum(~check.in_limits)),
            "first_violation": None if check.first_violation is None
            else str(check.first_violation),
            "max_dof_usage": dict(zip(LEVELS, check.peak_dof_usage.max(axis=1).tolist(),
                                      strict=True)),
            "max_actuator_usage": dict(zip(LEVELS,
                                           check.peak_actuator_usage.max(axis=1).tolist(),
                                           strict=True)),
            "highest": dict(worst),
        },
        "machine": {
            "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
            "steal_s": None if steal_before is None or steal_after is None
            else round(steal_after - steal_before, 2),
        },
    }
