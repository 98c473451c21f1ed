"""Locating messages through the chunks' message indexes, and walking chunks they do not fit."""

import io
import struct

import pytest
from mcap.reader import make_reader

from ratings.recording._scan import scan_mcap
from tests.ratings.trial_data import record_trial, trial_messages

MAGIC = b"\x89MCAP0\r\n"
MESSAGE_INDEX = 0x07


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return record_trial(tmp_path_factory.mktemp("index") / "trial.mcap", seed=5).read_bytes()


def _message_indexes(data: bytes):
    """Offsets of the content of every top-level message index record."""
    position, found = len(MAGIC), []
    while position + 9 <= len(data) - len(MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, position)
        if opcode == MESSAGE_INDEX:
            found.append(position + 9)
        position += 9 + length
    return found


def _messages(scan):
    return {
        channel: (m.log_time.tolist(), m.sequence.tolist(), [bytes(d) for d in m.data])
        for channel, m in scan.messages.items()
    }


def test_every_message_is_located_through_the_indexes(recorded):
    scan = scan_mcap(recorded)
    assert scan.damage == []
    assert _message_indexes(recorded)  # the recorder writes them
    assert sum(len(m) for m in scan.messages.values()) == len(trial_messages(3.0, seed=5))


# content of a message index: channel id u16, entries length u32, entries (log time, offset)
@pytest.mark.parametrize(
    ("field", "at", "change"),
    [
        ("offset", 6 + 8, 1),  # first entry's offset one byte off
        ("offset", 6 + 16 + 8, -3),  # second entry's offset into the previous message
        ("log time", 6, 1),  # first entry's log time
        ("channel", 0, 1),  # the index names another channel
        ("offset", 6 + 8, None),  # 2**63 - 20: start + 31 must not wrap around
    ],
)
def test_an_index_that_does_not_fit_its_chunk_is_reported_and_the_chunk_walked(
    recorded, field, at, change
):
    intact = _messages(scan_mcap(recorded))
    data = bytearray(recorded)
    where = _message_indexes(recorded)[2] + at
    size = 2 if field == "channel" else 8
    value = int.from_bytes(data[where : where + size], "little") + change if change else 2**63 - 20
    data[where : where + size] = value.to_bytes(size, "little")
    scan = scan_mcap(bytes(data))
    assert [d.kind for d in scan.damage] == ["bad_index"], field
    assert _messages(scan) == intact  # walked record by record: nothing lost


def test_two_entries_for_one_message_are_a_bad_index(recorded):
    intact = _messages(scan_mcap(recorded))
    data = bytearray(recorded)
    entries = _message_indexes(recorded)[2] + 6
    data[entries + 16 : entries + 32] = data[entries : entries + 16]  # second = first entry
    scan = scan_mcap(bytes(data))
    assert [d.kind for d in scan.damage] == ["bad_index"]
    assert _messages(scan) == intact


@pytest.mark.parametrize("which", ["last", "first"])  # first: walked, then sorted into place
def test_a_message_missing_from_the_index_is_found_by_walking_the_gap(recorded, which):
    intact = _messages(scan_mcap(recorded))
    data = bytearray(recorded)
    index = _message_indexes(recorded)[2]
    (length,) = struct.unpack_from("<I", data, index + 2)
    entries = index + 6
    if which == "first":
        data[entries : entries + length - 16] = data[entries + 16 : entries + length]
    struct.pack_into("<I", data, index + 2, length - 16)  # the index forgets one entry
    scan = scan_mcap(bytes(data))
    assert scan.damage == []
    assert _messages(scan) == intact  # in file order


def test_located_rows_point_at_the_message_data(recorded):
    """Every located message is the official reader's, byte for byte, in file order."""
    scan = scan_mcap(recorded)
    official: dict[int, list] = {}
    for _, channel, message in make_reader(io.BytesIO(recorded)).iter_messages(
            log_time_order=False):
        official.setdefault(channel.id, []).append((message.log_time, message.sequence,
                                                    message.data))
    assert _located(scan) == official and len(official) == 9


def _located(scan):
    return {channel: list(zip(m.log_time.tolist(), m.sequence.tolist(),
                              [bytes(d) for d in m.data], strict=True))
            for channel, m in scan.messages.items()}
