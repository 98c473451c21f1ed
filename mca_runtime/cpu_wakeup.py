"""Keep idle CPUs quick to wake while a real-time loop runs (Linux PM QoS).

An idle CPU enters a sleep state, and leaving it takes time. In a virtual machine a halted
virtual CPU is also handed back to the host, which may take milliseconds to run it again. The
kernel's PM QoS interface bounds this wake-up latency: a process writes a limit in µs to
``/dev/cpu_dma_latency`` and holds the file open, and the cpuidle governor then only uses
states whose exit latency is within the limit. With 0 the CPUs poll when idle and never
halt. The request ends when the file is closed, also when the process dies. Simulator hosts
commonly hold such a request during a drive.

Measured on this machine (2 vCPUs; ``benchmarks/runner_stalls.py``, 90 s runs with and
without the request, interleaved):

* A bare 10 ms sleep loop (``--variant sleep``): the p99 wake-up lateness fell from
  0.5-1.6 ms to 0.2 ms.
* MCA_MPC paced (``--variant built``): the step p50 fell from 1.6-1.8 ms to 0.9-1.1 ms.
  Fallbacks fell from 23 to 5 in 4 runs each.

The rare long stalls (10-56 ms) remain: with the request, the hypervisor's steal time shows
them.

Polling idle CPUs use all their cycles. The request is therefore held only for the block,
and it is never made by default.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from contextlib import contextmanager

from mca_runtime.exceptions import McaConfigError

__all__ = ["QOS_DEVICE", "cpu_wakeup_latency", "request_refusal"]

QOS_DEVICE = "/dev/cpu_dma_latency"
"""The kernel's CPU wake-up latency request file (PM QoS, ``pm_qos_interface.rst``)."""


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
