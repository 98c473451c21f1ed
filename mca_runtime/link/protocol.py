"""The cuelab ↔ simulator UDP protocol: datagram layouts, codec, loopback addresses.

Every datagram is one message: a 28-byte header followed by a fixed-size payload, all fields
**little endian**, with no implicit padding (:mod:`struct` format ``"<…"``; ``x`` are
explicit zero pad bytes). The full description, with the sequence of a session, is
``docs/bridge-udp.md``.

Header (:data:`HEADER`, ``"<4sBBHIqQ"``, 28 bytes)::

    magic          4s   b"CUEL"
    version        u8   PROTOCOL_VERSION (3)
    type           u8   MessageType
    payload_length u16  bytes after the header (fixed per type)
    seq            u32  sequence number of the sender's stream of this type (a block: of
                        its first sample)
    sent_ns        i64  sender's CLOCK_MONOTONIC at sending [ns] (time.monotonic_ns())
    nonce          u64  the drive's random nonce: chosen by cuelab for each CONTROL START,
                        echoed by the simulator in every datagram of that drive and carried
                        by every later datagram of cuelab's; a datagram with another nonce is
                        not part of the drive (counted, never obeyed)

Payloads (SI units, radians; ``NO_SEQ`` = 0xFFFFFFFF means "none")::

    COMMAND        1  cuelab → simulator, 100 Hz     "<dI27d"          228 bytes
        t [s], vehicle_seq (the VEHICLE_STATE it answers), pos[9], vel[9], acc[9]
        (order DOF_NAMES; m, rad; m/s, rad/s; m/s², rad/s²)
    VEHICLE_STATE  2  driving simulation → cuelab    "<d3d3d3ddddid"   116 bytes
        t [s], f[3] [m/s²], omega[3] [rad/s], p[3] [m], heading [rad], speed [m/s],
        s [m], section (i32), knob_raw (forwarded knob device value; NaN = none)
    STATUS         3  simulator → cuelab             "<BBBBBxHIIqIId9dH2x" 116 bytes
        ack_type (type acknowledged, 0 = unsolicited), accepted (1: the acknowledged
        command(s) were executed / control carried out; 0: refused, ignored - a FAULT with
        the reason precedes a refusal), state (SimulatorState), drive (DriveState),
        lockstep (0/1), 1 byte padding, ack_count (commands acknowledged: 1 for a COMMAND,
        n for a COMMAND_BLOCK, 0 otherwise), ack_seq, last_vehicle_seq (last sample sent),
        ack_sent_ns (the acknowledged message's sent_ns, echoed), commands_received,
        faults, t [s] (of the pose), pose[9] (actual simulator pose, DOF_NAMES order),
        ack_executed (how many of the acknowledged commands were executed: the first ones),
        2 bytes padding
    FAULT          4  simulator → cuelab             "<BBBxIdddd32s128s" 200 bytes
        code (FaultCode), ref_type, level (0 position, 1 velocity, 2 acceleration,
        255 none), ref_seq (message that caused it), t [s], value, limit, usage [SI, 1],
        subject (UTF-8, NUL-padded: a DoF name or actuator label), text (UTF-8, NUL-padded)
    CONTROL        5  cuelab → simulator             "<BBH64s"          68 bytes
        action (ControlAction), lockstep (0/1), block (START in lockstep: samples per
        vehicle datagram, 1 = VEHICLE_STATE, 2-256 = VEHICLE_BLOCK; else 1),
        scenario (UTF-8 manoeuvre name or "")
    VEHICLE_BLOCK  6  driving simulation → cuelab    "<H2x" + n × 116   4 + n × 116 bytes
        n (1-256), 2 bytes padding, then n VEHICLE_STATE payloads: samples seq … seq+n−1
    COMMAND_BLOCK  7  cuelab → simulator             "<H2x" + n × 228   4 + n × 228 bytes
        n (1-256), 2 bytes padding, then n COMMAND payloads answering consecutive samples

Sequence numbers count from 0 per stream (sender, receiver, message type). VEHICLE_STATE
and COMMAND restart at 0 with every START (the vehicle seq is then the sample index of the
drive); STATUS, FAULT and CONTROL count over the sender's lifetime
(:mod:`mca_runtime.link.statistics` classifies the arrivals). A block is numbered in the
stream of its samples: VEHICLE_BLOCK in the vehicle-state stream, COMMAND_BLOCK in the
command stream, its header seq being that of its first sample, so loss and duplicates are
still counted per sample.

Only the loopback address 127.0.0.1 is ever used (:func:`check_loopback`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from mca_runtime.exceptions import BridgeConfigError, ProtocolError
from mca_runtime.motion import N_DOF, SimCommand, VehicleMotion, VehicleSample

__all__ = [
    "COMMAND_RECORD",
    "DEFAULT_PORT",
    "HEADER",
    "LEVEL_NAMES",
    "LOOPBACK",
    "MAGIC",
    "MAX_BLOCK",
    "MAX_DATAGRAM",
    "NO_SEQ",
    "PROTOCOL_VERSION",
    "VEHICLE_RECORD",
    "CommandBlockMessage",
    "CommandMessage",
    "ControlAction",
    "ControlMessage",
    "DriveState",
    "FaultCode",
    "FaultMessage",
    "Header",
    "Message",
    "MessageType",
    "SimulatorState",
    "StatusMessage",
    "VehicleBlockMessage",
    "VehicleStateMessage",
    "check_loopback",
    "command_records",
    "decode",
    "encode",
    "vehicle_records",
]

MAGIC = b"CUEL"
PROTOCOL_VERSION = 3
HEADER = struct.Struct("<4sBBHIqQ")
"""magic, version, type, payload_length, seq, sent_ns, nonce (28 bytes, little endian)."""
NO_SEQ = 0xFFFF_FFFF
"""Sequence-number value meaning "none" in payload fields (never used as a header seq)."""
LOOPBACK = "127.0.0.1"
"""The only address the bridge and the emulator use."""
DEFAULT_PORT = 47300
"""UDP port of the simulator (``cuelab sim emulate``) unless configured otherwise."""
MAX_BLOCK = 256
"""Most samples in one VEHICLE_BLOCK or COMMAND_BLOCK (a block datagram stays < 64 KiB)."""
LEVEL_NAMES = ("position", "velocity", "acceleration")
"""FAULT ``level`` codes 0, 1, 2 (the levels of :mod:`mca_runtime.simulator.workspace`)."""
_NO_LEVEL = 255
_SUBJECT_BYTES = 32
_TEXT_BYTES = 128
_SCENARIO_BYTES = 64


class MessageType(IntEnum):
    """The ``type`` byte of the header."""

    COMMAND = 1
    VEHICLE_STATE = 2
    STATUS = 3
    FAULT = 4
    CONTROL = 5
    VEHICLE_BLOCK = 6
    COMMAND_BLOCK = 7


class SimulatorState(IntEnum):
    """Motion-system state reported in STATUS."""

    IDLE = 0
    """Not started (or stopped): commands are acknowledged but not followed."""
    FOLLOWING = 1
    """Commands within the limits are followed."""
    HOLD = 2
    """Safe state after a limit fault: pose held, commands ignored until RESET or START."""
    ESTOP = 3
    """Emergency stop: pose held, commands ignored until RESET."""


class DriveState(IntEnum):
    """Driving-simulation state reported in STATUS."""

    IDLE = 0
    DRIVING = 1
    FINISHED = 2
    """The last vehicle state of the drive has been sent (``last_vehicle_seq``)."""


class FaultCode(IntEnum):
    """The ``code`` byte of a FAULT."""

    LIMIT = 1
    """A command exceeds a DoF or actuator limit (subject, level, value, limit, usage)."""
    ESTOP = 2
    COMMAND_TIMEOUT = 3
    """No command for too long while driving."""
    BAD_DATAGRAM = 4
    """The simulator received a datagram it could not decode (text says why)."""
    MODE_MISMATCH = 5
    """START asked for real-time when the simulator runs lockstep, or vice versa."""
    SCENARIO = 6
    """START named a scenario the driving simulation cannot load (text says why)."""
    BUSY = 7
    """A CONTROL from a port that did not start the running drive (refused, text says who)."""


class ControlAction(IntEnum):
    """The ``action`` byte of a CONTROL."""

    START = 1
    """(Re)start the drive from sample 0 in the given mode with the given scenario."""
    STOP = 2
    RESET = 3
    """Clear a HOLD or ESTOP fault state."""


@dataclass(frozen=True)
class Header:
    """Header fields that vary (magic and version are implicit)."""

    type: MessageType
    seq: int
    sent_ns: int
    nonce: int = 0
    """The drive's nonce (64-bit unsigned) the datagram carries."""


@dataclass(frozen=True)
class CommandMessage:
    """COMMAND: a simulator command and the vehicle sample it was computed from."""

    command: SimCommand
    vehicle_seq: int = NO_SEQ


@dataclass(frozen=True)
class VehicleStateMessage:
    """VEHICLE_STATE: one vehicle sample and an optional forwarded knob value (NaN = none)."""

    sample: VehicleSample
    knob_raw: float = math.nan


@dataclass(frozen=True)
class StatusMessage:
    """STATUS: the simulator's state; sent in answer to every COMMAND and CONTROL."""

    ack_type: int
    accepted: bool
    ack_seq: int
    ack_sent_ns: int
    state: SimulatorState
    drive: DriveState
    lockstep: bool
    last_vehicle_seq: int
    commands_received: int
    faults: int
    t: float
    pose: tuple[float, ...]
    ack_count: int = 0
    """Commands acknowledged: 1 for a COMMAND, n for a COMMAND_BLOCK, 0 otherwise."""
    ack_executed: int = 0
    """How many of the acknowledged commands were executed (the first ones)."""


@dataclass(frozen=True)
class FaultMessage:
    """FAULT: what went wrong, and for a limit fault which DoF or actuator, at which level."""

    code: FaultCode
    ref_type: int
    ref_seq: int
    t: float
    subject: str = ""
    level: str = ""
    value: float = math.nan
    limit: float = math.nan
    usage: float = math.nan
    text: str = ""


@dataclass(frozen=True)
class ControlMessage:
    """CONTROL: start/stop the drive, reset a fault; START carries mode and scenario."""

    action: ControlAction
    lockstep: bool = False
    scenario: str = ""
    block: int = 1
    """START in lockstep: samples per vehicle datagram (1: VEHICLE_STATE, 2-256:
    VEHICLE_BLOCK, answered by COMMAND_BLOCK); 1 otherwise."""


VEHICLE_RECORD = np.dtype(
    [("t", "<f8"), ("f", "<f8", (3,)), ("omega", "<f8", (3,)), ("p", "<f8", (3,)),
     ("heading", "<f8"), ("speed", "<f8"), ("s", "<f8"), ("section", "<i4"),
     ("knob_raw", "<f8")]
)
"""One vehicle state in a VEHICLE_BLOCK: the VEHICLE_STATE payload as a numpy record."""
COMMAND_RECORD = np.dtype(
    [("t", "<f8"), ("vehicle_seq", "<u4"), ("pos", "<f8", (N_DOF,)), ("vel", "<f8", (N_DOF,)),
     ("acc", "<f8", (N_DOF,))]
)
"""One command in a COMMAND_BLOCK: the COMMAND payload as a numpy record."""


@dataclass(frozen=True, eq=False)
class VehicleBlockMessage:
    """VEHICLE_BLOCK: consecutive vehicle states (lockstep), header seq = the first one's.

    Attributes
    ----------
    records : numpy.ndarray
        Shape (n,), dtype :data:`VEHICLE_RECORD` (fields ``t``, ``f`` (n, 3), ``omega``,
        ``p``, ``heading``, ``speed``, ``s``, ``section``, ``knob_raw``), 1 ≤ n ≤ MAX_BLOCK.
    """

    records: np.ndarray


@dataclass(frozen=True, eq=False)
class CommandBlockMessage:
    """COMMAND_BLOCK: the commands answering consecutive vehicle states (lockstep).

    Attributes
    ----------
    records : numpy.ndarray
        Shape (n,), dtype :data:`COMMAND_RECORD`; ``vehicle_seq`` rises by 1 per command.
    """

    records: np.ndarray


def vehicle_records(motion: VehicleMotion, start: int, stop: int,
                    knob_raw: ArrayLike | float = math.nan) -> np.ndarray:
    """Return samples ``start:stop`` of a drive as :data:`VEHICLE_RECORD` records."""
    records = np.empty(stop - start, VEHICLE_RECORD)
    for name in ("t", "f", "omega", "p", "heading", "speed", "s", "section"):
        records[name] = getattr(motion, name)[start:stop]
    records["knob_raw"] = knob_raw
    return records


def command_records(t: ArrayLike, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike,
                    vehicle_seq: int) -> np.ndarray:
    """Return n commands as :data:`COMMAND_RECORD` records (a COMMAND_BLOCK).

    ``t`` is (n,) [s], ``pos``/``vel``/``acc`` (n, 9); command i answers vehicle state
    ``vehicle_seq + i``.
    """
    t = np.asarray(t, dtype=float)
    records = np.empty(t.shape[0], COMMAND_RECORD)
    records["t"] = t
    records["vehicle_seq"] = np.arange(vehicle_seq, vehicle_seq + t.shape[0])
    records["pos"], records["vel"], records["acc"] = pos, vel, acc
    return records


Message = (CommandMessage | VehicleStateMessage | StatusMessage | FaultMessage | ControlMessage
           | VehicleBlockMessage | CommandBlockMessage)

_PAYLOADS = {
    MessageType.COMMAND: struct.Struct(f"<dI{3 * N_DOF}d"),
    MessageType.VEHICLE_STATE: struct.Struct("<d3d3d3ddddid"),
    MessageType.STATUS: struct.Struct(f"<BBBBBxHIIqIId{N_DOF}dH2x"),
    MessageType.FAULT: struct.Struct(f"<BBBxIdddd{_SUBJECT_BYTES}s{_TEXT_BYTES}s"),
    MessageType.CONTROL: struct.Struct(f"<BBH{_SCENARIO_BYTES}s"),
}
_BLOCK_HEAD = struct.Struct("<H2x")  # number of records, 2 bytes padding
_BLOCKS = {MessageType.VEHICLE_BLOCK: VEHICLE_RECORD, MessageType.COMMAND_BLOCK: COMMAND_RECORD}
MAX_DATAGRAM = HEADER.size + _BLOCK_HEAD.size + MAX_BLOCK * COMMAND_RECORD.itemsize
"""Largest valid datagram [bytes]; receivers read one byte more to detect oversize ones."""


def _fixed_text(name: str, text: str, size: int, truncate: bool = False) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) <= size:
        return raw
    if not truncate:
        raise ProtocolError(
            "field", f"{name}: at most {size} bytes of UTF-8 allowed, got {len(raw)} ({text!r})"
        )
    ellipsis = "…".encode()
    return raw[: size - len(ellipsis)].decode("utf-8", "ignore").encode() + ellipsis


def _text(name: str, raw: bytes) -> str:
    try:
        return raw.rstrip(b"\0").decode("utf-8")
    except UnicodeDecodeError as error:
        raise ProtocolError("field", f"{name}: not UTF-8 ({error})") from None


def _enum(kind: type[IntEnum], name: str, value: int) -> IntEnum:
    try:
        return kind(value)
    except ValueError:
        known = ", ".join(f"{m.value} {m.name}" for m in kind)
        raise ProtocolError("field", f"{name}: expected one of {known}, got {value}") from None


def _pack(message: Message) -> tuple[MessageType, bytes]:
    if isinstance(message, CommandMessage):
        c = message.command
        values = (*c.pos.tolist(), *c.vel.tolist(), *c.acc.tolist())
        return MessageType.COMMAND, _PAYLOADS[MessageType.COMMAND].pack(
            c.t, message.vehicle_seq, *values
        )
    if isinstance(message, VehicleStateMessage):
        v = message.sample
        return MessageType.VEHICLE_STATE, _PAYLOADS[MessageType.VEHICLE_STATE].pack(
            v.t, *v.f.tolist(), *v.omega.tolist(), *v.p.tolist(),
            v.heading, v.speed, v.s, v.section, message.knob_raw,
        )  # fmt: skip
    if isinstance(message, StatusMessage):
        m = message
        return MessageType.STATUS, _PAYLOADS[MessageType.STATUS].pack(
            m.ack_type, m.accepted, m.state, m.drive, m.lockstep, m.ack_count, m.ack_seq,
            m.last_vehicle_seq, m.ack_sent_ns, m.commands_received, m.faults, m.t, *m.pose,
            m.ack_executed,
        )  # fmt: skip
    if isinstance(message, FaultMessage):
        m = message
        level = LEVEL_NAMES.index(m.level) if m.level else _NO_LEVEL
        return MessageType.FAULT, _PAYLOADS[MessageType.FAULT].pack(
            m.code, m.ref_type, level, m.ref_seq, m.t, m.value, m.limit, m.usage,
            _fixed_text("subject", m.subject, _SUBJECT_BYTES),
            _fixed_text("text", m.text, _TEXT_BYTES, truncate=True),
        )  # fmt: skip
    if isinstance(message, ControlMessage):
        _check_block_size("CONTROL block", message.block)
        return MessageType.CONTROL, _PAYLOADS[MessageType.CONTROL].pack(
            message.action,
            message.lockstep,
            message.block,
            _fixed_text("scenario", message.scenario, _SCENARIO_BYTES),
        )
    if isinstance(message, VehicleBlockMessage | CommandBlockMessage):
        kind = (MessageType.VEHICLE_BLOCK if isinstance(message, VehicleBlockMessage)
                else MessageType.COMMAND_BLOCK)
        records = message.records
        if records.dtype != _BLOCKS[kind]:
            raise ProtocolError("field", f"{kind.name}: expected records of dtype "
                                f"{_BLOCKS[kind]}, got {records.dtype}")
        _check_block_size(f"{kind.name} length", records.shape[0])
        return kind, _BLOCK_HEAD.pack(records.shape[0]) + records.tobytes()
    raise TypeError(f"message: expected one of {Message}, got {type(message).__name__}")


def encode(message: Message, seq: int, sent_ns: int, *, nonce: int) -> bytes:
    """Encode one message as a datagram.

    Parameters
    ----------
    message : CommandMessage, VehicleStateMessage, StatusMessage, FaultMessage or ControlMessage
    seq : int
        Sequence number in the sender's stream of this type, 0 ≤ seq < :data:`NO_SEQ`.
    sent_ns : int
        Sender's monotonic clock now [ns].
    nonce : int
        The drive's nonce, 0 ≤ nonce < 2**64 (the header field).

    Raises
    ------
    ProtocolError
        A field does not fit its layout (names the field).
    """
    if not 0 <= seq < NO_SEQ:
        raise ProtocolError("field", f"seq: expected 0 <= seq < {NO_SEQ}, got {seq}")
    if isinstance(message, VehicleBlockMessage | CommandBlockMessage):
        last = seq + message.records.shape[0] - 1
        if last >= NO_SEQ:
            raise ProtocolError("field", f"seq: the block's last sample {last} must be < {NO_SEQ}")
    try:
        kind, payload = _pack(message)
        header = HEADER.pack(MAGIC, PROTOCOL_VERSION, kind, len(payload), seq, sent_ns, nonce)
    except struct.error as error:
        raise ProtocolError("field", f"{type(message).__name__}: {error}") from None
    return header + payload


def _check_block_size(name: str, n: int) -> None:
    if not 1 <= n <= MAX_BLOCK:
        raise ProtocolError("field", f"{name}: expected 1-{MAX_BLOCK} samples, got {n}")


def _unpack_block(kind: MessageType, datagram: bytes) -> Message:
    records = np.frombuffer(datagram, _BLOCKS[kind], offset=HEADER.size + _BLOCK_HEAD.size)
    if kind is MessageType.VEHICLE_BLOCK:
        return VehicleBlockMessage(records)
    answered = records["vehicle_seq"].astype(np.int64)
    if np.any(np.diff(answered) != 1):
        raise ProtocolError("field", "COMMAND_BLOCK vehicle_seq: expected consecutive sample "
                            f"numbers, got {answered[:8].tolist()}…")
    return CommandBlockMessage(records)


def _unpack(kind: MessageType, payload: bytes) -> Message:
    values = _PAYLOADS[kind].unpack(payload)
    if kind is MessageType.COMMAND:
        t, vehicle_seq, *dofs = values
        pos, vel, acc = (dofs[i * N_DOF : (i + 1) * N_DOF] for i in range(3))
        command = SimCommand(t, np.array(pos), np.array(vel), np.array(acc))
        return CommandMessage(command, vehicle_seq)
    if kind is MessageType.VEHICLE_STATE:
        t, f0, f1, f2, w0, w1, w2, p0, p1, p2, heading, speed, s, section, knob = values
        sample = VehicleSample(
            t, np.array((f0, f1, f2)), np.array((w0, w1, w2)), np.array((p0, p1, p2)),
            heading, speed, s, section,
        )  # fmt: skip
        return VehicleStateMessage(sample, knob)
    if kind is MessageType.STATUS:
        ack_type, accepted, state, drive, lockstep, count, ack_seq, last_vehicle, ack_ns = (
            values[:9])
        return StatusMessage(
            ack_type=ack_type,
            accepted=bool(accepted),
            ack_seq=ack_seq,
            ack_sent_ns=ack_ns,
            state=_enum(SimulatorState, "STATUS state", state),
            drive=_enum(DriveState, "STATUS drive", drive),
            lockstep=bool(lockstep),
            last_vehicle_seq=last_vehicle,
            commands_received=values[9],
            faults=values[10],
            t=values[11],
            pose=tuple(values[12:-1]),
            ack_count=count,
            ack_executed=values[-1],
        )
    if kind is MessageType.FAULT:
        code, ref_type, level, ref_seq, t, value, limit, usage, subject, text = values
        if level != _NO_LEVEL and level >= len(LEVEL_NAMES):
            raise ProtocolError("field", f"FAULT level: expected 0, 1, 2 or 255, got {level}")
        return FaultMessage(
            code=_enum(FaultCode, "FAULT code", code),
            ref_type=ref_type,
            ref_seq=ref_seq,
            t=t,
            subject=_text("FAULT subject", subject),
            level="" if level == _NO_LEVEL else LEVEL_NAMES[level],
            value=value,
            limit=limit,
            usage=usage,
            text=_text("FAULT text", text),
        )
    action, lockstep, block, scenario = values
    _check_block_size("CONTROL block", block)
    return ControlMessage(
        _enum(ControlAction, "CONTROL action", action),
        bool(lockstep),
        _text("CONTROL scenario", scenario),
        block,
    )


def decode(datagram: bytes) -> tuple[Header, Message]:
    """Decode and validate one datagram.

    Raises
    ------
    ProtocolError
        With ``reason`` one of ``short``, ``magic``, ``version``, ``type``, ``length``,
        ``field`` and a message saying what was expected and what was found.
    """
    if len(datagram) < HEADER.size:
        raise ProtocolError(
            "short",
            f"datagram of {len(datagram)} bytes is shorter than the {HEADER.size}-byte header",
        )
    magic, version, kind, length, seq, sent_ns, nonce = HEADER.unpack_from(datagram)
    if magic != MAGIC:
        raise ProtocolError("magic", f"header magic: expected {MAGIC!r}, got {magic!r}")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            "version", f"header version: expected {PROTOCOL_VERSION}, got {version}"
        )
    if kind not in _PAYLOADS and kind not in _BLOCKS:
        raise ProtocolError("type", f"header type: expected 1-7, got {kind}")
    kind = MessageType(kind)
    carried = len(datagram) - HEADER.size
    if kind in _BLOCKS:
        n = _BLOCK_HEAD.unpack_from(datagram, HEADER.size)[0] if carried >= 4 else 0
        expected = _BLOCK_HEAD.size + n * _BLOCKS[kind].itemsize
        if not 1 <= n <= MAX_BLOCK or length != expected or carried != length:
            raise ProtocolError(
                "length",
                f"{kind.name}: expected 4 + n × {_BLOCKS[kind].itemsize} bytes for n = 1-"
                f"{MAX_BLOCK} samples (n = {n}), header says {length} and the datagram "
                f"carries {carried}",
            )
        if seq + n - 1 >= NO_SEQ:
            raise ProtocolError("field", f"{kind.name}: samples {seq}-{seq + n - 1} pass "
                                f"{NO_SEQ - 1}")
        return Header(kind, seq, sent_ns, nonce), _unpack_block(kind, datagram)
    expected = _PAYLOADS[kind].size
    if length != expected or carried != length:
        raise ProtocolError(
            "length",
            f"{kind.name}: expected a {expected}-byte payload, header says {length} and "
            f"the datagram carries {carried}",
        )
    return Header(kind, seq, sent_ns, nonce), _unpack(kind, datagram[HEADER.size :])


def check_loopback(host: str, port: int, what: str, allow_ephemeral: bool = False) -> None:
    """Refuse any address but ``127.0.0.1`` (and ports outside 1-65535, or 0 for binding).

    Raises
    ------
    BridgeConfigError
        Names ``what`` (e.g. ``"simulator address"``) and the value found.
    """
    if host != LOOPBACK:
        raise BridgeConfigError(
            f"{what}: only {LOOPBACK} (loopback) is allowed, got {host!r}; "
            "the simulator link never leaves this machine"
        )
    low = 0 if allow_ephemeral else 1
    if not isinstance(port, int) or isinstance(port, bool) or not low <= port <= 65535:
        raise BridgeConfigError(f"{what}: expected a port {low}-65535, got {port!r}")
