"""Recorder benchmark: a 5-minute trial at 100 Hz on all topics, write-call latency and size.

Messages are built beforehand (that is the MCA's and knob's work); only ``Recorder.write``
is timed. The loop is paced to simulate the 100 Hz trial loop ``--speedup`` times faster than
real time (0: no pacing, as fast as possible). Both modes are measured side by side: the
synchronous recorder (chunk flush + fsync inside the write that crosses a second) and the
writer thread (compression, write and fsync in a background thread).

Usage::

    .venv/bin/python benchmarks/recorder_bench.py [--seconds 300] [--speedup 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _synthetic_trial import CALIBRATION, trial_messages

from ratings.recording.metadata import TrialMetadata
from ratings.recording.recorder import Recorder


def run(messages: list, path: Path, writer_thread: bool, speedup: float) -> dict:
    latencies = np.empty(len(messages))
    metadata = TrialMetadata(participant="BENCH", synthetic=True)
    start = time.perf_counter()
    with Recorder(path, metadata, knob_calibration=CALIBRATION, writer_thread=writer_thread) as rec:
        for i, (topic, message) in enumerate(messages):
            if speedup > 0:
                due = start + message["t"] / speedup
                while (ahead := due - time.perf_counter()) > 0:
                    time.sleep(ahead)
            t0 = time.perf_counter()
            rec.write(topic, message)
            latencies[i] = time.perf_counter() - t0
    total = time.perf_counter() - start
    ms = latencies * 1e3
    return {
        "mode": "writer thread" if writer_thread else "synchronous",
        "messages": len(messages),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "p999_ms": float(np.percentile(ms, 99.9)),
        "max_ms": float(ms.max()),
        "write_calls_s": float(latencies.sum()),
        "wall_s": total,
        "file_mb": os.path.getsize(path) / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=300.0, help="trial length [s]")
    parser.add_argument("--speedup", type=float, default=5.0, help="pacing (0: none)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    args = parser.parse_args()
    messages = list(trial_messages(args.seconds))
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for writer_thread in (False, True):
            path = Path(folder) / f"trial-{writer_thread}.mcap"
            results.append(run(messages, path, writer_thread, args.speedup))
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(
        f"{args.seconds:g} s trial, {len(messages)} messages, speedup {args.speedup:g}, "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    print(
        f"{'mode':14} {'p50 ms':>8} {'p99 ms':>8} {'p99.9 ms':>9} {'max ms':>8} "
        f"{'calls s':>8} {'file MB':>8}"
    )
    for r in results:
        print(
            f"{r['mode']:14} {r['p50_ms']:8.3f} {r['p99_ms']:8.3f} {r['p999_ms']:9.3f} "
            f"{r['max_ms']:8.2f} {r['write_calls_s']:8.2f} {r['file_mb']:8.2f}"
        )


if __name__ == "__main__":
    main()
