"""A UDP socket on 127.0.0.1 that stamps every datagram with its host receive time.

Each end of the simulator link (:mod:`mca_runtime.link.bridge`, :mod:`mca_runtime.emulator.server`)
is a :class:`LoopbackEndpoint` owning a :class:`LoopbackSocket`. The socket binds and sends only on
the loopback address (:func:`~mca_runtime.link.protocol.check_loopback`) and records for each
datagram the host receive time on the monotonic clock and on the wall clock. On Linux the
kernel stamps the arrival (``SO_TIMESTAMPNS``, wall clock), so the times do not depend on when
the program gets round to reading the socket; the monotonic time is derived from it with the
current offset between the two clocks. Elsewhere the time of reading is used.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass
from typing import Self

from mca_runtime.exceptions import BridgeError, ProtocolError
from mca_runtime.link.protocol import (
    LOOPBACK,
    MAX_DATAGRAM,
    Header,
    Message,
    check_loopback,
    decode,
)

__all__ = ["Datagram", "LoopbackEndpoint", "LoopbackSocket"]

# Linux's SO_TIMESTAMPNS (asm-generic/socket.h); the socket module does not export it.
_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
_TIMESPEC = struct.Struct("@qq")  # struct timespec on 64-bit Linux: tv_sec, tv_nsec


@dataclass(frozen=True)
class Datagram:
    """One received datagram.

    Attributes
    ----------
    data : bytes
        The payload as received (at most ``MAX_DATAGRAM + 1`` bytes: longer ones are cut,
        which :meth:`decode` reports as a length error).
    source : tuple of (str, int)
        Sender address.
    received_ns : int
        Host receive time, monotonic clock (``time.monotonic_ns()``) [ns].
    received_wall_ns : int
        Host receive time, wall clock (ns since the Unix epoch) [ns].
    """

    data: bytes
    source: tuple[str, int]
    received_ns: int
    received_wall_ns: int

    def decode(self) -> tuple[Header, Message]:
        """Decode the datagram; a sender other than 127.0.0.1 is a ``foreign`` error.

        Raises
        ------
        ProtocolError
        """
        if self.source[0] != LOOPBACK:
            raise ProtocolError("foreign", f"datagram from {self.source[0]}, not {LOOPBACK}")
        return decode(self.data)


class LoopbackSocket:
    """A UDP socket bound to ``127.0.0.1:port`` (lifecycle: open on construction, close).

    Parameters
    ----------
    port : int
        Local port; 0 picks a free (ephemeral) one.
    receive_buffer_bytes : int
        Kernel receive buffer requested (``SO_RCVBUF``) [bytes]; large enough to hold
        several seconds of 100 Hz traffic when the owner reads late.
    """

    def __init__(self, port: int = 0, receive_buffer_bytes: int = 1 << 20) -> None:
        check_loopback(LOOPBACK, port, "local address", allow_ephemeral=True)
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
            self._socket.bind((LOOPBACK, port))
        except OSError as error:
            self._socket.close()
            raise BridgeError(f"cannot bind UDP {LOOPBACK}:{port}: {error.strerror}") from None
        self._socket.setblocking(False)
        if _SO_TIMESTAMPNS is not None:  # kernel receive times; else the time of reading
            with contextlib.suppress(OSError):
                self._socket.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self._ancillary_size = socket.CMSG_SPACE(_TIMESPEC.size)
        self._buffer = bytearray(MAX_DATAGRAM + 1)  # reused: one allocation, not one per read
        self._view = memoryview(self._buffer)

    @property
    def port(self) -> int:
        """The bound local port."""
        return int(self._socket.getsockname()[1])

    def send(self, data: bytes, port: int) -> None:
        """Send one datagram to ``127.0.0.1:port``.

        Raises
        ------
        BridgeError
            The operating system refused to send (names the port and the reason).
        """
        try:
            self._socket.sendto(data, (LOOPBACK, port))
        except OSError as error:
            raise BridgeError(f"sending to UDP {LOOPBACK}:{port} failed: {error}") from None

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is waiting or ``timeout`` [s] passed; return whether one is."""
        readable, _, _ = select.select([self._socket], [], [], max(timeout, 0.0))
        return bool(readable)

    def receive(self) -> Datagram | None:
        """Read one waiting datagram without blocking; ``None`` if there is none."""
        try:
            size, ancillary, _, source = self._socket.recvmsg_into(
                [self._buffer], self._ancillary_size
            )
        except BlockingIOError:
            return None
        data = bytes(self._view[:size])
        mono_ns, wall_ns = time.monotonic_ns(), time.time_ns()
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                seconds, nanoseconds = _TIMESPEC.unpack(value[: _TIMESPEC.size])
                kernel_wall_ns = seconds * 1_000_000_000 + nanoseconds
                mono_ns -= wall_ns - kernel_wall_ns
                wall_ns = kernel_wall_ns
        return Datagram(data, source, mono_ns, wall_ns)

    def receive_all(self) -> list[Datagram]:
        """Read every waiting datagram without blocking, in arrival order."""
        datagrams = []
        while (datagram := self.receive()) is not None:
            datagrams.append(datagram)
        return datagrams

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._socket.close()

    def __enter__(self) -> LoopbackSocket:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class LoopbackEndpoint:
    """One end of the link owning a :class:`LoopbackSocket` (lifecycle: open, close).

    Parameters
    ----------
    name : str
        What the endpoint is, for error messages ("bridge", "emulator").
    port : int
        Local port to bind; 0 picks a free one.
    receive_buffer_bytes : int
        Kernel receive buffer [bytes].
    """

    def __init__(self, name: str, port: int, receive_buffer_bytes: int) -> None:
        self._endpoint_name = name
        self._bind_port = port
        self._receive_buffer_bytes = receive_buffer_bytes
        self._socket: LoopbackSocket | None = None

    def open(self) -> Self:
        """Bind the UDP socket (idempotent)."""
        if self._socket is None:
            self._socket = LoopbackSocket(self._bind_port, self._receive_buffer_bytes)
        return self

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _open_socket(self) -> LoopbackSocket:
        if self._socket is None:
            raise BridgeError(f"the {self._endpoint_name} is not open: use it as a context "
                              "manager or call open()")
        return self._socket
