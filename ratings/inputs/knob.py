"""The continuous-rating knob (CR): sources, calibration and the 100 Hz sampler.

Participants rate perceived motion incongruence continuously with a rotary knob on the
centre console, on an 11-point 0-10 scale (0 = real driving sensation, 10 = large motion
mismatch), logged every 10 ms (thesis ch. 6.4.2, 8.5.4). Here a :class:`Knob` takes one
sample per 100 Hz step of the trial loop from a *source*, keeps the raw device value, and
maps it to the scale with the protocol's linear :class:`KnobCalibration`. A raw value that is
missing, not finite or outside the calibrated range gives ``value = None`` and a flag; it is
recorded raw, never clipped.

Sources (anything with ``read(t) -> float | None``):

* :class:`UdpKnobSource` — datagrams on 127.0.0.1. **Datagram format** (12 bytes, network
  byte order, ``struct`` format ``!Id``): ``seq`` uint32, the device's datagram counter,
  +1 per datagram, wrapping at 2**32; ``raw`` float64 IEEE 754, the device value (NaN
  allowed). Datagrams of another size are counted as malformed and ignored; a jump in
  ``seq`` is a gap (datagrams lost), a repeated or older ``seq`` is ignored. Each sample uses
  the newest datagram received so far. See ``docs/knob-udp.md``.
* :class:`KeyboardKnobSource` — up/down keys and the mouse wheel in the leader's console,
  fed by key events (testable without a terminal).
* :class:`SyntheticKnobSource` — a function of trial time, for simulated participants.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.motion import SAMPLE_TIME
from ratings.exceptions import RatingInputError
from ratings.recording.topics import nonfinite_to_json
from ratings.scale import KnobCalibration

__all__ = [
    "DATAGRAM",
    "DatagramGap",
    "KeyboardKnobSource",
    "Knob",
    "KnobSample",
    "KnobSource",
    "SyntheticKnobSource",
    "UdpKnobSource",
    "decode_knob_datagram",
    "encode_knob_datagram",
]

DATAGRAM = struct.Struct("!Id")
"""Knob datagram: seq (uint32), raw (float64), big-endian, 12 bytes."""

_SEQ_MOD = 2**32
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


# --- sources -------------------------------------------------------------------------------


def encode_knob_datagram(seq: int, raw: float) -> bytes:
    """Encode one knob datagram (``!Id``: seq mod 2**32, raw float64)."""
    return DATAGRAM.pack(seq % _SEQ_MOD, raw)


def decode_knob_datagram(data: bytes) -> tuple[int, float] | None:
    """Decode one knob datagram into (seq, raw); None if it has the wrong size."""
    return DATAGRAM.unpack(data) if len(data) == DATAGRAM.size else None


@dataclass(frozen=True)
class DatagramGap:
    """Knob datagrams that never arrived.

    Attributes
    ----------
    first_missing : int
        ``seq`` of the first missing datagram.
    count : int
        Number of missing datagrams.
    t : float
        Trial time at which the gap was noticed [s].
    """

    first_missing: int
    count: int
    t: float

    def event_detail(self) -> dict[str, int]:
        """Return the detail of a ``knob_datagram_gap`` event."""
        return {"first_missing": self.first_missing, "count": self.count}


class UdpKnobSource:
    """Knob datagrams on a local UDP port (format in the module docstring).

    Parameters
    ----------
    port : int
        UDP port on 127.0.0.1 (0: any free port, see :attr:`address`).
    stale_after : float or None
        Wall time [s] after which the newest datagram no longer counts (``read`` gives None);
        None keeps it forever (a knob that sends only on change).
    host : str
        Interface; loopback only, unless a real device network is set up on purpose.
    """

    def __init__(
        self, port: int = 0, *, stale_after: float | None = None, host: str = "127.0.0.1"
    ) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._socket.bind((host, port))
        except OSError as error:
            self._socket.close()
            raise RatingInputError(f"knob: cannot bind UDP {host}:{port}: {error}") from None
        self._socket.setblocking(False)
        self.stale_after = stale_after
        self._seq: int | None = None
        self._raw: float | None = None
        self._received_at = 0.0
        self._new_gaps: list[DatagramGap] = []
        self.received = 0
        """Datagrams accepted."""
        self.lost = 0
        """Datagrams missing according to ``seq``."""
        self.duplicates = 0
        """Datagrams with a repeated or older ``seq`` (ignored)."""
        self.malformed = 0
        """Datagrams of the wrong size (ignored)."""

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the source listens on."""
        return self._socket.getsockname()

    def read(self, t: float) -> float | None:
        """Drain pending datagrams and return the newest raw value (None if none or stale)."""
        while True:
            try:
                data = self._socket.recv(64)
            except BlockingIOError:
                break
            self._accept(data, t)
        if self._seq is None:
            return None
        if self.stale_after is not None and time.monotonic() - self._received_at > self.stale_after:
            return None
        return self._raw

    def _accept(self, data: bytes, t: float) -> None:
        decoded = decode_knob_datagram(data)
        if decoded is None:
            self.malformed += 1
            return
        seq, raw = decoded
        if self._seq is not None:
            step = (seq - self._seq) % _SEQ_MOD
            if step == 0 or step >= _SEQ_MOD // 2:
                self.duplicates += 1
                return
            if step > 1:
                self._new_gaps.append(DatagramGap((self._seq + 1) % _SEQ_MOD, step - 1, t))
                self.lost += step - 1
        self._seq, self._raw = seq, raw
        self._received_at = time.monotonic()
        self.received += 1

    def take_gaps(self) -> list[DatagramGap]:
        """Return the gaps noticed since the last call (to record as events)."""
        gaps, self._new_gaps = self._new_gaps, []
        return gaps

    def close(self) -> None:
        """Close the socket."""
        self._socket.close()

    def __enter__(self) -> UdpKnobSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class KeyboardKnobSource:
    """A knob worked with keys or the mouse wheel: integer steps between two end stops.

    The raw value is the step position ``0 .. steps``; use :attr:`calibration` with it. The
    end stops are the device's (as on the physical knob), not a clipping of recorded data.

    Parameters
    ----------
    steps : int
        Steps from rating 0 to 10 (20: half a point per key press).
    start : int
        Initial position.
    """

    KEYS: ClassVar[Mapping[str, int]] = MappingProxyType(
        {"up": 1, "down": -1, "page_up": 4, "page_down": -4}
    )
    """Relative keys and their steps; ``home``/``end`` jump to the end stops."""

    def __init__(self, steps: int = 20, start: int = 0) -> None:
        if steps < 1 or not 0 <= start <= steps:
            raise RatingInputError(
                f"keyboard knob: need steps >= 1 and 0 <= start <= steps, "
                f"got steps={steps}, start={start}"
            )
        self.steps = steps
        self.position = start

    @property
    def calibration(self) -> KnobCalibration:
        """Calibration of the step positions: 0 → rating 0, ``steps`` → rating 10."""
        return KnobCalibration(0.0, float(self.steps))

    def press(self, key: str) -> None:
        """Apply one key event (``up``, ``down``, ``page_up``, ``page_down``, ``home``, ``end``)."""
        if key == "home":
            self.position = 0
        elif key == "end":
            self.position = self.steps
        elif key in self.KEYS:
            self._move(self.KEYS[key])
        else:
            raise RatingInputError(
                f"keyboard knob: unknown key {key!r}; expected one of "
                f"{', '.join([*self.KEYS, 'home', 'end'])}"
            )

    def wheel(self, clicks: int) -> None:
        """Apply mouse-wheel clicks (positive: up)."""
        self._move(int(clicks))

    def _move(self, steps: int) -> None:
        self.position = min(self.steps, max(0, self.position + steps))

    def read(self, t: float) -> float:
        """Return the current step position."""
        return float(self.position)


class SyntheticKnobSource:
    """Raw values from a function of trial time (simulated participants).

    Parameters
    ----------
    function : callable
        ``function(t) -> raw`` for trial time ``t`` [s]; may return None or NaN.
    block_function : callable, optional
        ``block_function(t) -> raw`` for an array of times (n,) [s]: the same values as an
        array (NaN allowed, no None), for :meth:`Knob.sample_block`.
    """

    def __init__(self, function: Callable[[float], float | None],
                 block_function: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.function = function
        self.block_function = block_function

    def read(self, t: float) -> float | None:
        """Return ``function(t)``."""
        return self.function(t)

    def read_block(self, t: np.ndarray) -> np.ndarray:
        """Return ``block_function(t)``.

        Raises
        ------
        RatingInputError
            No ``block_function`` was given.
        """
        if self.block_function is None:
            raise RatingInputError("synthetic knob: no block function given; it reads one "
                                   "sample at a time")
        return self.block_function(t)
