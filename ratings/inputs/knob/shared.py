"""The knob's newest raw value in shared memory: read by the 100 Hz loop in another process.

The device end of a knob (a UDP device, an evdev axis, keys) is served in the session's
process by a :class:`KnobReader` thread — it keeps the handshake and the sequence state for
the whole session, also between drives — and the newest raw value is published in a
:class:`SharedKnob`. The real-time drive runs in a forked process of its own and reads the
value at every vehicle state, without a lock and without ever waiting for the session's
process: a torn read is detected by a sequence counter (a seqlock) and read again.
"""

from __future__ import annotations

import math
import multiprocessing
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

__all__ = ["KnobReader", "SharedKnob", "WaitableKnobSource"]


class SharedKnob:
    """One raw knob value shared with forked processes (single writer, many readers).

    ``NaN`` is published for "no value" (also for a source that gave None).
    """

    def __init__(self) -> None:
        self._counter = multiprocessing.RawValue("Q", 0)  # odd while a write is under way
        self._raw = multiprocessing.RawValue("d", math.nan)
        self._updated_ns = multiprocessing.RawValue("q", 0)

    def write(self, raw: float | None) -> None:
        """Publish ``raw`` (None: no value). One writer only."""
        self._counter.value += 1
        self._raw.value = math.nan if raw is None else float(raw)
        self._updated_ns.value = time.monotonic_ns()
        self._counter.value += 1

    def read(self, t: float | None = None) -> float | None:
        """Return the newest raw value (None: none yet, or the source had none)."""
        while True:
            before = self._counter.value
            raw = self._raw.value
            if before % 2 == 0 and self._counter.value == before:
                return None if math.isnan(raw) else raw

    @property
    def age_s(self) -> float:
        """Time since the value was last published [s] (inf before the first)."""
        updated = self._updated_ns.value
        return math.inf if updated == 0 else (time.monotonic_ns() - updated) * 1e-9


class WaitableKnobSource(Protocol):
    """A device-backed knob source a thread can serve (UDP, evdev)."""

    def read(self, t: float) -> float | None:
        """Process what has arrived and return the newest raw value."""

    def wait(self, timeout: float) -> bool:
        """Block until input may be waiting or ``timeout`` [s] passed."""

    def take_events(self) -> list[tuple[float, str, dict[str, Any]]]:
        """Return what happened to the input since the last call."""


class KnobReader:
    """A thread that serves a knob source and publishes its value (lifecycle: start, close).

    Parameters
    ----------
    source : WaitableKnobSource
    shared : SharedKnob, optional
        Where the value goes (a new one by default).
    clock : callable
        ``clock() -> float``: the trial time to stamp the source's events with [s] (the
        session passes the time of the newest recorded sample).
    """

    def __init__(self, source: WaitableKnobSource, shared: SharedKnob | None = None,
                 clock: Callable[[], float] = lambda: 0.0) -> None:
        self.source = source
        self.shared = shared or SharedKnob()
        self.clock = clock
        self._stop = threading.Event()
        self._events: list[tuple[float, str, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, name="knob-reader", daemon=True)
        self.error: BaseException | None = None

    def start(self) -> KnobReader:
        """Start serving."""
        self._thread.start()
        return self

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                self.source.wait(0.05)
                raw = self.source.read(self.clock())
                self.shared.write(raw)
                events = self.source.take_events()
                if events:
                    with self._lock:
                        self._events.extend(events)
        except BaseException as error:  # reported by take_events: the session must know
            self.error = error

    def read(self, t: float | None = None) -> float | None:
        """Return the newest published raw value."""
        return self.shared.read(t)

    def take_events(self) -> list[tuple[float, str, dict[str, Any]]]:
        """Return the source's events since the last call (and a failure of the thread)."""
        with self._lock:
            events, self._events = self._events, []
        if self.error is not None:
            events.append((self.clock(), "knob_failed", {"error": repr(self.error)}))
            self.error = None
        return events

    def close(self) -> None:
        """Stop the thread and close the source."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)
        close = getattr(self.source, "close", None)
        if close is not None:
            close()
