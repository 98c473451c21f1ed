"""The recorder's MCAP writer against the official one (mcap.writer) and reader (mcap.reader)."""

import io

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ratings.recording._scan import scan_mcap
from ratings.recording._writer import McapWriter

RNG = np.random.default_rng(5)


def _calls():
    """A file's worth of writer calls: schemas, channels, metadata, attachment, messages."""
    calls = [("start", ("", "cuelab test")),
             ("register_schema", ("a.A", "jsonschema", b'{"type":"object"}')),
             ("register_schema", ("b.B", "jsonschema", b'{"type":"object","x":1}')),
             ("register_channel", ("/a", "json", 1, {"rate_hz": "100"})),
             ("register_channel", ("/b", "json", 2, {})),
             ("register_channel", ("/c", "json", 2, {"k": "v"})),
             ("add_metadata", ("trial", {"participant": "P01", "synthetic": "true"})),
             ("add_attachment", (5, 0, "protocol.toml", "application/toml", b"[study]\n"))]
    t_ns = 0
    for second in range(3):
        for k in range(100):
            t_ns = second * 10**9 + k * 10**7
            for channel in (1, 2):
                data = b'{"t":%d,"v":%r}' % (t_ns, float(RNG.normal()))
                calls.append(("add_message", (channel, t_ns, data, t_ns, second * 100 + k)))
            if k % 37 == 0:
                calls.append(("add_message", (3, t_ns + 5, b'{"e":%d}' % k, t_ns + 5, k)))
        calls.append(("flush", ()))
    return calls


def _official(calls):
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=4 << 20, compression=CompressionType.ZSTD)
    for name, args in calls:
        getattr(writer, name)(*args)
    writer.finish()
    return stream.getvalue()


def _grouped(calls):
    """The calls with the messages between two flushes reordered as runs per channel."""
    out, pending = [], []
    for name, args in calls:
        if name == "add_message" and args[0] != 3:
            pending.append((name, args))
            continue
        out += sorted(pending, key=lambda call: call[1][0])  # stable: per channel, in order
        pending = []
        out.append((name, args))
    return out + sorted(pending, key=lambda call: call[1][0])


def _ours(calls, runs: bool):
    stream = io.BytesIO()
    writer = McapWriter(stream, chunk_size=4 << 20, compression_level=3)
    pending = []

    def add_run():
        """Consecutive messages of one channel as one run (as the recorder adds blocks)."""
        by_channel = {}
        for channel, log, data, _, sequence in pending:
            by_channel.setdefault(channel, []).append((log, data, sequence))
        for channel, items in by_channel.items():
            log = np.array([i[0] for i in items], np.int64)
            ends = np.cumsum([len(i[1]) for i in items])
            writer.add_messages(channel, log, b"".join(i[1] for i in items), ends,
                                np.array([i[2] for i in items]))
        pending.clear()

    for name, args in calls:
        if name == "add_message" and runs and args[0] != 3:
            pending.append(args)
            continue
        add_run()
        getattr(writer, name)(*args)
    add_run()
    writer.finish()
    return stream.getvalue()


def test_messages_one_by_one_give_the_official_writers_file_byte_for_byte():
    calls = _calls()
    assert _ours(calls, runs=False) == _official(calls)


def test_messages_in_runs_give_the_official_file_of_messages_in_that_order():
    calls = _calls()
    ours = _ours(calls, runs=True)
    assert ours == _official(_grouped(calls))  # records, message indexes, summary: all
    scan = scan_mcap(ours)  # cuelab's reader locates every message by the message indexes
    assert scan.damage == [] and sum(len(m.log_time) for m in scan.messages.values()) == 609
    reader = make_reader(io.BytesIO(ours))
    official = make_reader(io.BytesIO(_official(calls)))
    mine = sorted(((c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                   for _, c, m in reader.iter_messages()))
    theirs = sorted(((c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                     for _, c, m in official.iter_messages()))
    assert mine == theirs and len(mine) == 3 * 200 + 9
    # The indexed read (summary, chunk indexes, message indexes) finds every message too.
    summary = reader.get_summary()
    assert summary.statistics.message_count == len(mine)
    assert summary.statistics.channel_message_counts == {1: 300, 2: 300, 3: 9}
    assert len(summary.chunk_indexes) == 3
    by_time = [m for _, _, m in make_reader(io.BytesIO(ours)).iter_messages(log_time_order=True)]
    assert len(by_time) == len(mine)
    assert [m.log_time for m in by_time] == sorted(m.log_time for m in by_time)
    assert summary.attachment_indexes[0].name == "protocol.toml"
    (metadata,) = make_reader(io.BytesIO(ours)).iter_metadata()
    assert metadata.metadata["participant"] == "P01"
