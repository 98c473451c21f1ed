"""The data quality of a drive: what a recording lacks, shown to the leader when the drive ends.

Every vehicle state the simulator sent should be in the recording, on every 100 Hz topic, with
the command that answered it; a closed-loop cycle answered by the MCA's fallback, a workspace
supervision stop or a knob sample without a valid value is data of lesser quality. The
counts come from the drive as it was recorded (and the link's statistics); the protocol's
``[quality]`` thresholds decide when the console proposes to repeat the trial.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from study.protocol.definition import QualityThresholds

__all__ = ["DriveQuality"]


@dataclass(frozen=True)
class DriveQuality:
    """What one drive's recording holds and lacks.

    Attributes
    ----------
    samples : int
        Vehicle states recorded (each on every 100 Hz topic of the trial).
    missing : int
        Vehicle states the simulator sent that are not in the recording (on any topic).
    gaps : int
        Stretches of consecutive missing states.
    closed_loop : bool
        A live MCA answered (deadline misses apply).
    deadline_misses : int
        Closed loop: states answered by the MCA's fallback (the step missed its deadline).
    supervision_stops : int
        Workspace supervision stops of the MCA.
    knob_samples : int
        CR samples recorded (0 without CR).
    knob_invalid : int
        CR samples without a valid value (no value, not finite, out of range).
    knob_gaps : int
        Stretches of knob datagrams that never arrived (a UDP knob).
    refused_datagrams : int
        Datagrams refused on the simulator link and the knob (another sender, a wrong nonce,
        malformed): never used, counted.
    """

    samples: int
    missing: int
    gaps: int
    closed_loop: bool
    deadline_misses: int
    supervision_stops: int
    knob_samples: int
    knob_invalid: int
    knob_gaps: int
    refused_datagrams: int = 0

    @property
    def missing_pct(self) -> float:
        """Missing states [% of the states sent]."""
        sent = self.samples + self.missing
        return 100.0 * self.missing / sent if sent else 0.0

    @property
    def deadline_misses_pct(self) -> float:
        """Fallback cycles [% of the states recorded]."""
        return 100.0 * self.deadline_misses / self.samples if self.samples else 0.0

    @property
    def knob_invalid_pct(self) -> float:
        """CR samples without a valid value [%]."""
        return 100.0 * self.knob_invalid / self.knob_samples if self.knob_samples else 0.0

    def problems(self, limits: QualityThresholds) -> list[str]:
        """Return the values past the protocol's thresholds, in words (empty: all fine)."""
        found = []
        if self.missing_pct > limits.max_missing_samples_pct:
            found.append(f"{self.missing} samples missing ({self.missing_pct:.2f} % > "
                         f"{limits.max_missing_samples_pct:g} %)")
        if self.closed_loop and self.deadline_misses_pct > limits.max_deadline_misses_pct:
            found.append(f"{self.deadline_misses} deadline misses ({self.deadline_misses_pct:.2f}"
                         f" % > {limits.max_deadline_misses_pct:g} %)")
        if self.supervision_stops > limits.max_supervision_stops:
            found.append(f"{self.supervision_stops} supervision stops (> "
                         f"{limits.max_supervision_stops})")
        if self.knob_samples and self.knob_invalid_pct > limits.max_knob_invalid_pct:
            found.append(f"{self.knob_invalid} knob samples without a value "
                         f"({self.knob_invalid_pct:.2f} % > {limits.max_knob_invalid_pct:g} %)")
        return found

    def line(self) -> str:
        """One line for the console: every count, whether or not it is a problem."""
        parts = [f"{self.samples} samples recorded", f"{self.missing} missing in {self.gaps} "
                 "gap(s) on every 100 Hz topic"]
        if self.closed_loop:
            parts.append(f"{self.deadline_misses} deadline misses (fallback sent)")
        parts.append(f"{self.supervision_stops} supervision stops")
        if self.knob_samples:
            parts.append(f"knob: {self.knob_invalid} of {self.knob_samples} samples without a "
                         f"value, {self.knob_gaps} datagram gap(s)")
        if self.refused_datagrams:
            parts.append(f"{self.refused_datagrams} datagrams refused")
        return "; ".join(parts)

    def to_json(self) -> dict[str, object]:
        """Return the counts and shares, for the journal and the recording."""
        return {**asdict(self), "missing_pct": self.missing_pct,
                "deadline_misses_pct": self.deadline_misses_pct,
                "knob_invalid_pct": self.knob_invalid_pct}
