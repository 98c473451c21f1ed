"""Process-wide tuning for real-time and bulk work: the one home of every such setting.

Each setting here changes the whole process (or the calling thread's scheduling), is held
only for a block and restored afterwards, and is made on request, never by default:

* :func:`paused_gc` — no automatic (cyclic) garbage collection in the block: the 100 Hz runner
  (a collection would run inside whatever step allocates at the wrong moment) and bulk
  decoding of recordings (millions of small objects, no reference cycles).
* :func:`frozen_gc` — the objects that exist now are moved out of the collector's reach
  (``gc.freeze``): forked workers then do not touch, and so copy, the parent's pages in a
  collection, and a ``gc.collect()`` inside the block (statsmodels' Holm procedure runs one)
  does not walk the loaded data.
* :func:`single_threaded_blas` — BLAS/LAPACK with one thread: the small matrices of the MCA
  steps, MCA_OFF's banded solves and the rating model's QR factorisations are 2-10x slower
  with BLAS threads on 2 cores (more on a busy machine).
* :func:`switch_interval` — how long a thread holds the GIL before another may take it
  (``sys.setswitchinterval``): short in the real-time runner, so that the 100 Hz thread gets
  the GIL back quickly from a background job.
* :func:`realtime_scheduling` — SCHED_FIFO for the calling thread (root or CAP_SYS_NICE).
* :func:`cpu_wakeup_latency` — idle CPUs kept quick to wake (Linux PM QoS), below.

CPU wake-up latency: an idle CPU enters a sleep state, and leaving it takes time. In a
virtual machine a halted virtual CPU is also handed back to the host, which may take
milliseconds to run it again. The kernel's PM QoS interface bounds this wake-up latency: a
process writes a limit in µs to ``/dev/cpu_dma_latency`` and holds the file open, and the
cpuidle governor then only uses states whose exit latency is within the limit. With 0 the
CPUs poll when idle and never halt. The request ends when the file is closed, also when the
process dies. Simulator hosts commonly hold such a request during a drive.

Measured on this machine (2 vCPUs; ``benchmarks/runner_stalls.py``, 90 s runs with and
without the request, interleaved):

* A bare 10 ms sleep loop (``--variant sleep``): the p99 wake-up lateness fell from
  0.5-1.6 ms to 0.2 ms.
* MCA_MPC paced (``--variant built``): the step p50 fell from 1.6-1.8 ms to 0.9-1.1 ms.
  Fallbacks fell from 23 to 5 in 4 runs each.

The rare long stalls (10-56 ms) remain: with the request, the hypervisor's steal time shows
them. Polling idle CPUs use all their cycles, so the request is held only for the block.
``docs/process-tuning.md`` says where each setting is used.
"""

from __future__ import annotations

import gc
import os
import struct
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from mca_runtime.exceptions import McaConfigError

__all__ = [
    "QOS_DEVICE",
    "cpu_wakeup_latency",
    "frozen_gc",
    "paused_gc",
    "realtime_scheduling",
    "request_refusal",
    "single_threaded_blas",
    "switch_interval",
]

QOS_DEVICE = "/dev/cpu_dma_latency"
"""The kernel's CPU wake-up latency request file (PM QoS, ``pm_qos_interface.rst``)."""


@contextmanager
def paused_gc() -> Iterator[None]:
    """No automatic garbage collection inside the block; the previous setting is restored.

    Explicit ``gc.collect()`` calls still work inside the block.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


@contextmanager
def frozen_gc() -> Iterator[None]:
    """Every object that exists on entry is ignored by the collector until the block ends."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """BLAS and LAPACK run with one thread inside the block (``threadpoolctl``)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


@contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """Hold the interpreter's thread switch interval at ``seconds`` for the block [s]."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


@contextmanager
def realtime_scheduling(priority: int | None) -> Iterator[None]:
    """Run the calling thread (and threads it starts) under SCHED_FIFO ``priority``.

    Parameters
    ----------
    priority : int or None
        SCHED_FIFO priority (1-99); None: the scheduling is left as it is.

    Raises
    ------
    McaConfigError
        If the process may not use SCHED_FIFO (needs root or CAP_SYS_NICE).
    """
    if priority is None:
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise McaConfigError(
            f"runner: priority {priority}: no permission for the real-time policy SCHED_FIFO "
            "(run as root or with CAP_SYS_NICE, or leave the priority unset)"
        ) from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


def request_refusal(device: str | None = None) -> str | None:
    """Why a wake-up latency request cannot be made on this system, or None if it can.

    Parameters
    ----------
    device : str, optional
        The PM QoS request file (default :data:`QOS_DEVICE`, looked up at call time).
    """
    device = device or QOS_DEVICE
    if not os.path.exists(device):
        return f"{device} does not exist (a Linux PM QoS file)"
    if not os.access(device, os.W_OK):
        return f"cannot write {device} (needs root or write access for the lab user)"
    return None


@contextmanager
def cpu_wakeup_latency(limit_us: int | None, device: str | None = None) -> Iterator[None]:
    """Hold a CPU wake-up latency limit of ``limit_us`` µs for the block.

    Parameters
    ----------
    limit_us : int or None
        Largest allowed exit latency of CPU idle states [µs]; 0 = poll, never halt. ``None``:
        no request (the block runs unchanged).
    device : str, optional
        The PM QoS request file (default :data:`QOS_DEVICE`, looked up at call time).

    Raises
    ------
    McaConfigError
        The limit is negative, or the request cannot be made: no such file (not Linux, or
        no PM QoS), or it cannot be opened for writing (needs root or write access).
    """
    if limit_us is None:
        yield
        return
    device = device or QOS_DEVICE
    if limit_us < 0:
        raise McaConfigError(f"runner: CPU wake-up latency must be >= 0 µs, got {limit_us!r}")
    try:
        descriptor = os.open(device, os.O_WRONLY)
    except FileNotFoundError:
        raise McaConfigError(
            f"runner: CPU wake-up latency {limit_us} µs: {device} does not exist (a Linux "
            "PM QoS file); leave the latency unset on this system"
        ) from None
    except OSError as error:
        raise McaConfigError(
            f"runner: CPU wake-up latency {limit_us} µs: cannot open {device} for writing "
            f"({error.strerror}; it needs root or write access for the lab user), or leave "
            "it unset"
        ) from None
    try:
        os.write(descriptor, struct.pack("=i", limit_us))  # the kernel reads a native s32
        yield
    finally:
        os.close(descriptor)
