"""The rating scale of cuelab: its range, the knob's calibration onto it, the 5 Hz rating grid.

Participants rate perceived motion incongruence on an 11-point 0-10 scale (0 = real driving
sensation, 10 = large motion mismatch; thesis ch. 6.4.2, 8.5.4). The knob's raw device value
is mapped onto it by the protocol's linear :class:`KnobCalibration`, which every recording
stores in the channel metadata of ``/rating/continuous``. The rating model and the synthetic
participants work on the continuous rating resampled to 5 Hz (:data:`RATING_SAMPLE_TIME`,
ch. 6.6.4). Every part of cuelab takes these from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ratings.exceptions import CalibrationError

__all__ = ["RATING_SAMPLE_TIME", "SCALE_MAX", "KnobCalibration"]

SCALE_MAX = 10.0
"""Top of the rating scale; the bottom is 0."""

RATING_SAMPLE_TIME = 0.2
"""Sample time of the rating model's data [s] (5 Hz, thesis ch. 6.6.4)."""

@dataclass(frozen=True)
class KnobCalibration:
    """Linear map from raw device values to the 0-10 rating scale (from the protocol).

    ``value = 10 (raw - raw_min) / (raw_max - raw_min)``; valid only for finite ``raw`` with
    ``0 <= value <= 10`` (either end point may be the larger, for knobs turning the other way).

    Attributes
    ----------
    raw_min : float
        Raw device value at rating 0 [device units].
    raw_max : float
        Raw device value at rating 10 [device units].
    """

    raw_min: float
    raw_max: float

    def __post_init__(self) -> None:
        for name in ("raw_min", "raw_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CalibrationError(
                    f"knob calibration: {name}: expected a number, got {value!r}"
                )
            if not math.isfinite(value):
                raise CalibrationError(f"knob calibration: {name}: must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.raw_min == self.raw_max:
            raise CalibrationError(
                f"knob calibration: raw_min and raw_max are both {self.raw_min!r}; they must differ"
            )

    def rating(self, raw: float | None) -> float | None:
        """Return the rating of a raw value; None if raw is missing, not finite or out of range."""
        if raw is None or not math.isfinite(raw):
            return None
        value = SCALE_MAX * (raw - self.raw_min) / (self.raw_max - self.raw_min)
        return value if 0.0 <= value <= SCALE_MAX else None

    def ratings(self, raw: ArrayLike) -> np.ndarray:
        """Vectorised :meth:`rating`: NaN where a raw value is invalid (same arithmetic)."""
        raw = np.asarray(raw, dtype=float)
        with np.errstate(invalid="ignore"):
            value = SCALE_MAX * (raw - self.raw_min) / (self.raw_max - self.raw_min)
            return np.where((value >= 0.0) & (value <= SCALE_MAX), value, np.nan)

    def raw(self, value: float) -> float:
        """Return the raw device value of a rating (inverse map, for synthetic sources)."""
        return self.raw_min + value / SCALE_MAX * (self.raw_max - self.raw_min)

    def channel_metadata(self) -> dict[str, str]:
        """Return the calibration as MCAP channel metadata of ``/rating/continuous``."""
        return {"raw_min": repr(self.raw_min), "raw_max": repr(self.raw_max)}

    @classmethod
    def from_channel_metadata(cls, metadata: Mapping[str, str]) -> KnobCalibration | None:
        """Read the calibration back from channel metadata (None if it is not there)."""
        if "raw_min" not in metadata or "raw_max" not in metadata:
            return None
        try:
            return cls(float(metadata["raw_min"]), float(metadata["raw_max"]))
        except ValueError as error:
            raise CalibrationError(f"knob calibration in channel metadata: {error}") from None

