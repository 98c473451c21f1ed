"""Settings of the cuelab end of the simulator link and the vehicle states it delivers.

:class:`BridgeConfig` configures a :class:`~mca_runtime.link.bridge.Bridge`;
:class:`ReceivedVehicle` (one sample) and :class:`ReceivedBlock` (a lockstep block) are what
it hands back, each with the link metadata of its datagram.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_runtime.exceptions import BridgeConfigError
from mca_runtime.link.protocol import LOOPBACK, check_loopback
from mca_runtime.motion import SAMPLE_TIME, VehicleSample

__all__ = ["BridgeConfig", "ReceivedBlock", "ReceivedVehicle"]


@dataclass(frozen=True)
class BridgeConfig:
    """Settings of the cuelab end of the link (validated as a whole on construction)."""

    simulator_port: int
    """UDP port of the motion simulator on 127.0.0.1 (COMMAND and CONTROL go there)."""
    local_port: int = 0
    """Local UDP port (vehicle states, STATUS and FAULT arrive there); 0: any free port."""
    host: str = LOOPBACK
    """Always 127.0.0.1; anything else is refused."""
    lockstep: bool = False
    """Ask for lockstep: the driving simulation sends sample k+1 only after command k."""
    timeout_cycles: int = 10
    """Real-time mode: no vehicle state for more than this many 10 ms cycles is a
    :class:`BridgeTimeout`."""
    lockstep_timeout_s: float = 2.0
    """Lockstep mode: longest wait for the next vehicle state before a :class:`BridgeTimeout`
    [s] (generous: the wall clock is not the simulation clock there)."""
    ack_timeout_s: float = 2.0
    """Wait for the acknowledgement of a CONTROL message [s]."""
    receive_buffer_bytes: int = 1 << 20
    """Kernel receive buffer [bytes]."""

    def __post_init__(self) -> None:
        problems = []
        for what, port, ephemeral in (
            ("simulator_port", self.simulator_port, False),
            ("local_port", self.local_port, True),
        ):
            try:
                check_loopback(self.host, port, f"bridge {what}", allow_ephemeral=ephemeral)
            except BridgeConfigError as error:
                problems.append(str(error))
        if not isinstance(self.timeout_cycles, int) or self.timeout_cycles < 1:
            problems.append(
                f"timeout_cycles: expected an integer >= 1, got {self.timeout_cycles!r}"
            )
        for name in ("lockstep_timeout_s", "ack_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                problems.append(f"{name}: expected a positive number of seconds, got {value!r}")
        if problems:
            raise BridgeConfigError("; ".join(dict.fromkeys(problems)))

    @property
    def vehicle_timeout_s(self) -> float:
        """The vehicle-state timeout of the configured mode [s]."""
        return self.lockstep_timeout_s if self.lockstep else self.timeout_cycles * SAMPLE_TIME


@dataclass(frozen=True)
class ReceivedVehicle:
    """A vehicle state as received: the sample plus link metadata.

    Attributes
    ----------
    sample : VehicleSample
    seq : int
        Sequence number = sample index of the drive.
    sent_ns : int
        Sender's monotonic clock at sending [ns] (same clock as ``received_ns`` on one host).
    received_ns, received_wall_ns : int
        Host receive time: monotonic clock and wall clock (Unix epoch) [ns].
    knob_raw : float
        Knob device value forwarded by the driving simulation; NaN = none.
    """

    sample: VehicleSample
    seq: int
    sent_ns: int
    received_ns: int
    received_wall_ns: int
    knob_raw: float


@dataclass(frozen=True, eq=False)
class ReceivedBlock:
    """A block of consecutive vehicle states as received (lockstep runs with blocks).

    Attributes
    ----------
    records : numpy.ndarray
        Shape (n,), dtype :data:`~mca_runtime.link.protocol.VEHICLE_RECORD`: fields ``t``
        [s], ``f`` (n, 3) [m/s²], ``omega`` (n, 3) [rad/s], ``p`` (n, 3) [m], ``heading``
        [rad], ``speed`` [m/s], ``s`` [m], ``section``, ``knob_raw`` (NaN = none).
    seq : int
        Sequence number (= sample index) of the first sample; the others follow by 1.
    sent_ns, received_ns, received_wall_ns : int
        As in :class:`ReceivedVehicle`, for the datagram [ns].
    """

    records: np.ndarray
    seq: int
    sent_ns: int
    received_ns: int
    received_wall_ns: int

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.records.shape[0])

    def sample(self, i: int) -> VehicleSample:
        """Return sample ``i`` of the block (0-based) as a :class:`VehicleSample`."""
        r = self.records[i]
        return VehicleSample(float(r["t"]), r["f"].copy(), r["omega"].copy(), r["p"].copy(),
                             float(r["heading"]), float(r["speed"]), float(r["s"]),
                             int(r["section"]))
