"""Settings of the emulated simulator and the summary of what it did (see :mod:`.emulator`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from mca_runtime.exceptions import BridgeConfigError
from mca_runtime.link.protocol import LOOPBACK, check_loopback
from mca_runtime.link.statistics import LinkStatistics
from mca_runtime.motion import SAMPLE_TIME

__all__ = ["EmulatorConfig", "EmulatorSummary"]


@dataclass(frozen=True)
class EmulatorConfig:
    """Settings of the emulator (validated as a whole on construction)."""

    port: int = 0
    """UDP port on 127.0.0.1 to listen on; 0: any free port (see :attr:`Emulator.port`)."""
    host: str = LOOPBACK
    """Always 127.0.0.1; anything else is refused."""
    lockstep: bool = False
    """Lockstep mode (see the module docstring); else real time."""
    speed: float = 1.0
    """Real-time mode: wall-clock speed-up, samples go out every ``SAMPLE_TIME / speed``."""
    command_timeout_cycles: int = 10
    """Real-time mode: cycles without a command while driving before a COMMAND_TIMEOUT."""
    lockstep_timeout_s: float = 2.0
    """Lockstep mode: wait for the command answering a sample before a COMMAND_TIMEOUT [s]."""
    receive_buffer_bytes: int = 1 << 20
    """Kernel receive buffer [bytes]."""

    def __post_init__(self) -> None:
        problems = []
        try:
            check_loopback(self.host, self.port, "emulator address", allow_ephemeral=True)
        except BridgeConfigError as error:
            problems.append(str(error))
        speed = self.speed
        if not (isinstance(speed, int | float) and math.isfinite(speed) and speed > 0):
            problems.append(f"speed: expected a positive number, got {speed!r}")
        elif self.lockstep and self.speed != 1.0:
            problems.append(
                f"speed: applies to real-time mode only; lockstep runs as fast as cuelab "
                f"answers (got speed {self.speed!r} with lockstep)"
            )
        if not isinstance(self.command_timeout_cycles, int) or self.command_timeout_cycles < 1:
            problems.append(
                "command_timeout_cycles: expected an integer >= 1, "
                f"got {self.command_timeout_cycles!r}"
            )
        value = self.lockstep_timeout_s
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            problems.append(f"lockstep_timeout_s: expected a positive number, got {value!r}")
        if problems:
            raise BridgeConfigError("; ".join(problems))

    @property
    def period_s(self) -> float:
        """Wall-clock time between two vehicle states in real-time mode [s]."""
        return SAMPLE_TIME / self.speed


@dataclass(frozen=True)
class EmulatorSummary:
    """What the emulator did over its lifetime.

    Attributes
    ----------
    runs : int
        Drives started.
    samples_sent : int
        Vehicle states sent.
    late_sends : int
        Real-time mode: vehicle states sent more than one period after they were due.
    commands_received : int
        Distinct commands received (duplicates excluded).
    commands_accepted : int
        Commands within the limits that the simulator followed.
    commands_rejected : int
        Commands beyond a limit (each gave a LIMIT fault and a HOLD).
    commands_ignored : int
        Commands received while idle, in HOLD or in ESTOP, or late (older than one followed).
    faults : dict of str to int
        FAULT messages sent, by code (``limit``, ``estop``, ``command_timeout``, ...).
    command_links : tuple of LinkStatistics
        Arrival statistics of the command stream (lost, duplicated, late, largest gap ...),
        one per run.
    bad_datagrams : dict of str to int
        Datagrams that could not be used, by reason.
    first_limit_fault : str
        The first limit violation, in words ("" if none).
    """

    runs: int
    samples_sent: int
    late_sends: int
    commands_received: int
    commands_accepted: int
    commands_rejected: int
    commands_ignored: int
    faults: Mapping[str, int]
    command_links: tuple[LinkStatistics, ...]
    bad_datagrams: Mapping[str, int]
    first_limit_fault: str = ""

    def lines(self) -> list[str]:
        """Return the summary as human-readable lines."""
        faults = ", ".join(f"{k} {v}" for k, v in sorted(self.faults.items())) or "none"
        bad = ", ".join(f"{k} {v}" for k, v in sorted(self.bad_datagrams.items())) or "none"
        links = self.command_links
        lost, duplicated, late = (
            sum(getattr(c, key) for c in links) for key in ("lost", "duplicated", "late")
        )
        gap = max((c.max_gap for c in links), default=0)
        lines = [
            f"runs: {self.runs}; vehicle states sent: {self.samples_sent} "
            f"({self.late_sends} late)",
            f"commands received: {self.commands_received} (accepted {self.commands_accepted}, "
            f"rejected {self.commands_rejected}, ignored {self.commands_ignored}); "
            f"lost {lost}, duplicated {duplicated}, late {late}, largest gap {gap}",
            f"faults: {faults}; bad datagrams: {bad}",
        ]
        if self.first_limit_fault:
            lines.append(f"first limit fault: {self.first_limit_fault}")
        return lines
