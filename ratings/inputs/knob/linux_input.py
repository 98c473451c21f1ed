"""A gamepad or USB knob axis as the CR knob, through Linux evdev (``/dev/input/eventN``).

The device's absolute axis (``ABS_X`` of a knob, a trigger or stick of a gamepad) is read
without blocking at every 100 Hz sample: the events queued since the last sample are applied
in order and the newest value is the raw value, in the device's units. The protocol's knob
calibration (``raw_min``, ``raw_max``) maps it to the scale; :meth:`LinuxInputKnobSource.check`
says when the calibrated range is not within the axis' range (a calibration for another
device). The device is opened, not grabbed: other programs may read it too.

Needs the ``evdev`` package (Linux only) and read access to the device file.
"""

from __future__ import annotations

import select
from collections.abc import Iterable
from typing import Any

from ratings.exceptions import RatingInputError
from ratings.scale import KnobCalibration

__all__ = ["LinuxInputKnobSource", "apply_events"]

_EV_ABS = 3  # linux/input-event-codes.h


def apply_events(value: int, events: Iterable[Any], axis: int) -> int:
    """Return the axis value after ``events`` (objects with ``type``, ``code``, ``value``).

    Events of other types or axes leave it as it was; the last one of the axis wins.
    """
    for event in events:
        if event.type == _EV_ABS and event.code == axis:
            value = int(event.value)
    return value


class LinuxInputKnobSource:
    """The knob on an evdev device's absolute axis (lifecycle: open on construction, close).

    Parameters
    ----------
    path : str
        The device file, e.g. ``/dev/input/event5``.
    axis : str or None
        Axis name (``ABS_X``, ``ABS_RZ`` …); None: the device's first absolute axis.

    Raises
    ------
    RatingInputError
        The ``evdev`` package is missing, the device cannot be opened, or it has no such
        absolute axis.
    """

    def __init__(self, path: str, axis: str | None = None) -> None:
        try:
            import evdev
        except ImportError:
            raise RatingInputError("knob evdev: the evdev package is not installed (Linux only; "
                                   "pip install -e '.[knob]', needs a C compiler)") from None
        try:
            self.device = evdev.InputDevice(path)
        except OSError as error:
            raise RatingInputError(f"knob evdev: cannot open {path}: {error.strerror} (the lab "
                                   "user needs read access, e.g. the 'input' group)") from None
        axes = dict(self.device.capabilities().get(_EV_ABS, []))
        names = {code: evdev.ecodes.ABS[code] for code in axes}
        if not axes:
            self.device.close()
            raise RatingInputError(f"knob evdev: {path} ({self.device.name}) has no absolute "
                                   "axis")
        if axis is None:
            code = min(axes)
        else:
            code = evdev.ecodes.ecodes.get(axis)
            if code not in axes:
                self.device.close()
                known = ", ".join(_name(names[c]) for c in sorted(axes))
                raise RatingInputError(f"knob evdev: {path} has no axis {axis}; its absolute "
                                       f"axes: {known}")
        self.path, self.axis, self.axis_name = path, code, _name(names[code])
        self.info = axes[code]
        """The axis' ``AbsInfo``: value, min, max, fuzz, flat, resolution."""
        self._value = int(self.device.absinfo(code).value)

    def check(self, calibration: KnobCalibration) -> str | None:
        """Why ``calibration`` does not fit the axis' range, or None if it does."""
        low, high = sorted((calibration.raw_min, calibration.raw_max))
        if low < self.info.min or high > self.info.max:
            return (f"knob calibration {calibration.raw_min:g}-{calibration.raw_max:g} is not "
                    f"within the range {self.info.min}-{self.info.max} of {self.axis_name} of "
                    f"{self.path} ({self.device.name})")
        return None

    def read(self, t: float) -> float:
        """Apply the queued events (non-blocking) and return the axis value [device units]."""
        try:
            events = list(self.device.read())
        except BlockingIOError:
            events = []
        self._value = apply_events(self._value, events, self.axis)
        return float(self._value)

    def wait(self, timeout: float) -> bool:
        """Block until events are waiting or ``timeout`` [s] passed; return whether some are."""
        readable, _, _ = select.select([self.device.fd], [], [], max(timeout, 0.0))
        return bool(readable)

    def take_events(self) -> list[tuple[float, str, dict[str, Any]]]:
        """No input events to report: an evdev device has no datagrams to lose."""
        return []

    def close(self) -> None:
        """Close the device."""
        self.device.close()


def _name(name: str | list[str]) -> str:
    """Return an axis' name (evdev lists aliases, ``["ABS_MISC", ...]``, for some codes)."""
    return name if isinstance(name, str) else name[0]
