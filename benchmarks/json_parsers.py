"""JSON parsers side by side on one trial's messages: is the reader's decoding at the floor?

The read targets of issues 6 and 8 hinge on the cost of turning a recording's JSON messages
into columns. This benchmark takes every message of one 5-minute trial (the
``reader_bench.py`` files, written by the recorder) and times, per topic, in one process on
one core:

* ``reader``  — what the reader does: :func:`ratings.recording._decode.decode_topic`, i.e. the
  compiled decoder (:mod:`ratings.recording._numeric_json`, the messages joined first) with
  its checks, else msgspec;
* ``structs`` — the reader with the compiled decoder switched off: msgspec into typed
  structs with the schema checks, then float columns;
* ``msgspec`` — ``msgspec.json.decode`` of every message into Python objects, no columns, no
  checks (a lower bound for any msgspec-based path);
* ``pyarrow`` — ``pyarrow.json.read_json`` of the messages joined as newline-delimited JSON,
  one thread, no checks (C++, straight into Arrow columns);
* ``polars``  — ``polars.read_ndjson`` with the schema given, one thread, no checks (Rust),
  if polars is installed (it is not a dependency: ``pip install polars`` to include it).

The message bytes are taken out of the file first (not timed); the best of ``--repeat`` runs
is shown. If a columnar parser were much faster than ``reader`` it would be worth adding.

Usage::

    .venv/bin/python benchmarks/json_parsers.py [--dir /tmp/cuelab-reader-bench] [--repeat 3]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).parent))

os.environ.setdefault("POLARS_MAX_THREADS", "1")

TOPICS = ("/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators",
          "/rating/continuous", "/mca/diagnostics")


def _payloads(path: Path) -> dict[str, list[bytes]]:
    from ratings.recording._scan import scan_mcap

    with open(path, "rb") as stream:
        scan = scan_mcap(stream.read())
    topics = {c.id: c.topic for c in scan.channels.values()}
    return {topics[k]: [bytes(p) for p in m.payloads()[:]] for k, m in scan.messages.items()}


def _best(run: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return 1e3 * best


def _parsers() -> dict[str, Callable[[str, list[bytes]], Callable[[], object]]]:
    import msgspec
    import pyarrow.json as pa_json

    from ratings.recording import _decode
    from ratings.recording._decode import decode_topic
    from ratings.recording.topics import TOPICS as KNOWN

    decode = msgspec.json.Decoder().decode
    arrow_options = pa_json.ReadOptions(use_threads=False, block_size=1 << 26)

    def arrow_parser(topic: str, datas: list[bytes]) -> Callable[[], object]:
        blob = b"\n".join(datas)
        return lambda: pa_json.read_json(io.BytesIO(blob), arrow_options)

    def structs_parser(topic: str, datas: list[bytes]) -> Callable[[], object]:
        def run() -> object:
            compiled, _decode._numeric_columns = _decode._numeric_columns, lambda *_: None
            try:
                return decode_topic(KNOWN[topic], datas)
            finally:
                _decode._numeric_columns = compiled

        return run

    parsers = {
        "reader": lambda topic, datas: lambda: decode_topic(KNOWN[topic], datas),
        "structs": structs_parser,
        "msgspec": lambda topic, datas: lambda: list(map(decode, datas)),
        "pyarrow": arrow_parser,
    }
    try:
        import polars
    except ImportError:
        return parsers

    def polars_parser(topic: str, datas: list[bytes]) -> Callable[[], object]:
        blob = b"\n".join(datas)
        schema = polars.read_ndjson(io.BytesIO(b"\n".join(datas[:100]))).schema
        return lambda: polars.read_ndjson(io.BytesIO(blob), schema=schema)

    parsers["polars"] = polars_parser
    return parsers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/cuelab-reader-bench"))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from reader_bench import make_trials

    path = make_trials(args.dir, 300.0)[0]
    payloads = _payloads(path)
    parsers = _parsers()
    print(f"{path}: ms per topic, best of {args.repeat}, one core")
    print(f"{'topic':20s} {'messages':>8s} {'MB':>6s} " + " ".join(f"{n:>8s}" for n in parsers))
    totals = dict.fromkeys(parsers, 0.0)
    for topic in TOPICS:
        datas = payloads[topic]
        row = []
        for name, make in parsers.items():
            ms = _best(make(topic, datas), args.repeat)
            totals[name] += ms
            row.append(f"{ms:8.1f}")
        size = sum(map(len, datas)) / 1e6
        print(f"{topic:20s} {len(datas):8d} {size:6.2f} " + " ".join(row))
    print(f"{'total':36s}" + " ".join(f"{totals[n]:8.1f}" for n in parsers))


if __name__ == "__main__":
    main()
