"""`recording check` verifies the summary section: CRCs, indexes, statistics (issue 22, item 5)."""

import io
import re
import struct
import zlib

import pytest
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.writer import Writer

from cuelab.cli import main
from ratings.recording._scan import scan_mcap
from ratings.recording.metadata import Attachment, TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.recorder import Recorder
from tests.ratings.trial_data import CALIBRATION, trial_messages

MAGIC = 8
FOOTER = 9 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, summary CRC


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("summary") / "trial.mcap"
    with Recorder(path, TrialMetadata(participant="S"), knob_calibration=CALIBRATION,
                  attachments=[Attachment("protocol.toml", "application/toml", b"x = 1\n")]) as rec:
        for topic, message in trial_messages(2.5, seed=8):
            rec.write(topic, message)
    return path.read_bytes()


def _summary_record(data: bytes, opcode: int, number: int = 0) -> int:
    """File offset of the ``number``-th summary record of ``opcode``."""
    return [o for o, op, _ in scan_mcap(data).summary.records if op == opcode][number]


def _flipped(data: bytes, at: int) -> bytes:
    out = bytearray(data)
    out[at] ^= 0x01
    return bytes(out)


def _with_summary_crc(data: bytes) -> bytes:
    """The file with its footer's summary CRC recomputed (as a writer of the damage would)."""
    out = bytearray(data)
    footer = len(out) - MAGIC - FOOTER
    (start,) = struct.unpack_from("<Q", out, footer + 9)
    struct.pack_into("<I", out, footer + 9 + 16, zlib.crc32(out[start : footer + 9 + 16]))
    return bytes(out)


def _check(tmp_path, data: bytes, capsys) -> tuple[int, str]:
    path = tmp_path / "damaged.mcap"
    path.write_bytes(data)
    status = main(["recording", "check", str(path)])
    return status, capsys.readouterr().out


def test_a_clean_recording_has_no_summary_problem(recorded, tmp_path, capsys):
    status, out = _check(tmp_path, recorded, capsys)
    assert status == 0 and "problem" not in out


def test_a_flipped_byte_in_the_chunk_index_is_damage(recorded, tmp_path, capsys):
    at = _summary_record(recorded, Opcode.CHUNK_INDEX, 1) + 9 + 16  # chunk_start_offset
    data = _flipped(recorded, at)
    with pytest.raises((McapError, ValueError)):  # the reproduction: the mcap library fails
        list(make_reader(io.BytesIO(data)).iter_messages())
    status, out = _check(tmp_path, data, capsys)
    assert status == 1
    assert "[summary] file: summary section CRC" in out and "does not match its bytes" in out
    assert "[summary] file: chunk index 1 points at byte" in out
    (tmp_path / "intact.mcap").write_bytes(recorded)
    intact = read_recording(tmp_path / "intact.mcap")
    recording = read_recording(tmp_path / "damaged.mcap")  # the data itself is all there
    for name, frame in intact.topics.items():
        assert recording[name].equals(frame), name


def test_a_flipped_byte_in_the_statistics_record_is_damage(recorded, tmp_path, capsys):
    at = _summary_record(recorded, Opcode.STATISTICS) + 9 + 2  # message_count, third byte
    data = _flipped(recorded, at)
    counted = make_reader(io.BytesIO(data)).get_summary().statistics.message_count
    real = len(trial_messages(2.5, seed=8))
    assert counted == real + 2**16  # the reproduction: the mcap library reports that many
    status, out = _check(tmp_path, data, capsys)
    assert status == 1 and "[summary] file: summary section CRC" in out
    assert f"statistics record differs from the file: message_count {counted} (file: {real})" \
        in out


# content offsets from the MCAP specification; each record's CRC is recomputed, so that only
# the check of the record itself can find the flipped byte
@pytest.mark.parametrize(
    ("opcode", "at", "message"),
    [
        (Opcode.CHUNK_INDEX, 8, r"chunk index 0 \(chunk at byte \d+\) differs from the chunk: "
                                r"message_end_time \d+ \(file: \d+\)"),
        (Opcode.CHUNK_INDEX, 32 + 4 + 2, r"chunk index 0 .* message_index_offsets"),
        (Opcode.STATISTICS, 8, r"statistics record differs from the file: schema_count 8 "
                               r"\(file: 9\)"),
        (Opcode.STATISTICS, 34, r"message_end_time \d+ \(file: \d+\)"),
        (Opcode.STATISTICS, 48, r"statistics count \d+ messages on channel 1, the file has \d+"),
        (Opcode.ATTACHMENT_INDEX, 0, r"attachment index 'protocol.toml' points at byte \d+, "
                                     r"where no attachment record starts"),
        (Opcode.METADATA_INDEX, 8, r"metadata index of byte \d+ differs from the record: length"),
        (Opcode.SUMMARY_OFFSET, 1, r"summary offset of the \w+ records .* does not span"),
        (Opcode.CHANNEL, 8, r"summary channel record 1 differs from the data section's"),
        (Opcode.SCHEMA, 6 + 7, r"summary schema record 1 differs from the data section's"),
    ],
)
def test_every_summary_record_is_held_against_the_file(recorded, tmp_path, opcode, at,
                                                       message):
    data = _with_summary_crc(_flipped(recorded, _summary_record(recorded, opcode) + 9 + at))
    problems = _summary_problems(tmp_path, data)
    assert problems and not any("CRC" in p for p in problems), problems
    assert any(re.search(message, p) for p in problems), problems


def _summary_problems(tmp_path, data: bytes) -> list[str]:
    path = tmp_path / "file.mcap"
    path.write_bytes(data)
    return [p.message for p in read_recording(path, warn=False).problems if p.kind == "summary"]


def test_the_data_section_crc_is_checked_where_the_writer_wrote_one(tmp_path):
    stream = io.BytesIO()
    writer = Writer(stream, enable_data_crcs=True)
    writer.start(library="other")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channel = writer.register_channel("/other", "json", schema)
    for k in range(50):
        writer.add_message(channel, k, b"{}", k, k)
    writer.finish()
    data = stream.getvalue()
    assert _summary_problems(tmp_path, data) == []
    data_end = next(o for o, op, _ in _records(data) if op == Opcode.DATA_END)
    problems = _summary_problems(tmp_path, _flipped(data, data_end + 9))
    assert len(problems) == 1 and problems[0].startswith("data section CRC 0x")


def _records(data: bytes):
    position = MAGIC
    while position < len(data) - MAGIC:
        opcode, length = struct.unpack_from("<BQ", data, position)
        yield position, opcode, length
        position += 9 + length
