"""A knob worked with keys in the leader's console: the CR input of a session without hardware.

The position moves in integer steps between the two end stops of the scale (0 and 10, as a
physical knob's stops), 20 steps by default: half a point per key press. The raw value is
given in the protocol's device units (the position mapped through the knob calibration), so
the recording stores it with the same calibration as a hardware knob would, and the
rating is exactly the position. The position lives in shared memory: the console thread that
reads the keys moves it, and the 100 Hz loop — in another process — reads it every sample.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

from ratings.exceptions import RatingInputError
from ratings.scale import SCALE_MAX, KnobCalibration

__all__ = ["KeyboardKnobSource"]


class KeyboardKnobSource:
    """A knob on the keyboard: integer steps between the end stops of the rating scale.

    Parameters
    ----------
    calibration : KnobCalibration
        The protocol's calibration; raw values are given in its device units.
    steps : int
        Steps from rating 0 to 10 (20: half a point per key press).
    start : int
        Initial position (0: rating 0).
    """

    KEYS: ClassVar[Mapping[str, int]] = MappingProxyType(
        {"up": 1, "down": -1, "page_up": 4, "page_down": -4}
    )
    """Relative keys and their steps; ``home``/``end`` jump to the end stops."""

    def __init__(self, calibration: KnobCalibration, steps: int = 20, start: int = 0) -> None:
        if steps < 1 or not 0 <= start <= steps:
            raise RatingInputError(
                f"keyboard knob: need steps >= 1 and 0 <= start <= steps, "
                f"got steps={steps}, start={start}"
            )
        self.calibration = calibration
        self.steps = steps
        self._position = multiprocessing.RawValue("i", start)  # shared with forked processes

    @property
    def position(self) -> int:
        """Current step position, 0 … ``steps``."""
        return int(self._position.value)

    @property
    def rating(self) -> float:
        """The rating of the current position (0-10)."""
        return SCALE_MAX * self.position / self.steps

    def press(self, key: str) -> None:
        """Apply one key (``up``, ``down``, ``page_up``, ``page_down``, ``home``, ``end``)."""
        if key == "home":
            self._position.value = 0
        elif key == "end":
            self._position.value = self.steps
        elif key in self.KEYS:
            self._position.value = min(self.steps, max(0, self.position + self.KEYS[key]))
        else:
            raise RatingInputError(
                f"keyboard knob: unknown key {key!r}; expected one of "
                f"{', '.join([*self.KEYS, 'home', 'end'])}"
            )

    def read(self, t: float) -> float:
        """Return the raw device value of the current position."""
        return self.calibration.raw(self.rating)
