"""The continuous-rating knob (CR): the 100 Hz sampler and the source interface.

Participants rate perceived motion incongruence continuously with a rotary knob on the
centre console, on an 11-point 0-10 scale (0 = real driving sensation, 10 = large motion
mismatch), logged every 10 ms (thesis ch. 6.4.2, 8.5.4). Here a :class:`Knob` takes one
sample per 100 Hz step of the trial loop from a *source*, keeps the raw device value, and
maps it to the scale with the protocol's linear :class:`KnobCalibration`. A raw value that is
missing, not finite or outside the calibrated range gives ``value = None`` and a flag; it is
recorded raw, never clipped.

Sources (anything with ``read(t) -> float | None``) live beside this module:
:mod:`.udp` (a knob device sending datagrams on 127.0.0.1, with a handshake that pins the
device and a session nonce), :mod:`.keyboard` (keys in the leader's console),
:mod:`.linux_input` (a gamepad or USB knob axis through Linux evdev), :mod:`.synthetic`
(a function of trial time, for simulated participants). A source that also has
``take_events() -> list of (t, kind, detail)`` reports what happened to its input (gaps,
re-synchronisations, refused datagrams) as ``/trial/events`` records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.motion import SAMPLE_TIME
from ratings.exceptions import RatingInputError
from ratings.recording.topics import nonfinite_to_json
from ratings.scale import KnobCalibration

__all__ = ["Knob", "KnobSample", "KnobSource"]

_GRID_TOLERANCE = 1e-6  # [s] how far a sample time may lie off the 100 Hz grid

Flag = Literal["ok", "no_value", "not_finite", "out_of_range"]


@dataclass(frozen=True)
class KnobSample:
    """One 100 Hz sample of the knob.

    Attributes
    ----------
    t : float
        Time since trial start [s].
    seq : int
        Sample number on the 100 Hz grid (``t = seq * 10 ms``).
    raw : float or None
        Device value [device units]; None if the source had none.
    value : float or None
        Rating 0-10, None when ``raw`` is invalid (see :attr:`flag`).
    """

    t: float
    seq: int
    raw: float | None
    value: float | None

    @property
    def flag(self) -> Flag:
        """Why :attr:`value` is None (``ok`` when it is not)."""
        if self.value is not None:
            return "ok"
        if self.raw is None:
            return "no_value"
        return "not_finite" if not math.isfinite(self.raw) else "out_of_range"

    def message(self) -> dict[str, Any]:
        """Return the ``/rating/continuous`` message (non-finite raw values spelled out)."""
        return {
            "t": self.t,
            "value": self.value,
            "raw": nonfinite_to_json(self.raw),
            "seq": self.seq,
        }


class KnobSource(Protocol):
    """Anything the knob can be sampled from."""

    def read(self, t: float) -> float | None:
        """Return the current raw device value at trial time ``t`` [s], or None."""


class Knob:
    """The continuous-rating knob: samples a source on the fixed 100 Hz grid.

    Parameters
    ----------
    source : KnobSource
        Where raw values come from.
    calibration : KnobCalibration
        Raw → 0-10 map of the protocol.
    sample_time : float
        Grid spacing [s] (10 ms).
    """

    def __init__(
        self, source: KnobSource, calibration: KnobCalibration, sample_time: float = SAMPLE_TIME
    ) -> None:
        self.source = source
        self.calibration = calibration
        self.sample_time = sample_time
        self._last_seq: int | None = None

    def sample(self, t: float) -> KnobSample:
        """Take the sample at trial time ``t`` [s] (on the grid, later than the last one).

        A skipped grid point leaves a gap in ``seq``, which the reader reports.

        Raises
        ------
        RatingInputError
            ``t`` is off the grid or not later than the previous sample.
        """
        seq = round(t / self.sample_time)
        if abs(t - seq * self.sample_time) > _GRID_TOLERANCE or seq < 0:
            raise RatingInputError(
                f"knob: t = {t!r} s is not a sample time of the {1 / self.sample_time:g} Hz grid"
            )
        if self._last_seq is not None and seq <= self._last_seq:
            raise RatingInputError(
                f"knob: sample {seq} (t = {t!r} s) is not after the last sample {self._last_seq}"
            )
        raw = self.source.read(t)
        raw = None if raw is None else float(raw)
        self._last_seq = seq
        return KnobSample(t=float(t), seq=seq, raw=raw, value=self.calibration.rating(raw))

    def sample_block(self, t: ArrayLike) -> dict[str, np.ndarray]:
        """Take the samples at trial times ``t`` (n,) [s] at once (fast synthetic drives).

        The same samples as n :meth:`sample` calls, as the ``/rating/continuous`` block
        columns of :meth:`ratings.recording.recorder.Recorder.write_block`: ``t``, ``value`` (NaN
        where the rating is invalid: null), ``raw``, ``seq``. The source must read blocks
        (``read_block(t) -> array``, e.g. :class:`SyntheticKnobSource` with one).

        Raises
        ------
        RatingInputError
            A time is off the grid or not after the previous sample, or the source cannot
            read blocks.
        """
        t = np.asarray(t, dtype=float)
        seq = np.rint(t / self.sample_time).astype(np.int64)  # round(), ties to even
        off = (np.abs(t - seq * self.sample_time) > _GRID_TOLERANCE) | (seq < 0)
        if off.any():
            bad = float(t[np.argmax(off)])
            raise RatingInputError(
                f"knob: t = {bad!r} s is not a sample time of the {1 / self.sample_time:g} Hz grid"
            )
        previous = np.concatenate(([-1 if self._last_seq is None else self._last_seq], seq[:-1]))
        if np.any(seq <= previous):
            k = int(np.argmax(seq <= previous))
            raise RatingInputError(f"knob: sample {seq[k]} (t = {float(t[k])!r} s) is not after "
                                   f"the last sample {previous[k]}")
        read_block = getattr(self.source, "read_block", None)
        if read_block is None:
            raise RatingInputError(f"knob: the source {type(self.source).__name__} reads one "
                                   "sample at a time, not blocks")
        raw = np.asarray(read_block(t), dtype=float)
        if seq.size:
            self._last_seq = int(seq[-1])
        return {"t": t, "value": self.calibration.ratings(raw), "raw": raw, "seq": seq}
