"""A knob device on UDP (127.0.0.1): handshake, session nonce, sequence handling (docs/knob-udp.md).

Datagrams (network byte order; ``struct`` formats below), all starting with the magic
``b"CRK2"`` and a type byte:

* **HELLO** (device → cuelab, ``!4sB3x``, 8 bytes): a device announces itself.
* **WELCOME** (cuelab → device, ``!4sB3xQ``, 16 bytes): the session's random 64-bit nonce,
  sent to the address and port the HELLO came from.
* **SAMPLE** (device → cuelab, ``!4sB3xQId``, 28 bytes): the nonce, ``seq`` (uint32, +1 per
  datagram, wraps) and ``raw`` (float64, device units; NaN allowed).

**Only the established peer is heard.** The first HELLO makes its sender (address and port)
the peer and is answered with the nonce; from then on a SAMPLE counts only if it comes from
the peer and carries the nonce. Anything else — another port, another nonce, another size or
magic, a sender outside 127.0.0.1 — is counted by reason and never changes the value; the
counts are reported as one ``knob_datagrams_refused`` event per second at most. A HELLO from
another port is refused too, unless the peer has been silent for ``rebind_after_s`` (a device
that restarted on a new port): then the new sender becomes the peer (event ``knob_peer``).
A HELLO from the peer is answered again (a WELCOME that got lost).

**Sequence numbers.** A ``seq`` 1 … :data:`MAX_STEP` ahead of the last is accepted (more than
1: the datagrams between were lost, event ``knob_datagram_gap``); the same ``seq`` is a
duplicate and one up to :data:`MAX_STEP` behind is late (both ignored and counted). Any other
``seq`` — a counter that restarted or jumped — re-synchronises at once: the datagram is
accepted and the event ``knob_seq_resync`` names the old and the new number. So no single
datagram can freeze the rating.

:meth:`UdpKnobSource.begin_drive` drains what queued between two drives (the socket buffer may
overflow during a break) and starts the new drive's sequence from the newest datagram, without
a gap event: gaps are counted within drives. :class:`UdpKnobDevice` is the device end (dry runs,
the real-time session benchmark, tests).
"""

from __future__ import annotations

import math
import secrets
import select
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from ratings.exceptions import RatingInputError

__all__ = [
    "HELLO",
    "MAGIC",
    "MAX_STEP",
    "SAMPLE",
    "WELCOME",
    "UdpKnobDevice",
    "UdpKnobSource",
    "decode_sample",
    "encode_hello",
    "encode_sample",
]

MAGIC = b"CRK2"
HELLO = struct.Struct("!4sB3x")
"""HELLO: magic, type 1 (8 bytes)."""
WELCOME = struct.Struct("!4sB3xQ")
"""WELCOME: magic, type 2, nonce (16 bytes)."""
SAMPLE = struct.Struct("!4sB3xQId")
"""SAMPLE: magic, type 3, nonce, seq, raw (28 bytes)."""
_HELLO, _WELCOME, _SAMPLE = 1, 2, 3
MAX_STEP = 1000
"""Largest forward step of ``seq`` taken as the same sequence (10 s at 100 Hz); beyond it, and
for any step backwards of more than this, the source re-synchronises."""
_SEQ_MOD = 2**32
LOOPBACK = "127.0.0.1"


def encode_hello() -> bytes:
    """Return a HELLO datagram."""
    return HELLO.pack(MAGIC, _HELLO)


def encode_sample(nonce: int, seq: int, raw: float) -> bytes:
    """Return a SAMPLE datagram (``seq`` taken modulo 2**32)."""
    return SAMPLE.pack(MAGIC, _SAMPLE, nonce, seq % _SEQ_MOD, raw)


def decode_sample(data: bytes) -> tuple[int, int, float] | None:
    """Return (nonce, seq, raw) of a SAMPLE datagram; None if it is not one."""
    if len(data) != SAMPLE.size:
        return None
    magic, kind, nonce, seq, raw = SAMPLE.unpack(data)
    return (nonce, seq, raw) if magic == MAGIC and kind == _SAMPLE else None


class UdpKnobSource:
    """Knob datagrams on a local UDP port, from the one device the handshake established.

    Parameters
    ----------
    port : int
        UDP port on 127.0.0.1 (0: any free port, see :attr:`address`).
    stale_after : float or None
        Wall time [s] after which the newest value no longer counts (``read`` gives None);
        None keeps it (a knob that sends only on change).
    rebind_after_s : float
        A HELLO from a new port is accepted once the peer has been silent this long [s].
    """

    def __init__(self, port: int = 0, *, stale_after: float | None = None,
                 rebind_after_s: float = 2.0) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._socket.bind((LOOPBACK, port))
        except OSError as error:
            self._socket.close()
            raise RatingInputError(f"knob: cannot bind UDP {LOOPBACK}:{port}: {error}") from None
        self._socket.setblocking(False)
        self.stale_after = stale_after
        self.rebind_after_s = rebind_after_s
        self.nonce = secrets.randbits(64)
        """This session's nonce: a SAMPLE must carry it."""
        self.peer: tuple[str, int] | None = None
        """(address, port) of the established device."""
        self._seq: int | None = None
        self._raw: float | None = None
        self._received_at = -math.inf
        self._events: list[tuple[float, str, dict[str, Any]]] = []
        self._refused_since: Counter[str] = Counter()
        self._summary_at = -math.inf
        self.received = 0
        """SAMPLE datagrams accepted."""
        self.lost = 0
        """Datagrams missing according to ``seq`` (within drives)."""
        self.duplicates = 0
        """Datagrams with a repeated ``seq`` (ignored)."""
        self.late = 0
        """Datagrams behind the newest (ignored)."""
        self.resyncs = 0
        """Re-synchronisations of the sequence."""
        self.refused: Counter[str] = Counter()
        """Datagrams refused, by reason (``foreign``, ``foreign_port``, ``wrong_nonce``,
        ``malformed``, ``hello_busy``)."""

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the source listens on."""
        return self._socket.getsockname()

    # -- reading -----------------------------------------------------------------------------

    def read(self, t: float) -> float | None:
        """Drain the waiting datagrams and return the newest raw value (None: none or stale)."""
        self._drain(t)
        if self._seq is None:
            return None
        if self.stale_after is not None and time.monotonic() - self._received_at > self.stale_after:
            return None
        return self._raw

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is waiting or ``timeout`` [s] passed; return whether one is."""
        readable, _, _ = select.select([self._socket], [], [], max(timeout, 0.0))
        return bool(readable)

    def begin_drive(self) -> None:
        """Take the newest queued value as the start of a drive's sequence (no gap events)."""
        self._drain(0.0, quiet=True)

    def take_events(self) -> list[tuple[float, str, dict[str, Any]]]:
        """Return the events since the last call, as (t, kind, detail), and forget them."""
        events, self._events = self._events, []
        return events

    def _drain(self, t: float, quiet: bool = False) -> None:
        while True:
            try:
                data, source = self._socket.recvfrom(64)
            except BlockingIOError:
                break
            self._accept(data, source, t, quiet)
        now = time.monotonic()
        if self._refused_since and now - self._summary_at >= 1.0:
            counts, self._refused_since = dict(self._refused_since), Counter()
            self._summary_at = now
            self._events.append((t, "knob_datagrams_refused",
                                 {"total": sum(counts.values()), **counts}))

    def _refuse(self, reason: str) -> None:
        self.refused[reason] += 1
        self._refused_since[reason] += 1

    def _accept(self, data: bytes, source: tuple[str, int], t: float, quiet: bool) -> None:
        if source[0] != LOOPBACK:
            self._refuse("foreign")
            return
        if len(data) == HELLO.size and HELLO.unpack(data) == (MAGIC, _HELLO):
            self._hello(source, t)
            return
        sample = decode_sample(data)
        if sample is None:
            self._refuse("malformed")
        elif source != self.peer:
            self._refuse("foreign_port")
        elif sample[0] != self.nonce:
            self._refuse("wrong_nonce")
        else:
            self._sample(sample[1], sample[2], t, quiet)

    def _hello(self, source: tuple[str, int], t: float) -> None:
        silent = time.monotonic() - self._received_at > self.rebind_after_s
        if self.peer not in (None, source) and not silent:
            self._refuse("hello_busy")
            return
        if source != self.peer:
            if self.peer is not None:
                self._events.append((t, "knob_peer", {"port": source[1], "was": self.peer[1]}))
            self.peer, self._seq = source, None  # a new device counts afresh
            self._received_at = time.monotonic()
        self._socket.sendto(WELCOME.pack(MAGIC, _WELCOME, self.nonce), source)

    def _sample(self, seq: int, raw: float, t: float, quiet: bool) -> None:
        if self._seq is not None and not quiet:
            step = (seq - self._seq) % _SEQ_MOD
            if step == 0:
                self.duplicates += 1
                return
            if step >= _SEQ_MOD - MAX_STEP:
                self.late += 1
                return
            if step > MAX_STEP:
                self.resyncs += 1
                self._events.append((t, "knob_seq_resync", {"from": self._seq, "to": seq}))
            elif step > 1:
                self.lost += step - 1
                self._events.append((t, "knob_datagram_gap",
                                     {"first_missing": (self._seq + 1) % _SEQ_MOD,
                                      "count": step - 1}))
        self._seq, self._raw = seq, raw
        self._received_at = time.monotonic()
        self.received += 1

    # -- lifecycle ---------------------------------------------------------------------------

    def close(self) -> None:
        """Close the socket."""
        self._socket.close()

    def __enter__(self) -> UdpKnobSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class UdpKnobDevice:
    """The device end: HELLO, then SAMPLEs carrying the nonce of the WELCOME.

    Parameters
    ----------
    port : int
        The knob port of the session (127.0.0.1).
    raw : callable
        ``raw(seconds since the device started) -> float``: the device value to send.
    """

    def __init__(self, port: int, raw: Callable[[float], float]) -> None:
        self.port, self.raw = port, raw
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind((LOOPBACK, 0))
        self.nonce: int | None = None
        self.seq = 0

    def connect(self, timeout_s: float | None = 5.0, until: Callable[[], bool] = lambda: False,
                ) -> int | None:
        """Send HELLO every 0.1 s until the WELCOME arrives; return the nonce.

        ``timeout_s`` None: keep trying (a device waits for the session) until ``until()``,
        then return None.

        Raises
        ------
        RatingInputError
            No WELCOME within ``timeout_s``.
        """
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        self._socket.settimeout(0.1)
        while time.monotonic() < deadline and not until():
            self._socket.sendto(encode_hello(), (LOOPBACK, self.port))
            try:
                data = self._socket.recv(64)
            except TimeoutError:
                continue
            if len(data) == WELCOME.size:
                magic, kind, nonce = WELCOME.unpack(data)
                if magic == MAGIC and kind == _WELCOME:
                    self.nonce = nonce
                    return nonce
        if timeout_s is None:
            return None
        raise RatingInputError(f"knob device: no WELCOME from {LOOPBACK}:{self.port} within "
                               f"{timeout_s:g} s")

    def send(self, t: float) -> None:
        """Send one SAMPLE with the value at ``t`` [s] (after :meth:`connect`)."""
        self._socket.sendto(encode_sample(self.nonce, self.seq, float(self.raw(t))),
                            (LOOPBACK, self.port))
        self.seq += 1

    def run(self, rate_hz: float = 100.0, until: Callable[[], bool] = lambda: False) -> None:
        """Connect (waiting for the session), then send at ``rate_hz`` until ``until()``."""
        if self.connect(None, until) is None:
            return
        start = time.monotonic()
        k = 0
        while not until():
            self.send(time.monotonic() - start)
            k += 1
            time.sleep(max(0.0, start + k / rate_hz - time.monotonic()))

    def close(self) -> None:
        """Close the socket."""
        self._socket.close()
