"""docs/bridge-udp.md is the protocol: a client built from its tables talks to cuelab's codec.

The tables are parsed (offset, type, field), a ``struct`` layout is built from them, and
datagrams are encoded by that documented layout and decoded by :mod:`mca_runtime.link.protocol`
and the other way round. A change of the code that the page does not follow (or the reverse)
fails here.
"""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest

from mca_runtime.link.protocol import (
    HEADER,
    MAGIC,
    PROTOCOL_VERSION,
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultCode,
    FaultMessage,
    SimulatorState,
    StatusMessage,
    VehicleStateMessage,
    decode,
    encode,
)
from mca_runtime.motion import SimCommand, VehicleSample
from tests import REPO

DOC = (REPO / "docs" / "bridge-udp.md").read_text(encoding="utf-8")
_CODES = {"u8": "B", "u16": "H", "u32": "I", "i32": "i", "i64": "q", "u64": "Q", "f64": "d"}


def _section(title: str) -> tuple[str, int, list[tuple[int, str, str]]]:
    """The documented format, size and rows (offset, type, field) of one message."""
    match = re.search(rf"^### {re.escape(title)}\b.*?\(`\"(<[^\"]+)\"`(?:[^,]*)?, (\d+) bytes\)\n"
                      r"(.*?)(?=\n### |\n## )", DOC, re.M | re.S)
    assert match, title
    rows = re.findall(r"^\| (\d+) \| ([^|]+?) \| (\w+) \|", match.group(3), re.M)
    return match.group(1), int(match.group(2)), [(int(o), t, f) for o, t, f in rows]


def _layout(rows: list[tuple[int, str, str]]) -> tuple[str, list[tuple[str, str]]]:
    """A struct format built from the documented rows, and (field, code) per field."""
    fmt, fields, at = "<", [], 0
    for offset, kind, field in rows:
        assert offset == at, f"{field}: documented at {offset}, the rows before end at {at}"
        if m := re.fullmatch(r"(\d+) × (\w+)", kind):
            code = f"{m.group(1)}{_CODES[m.group(2)]}"
        elif m := re.fullmatch(r"(\d+) bytes?", kind):
            code = f"{m.group(1)}{'x' if field == 'padding' else 's'}"
        else:
            code = _CODES[kind]
        fmt += code
        if field != "padding":
            fields.append((field, code))
        at = struct.calcsize(fmt)
    return fmt, fields


def _documented(title: str) -> tuple[struct.Struct, list[tuple[str, str]]]:
    documented_format, size, rows = _section(title)
    fmt, fields = _layout(rows)
    layout = struct.Struct(fmt)
    assert layout.size == size == struct.calcsize(documented_format), title
    return layout, fields


def test_the_documented_header_is_the_codecs():
    layout, fields = _documented("Header")
    assert layout.format == HEADER.format and [f for f, _ in fields] == [
        "magic", "version", "type", "payload_length", "seq", "sent_ns", "nonce"]
    assert f"protocol version, **{PROTOCOL_VERSION}**" in DOC


SAMPLE = VehicleSample(1.25, np.array([0.5, -0.25, 9.81]), np.array([0.01, -0.02, 0.3]),
                       np.array([10.0, 20.0, 0.0]), 0.7, 13.5, 120.25, 3)
COMMAND = SimCommand(0.5, np.arange(9) * 0.01, np.arange(9) * -0.02, np.arange(9) * 0.03)
MESSAGES = {
    "COMMAND": (CommandMessage(COMMAND, 41), 1),
    "VEHICLE_STATE": (VehicleStateMessage(SAMPLE, 512.0), 2),
    "STATUS": (StatusMessage(1, True, 7, 123456789, SimulatorState.FOLLOWING,
                             DriveState.DRIVING, False, 99, 100, 2, 0.99,
                             tuple(np.arange(9) * 0.1), 1, 1), 3),
    "FAULT": (FaultMessage(FaultCode.LIMIT, 1, 17, 2.5, "hexapod.legs[3]", "velocity", 2.1,
                           2.0, 1.05, "command 17: leg 3 too fast"), 4),
    "CONTROL": (ControlMessage(ControlAction.START, True, "thesis-urban@3", 100), 5),
}


@pytest.mark.parametrize("title", list(MESSAGES))
def test_a_client_built_from_the_documented_layout_reads_and_writes_the_codecs_datagrams(title):
    layout, fields = _documented(title)
    message, kind = MESSAGES[title]
    datagram = encode(message, 5, 1_000, nonce=0xA1B2C3D4E5F60718)
    magic, version, type_, length, seq, sent_ns, nonce = HEADER.unpack_from(datagram)
    assert (magic, version, type_, length, seq, sent_ns, nonce) == (
        MAGIC, PROTOCOL_VERSION, kind, layout.size, 5, 1_000, 0xA1B2C3D4E5F60718)
    values = layout.unpack_from(datagram, HEADER.size)  # read by the documented layout
    by_field, i = {}, 0
    for field, code in fields:
        count = int(code[:-1]) if code[:-1].isdigit() and code[-1] != "s" else 1
        by_field[field] = values[i] if count == 1 else values[i:i + count]
        i += count
    if title == "COMMAND":
        assert by_field["vehicle_seq"] == 41 and by_field["pos"] == tuple(COMMAND.pos)
        assert by_field["acc"] == tuple(COMMAND.acc) and by_field["t"] == 0.5
    elif title == "VEHICLE_STATE":
        assert by_field["f"] == tuple(SAMPLE.f) and by_field["section"] == 3
        assert by_field["knob_raw"] == 512.0 and by_field["s"] == 120.25
    elif title == "STATUS":
        assert (by_field["ack_seq"], by_field["last_vehicle_seq"], by_field["ack_count"],
                by_field["ack_executed"]) == (7, 99, 1, 1)
        assert by_field["state"] == SimulatorState.FOLLOWING and by_field["pose"][9 - 1] == 0.8
    elif title == "FAULT":
        assert by_field["subject"].rstrip(b"\0") == b"hexapod.legs[3]" and by_field["level"] == 1
        assert math.isclose(by_field["usage"], 1.05) and by_field["ref_seq"] == 17
    else:
        assert by_field["block"] == 100 and by_field["scenario"].rstrip(b"\0") == b"thesis-urban@3"
    # ... and written by it: the codec decodes what the documented client built
    rebuilt = HEADER.pack(MAGIC, PROTOCOL_VERSION, kind, layout.size, 5, 1_000, 7) + (
        layout.pack(*values))
    header, decoded = decode(rebuilt)
    assert header.nonce == 7 and header.seq == 5
    if title == "COMMAND":
        assert decoded.vehicle_seq == 41 and decoded.command.t == COMMAND.t
        for name in ("pos", "vel", "acc"):
            np.testing.assert_array_equal(getattr(decoded.command, name), getattr(COMMAND, name))
    elif title == "VEHICLE_STATE":
        got = decoded.sample
        assert decoded.knob_raw == 512.0 and (got.t, got.heading, got.speed, got.s,
                                              got.section) == (1.25, 0.7, 13.5, 120.25, 3)
        for name in ("f", "omega", "p"):
            np.testing.assert_array_equal(getattr(got, name), getattr(SAMPLE, name))
    else:
        assert decoded == message


def test_the_block_heads_and_record_sizes_are_documented():
    for title, record in (("VEHICLE_BLOCK", "VEHICLE_STATE"), ("COMMAND_BLOCK", "COMMAND")):
        section = re.search(rf"^### {title} .*?\(`\"(<[^\"]+)\"` \+ n × (\d+) bytes\)", DOC, re.M)
        assert section and struct.calcsize(section.group(1)) == 4
        assert int(section.group(2)) == _documented(record)[0].size
