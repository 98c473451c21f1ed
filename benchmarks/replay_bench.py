"""Replay benchmark: time to save the Rerun replay of a 5-minute trial, and the .rrd size.

Measured side by side (median of ``--repeat`` runs, wall time):

* baseline — reading the recording alone (``read_recording`` of the replayed topics), the
  floor every replay pays;
* prepare — ``open_trials``: read + signals (perception filters, poses, legs, texts);
* replay, 5-s blocks — ``replay(..., save=...)`` end to end as ``cuelab replay --save`` runs
  it (stream set-up, ``send_columns`` block by block, flush, footer);
* replay, one block — the same with the whole trial in one ``send_columns`` per entity (what
  the crash-safe blocks cost).

The trial is a synthetic 5-minute recording with every replayed topic at 100 Hz, ratings and
events (``tests/ratings/replay_trial.py``), or any recording given with ``--file`` (e.g. from
``cuelab mca run --mca filt --manoeuvre thesis-urban --out X.mcap``).

Usage::

    .venv/bin/python benchmarks/replay_bench.py [--file X.mcap] [--seconds 300] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ratings.recording.reader import read_recording
from ratings.replay.rerun import REPLAY_TOPICS, ReplayOptions, open_trials, replay
from tests.ratings.replay_trial import write_trial


def _median_time(function, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, help="replay this recording (default: synthetic)")
    parser.add_argument("--seconds", type=float, default=300.0, help="synthetic trial length [s]")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        source = args.file or write_trial(Path(folder) / "trial.mcap", args.seconds)
        recording = read_recording(source, topics=REPLAY_TOPICS, warn=False)
        mcap_mb = source.stat().st_size / 1e6
        out = Path(folder) / "replay.rrd"

        def save(block_seconds: float) -> None:
            replay([source], save=out, overwrite=True,
                   options=ReplayOptions(block_seconds=block_seconds))

        results = {
            "baseline: read_recording": _median_time(
                lambda: read_recording(source, topics=REPLAY_TOPICS, warn=False), args.repeat),
            "prepare: open_trials": _median_time(lambda: open_trials([source]), args.repeat),
            "replay --save, 5-s blocks": _median_time(lambda: save(5.0), args.repeat),
        }
        size_blocks = out.stat().st_size
        results["replay --save, one block"] = _median_time(lambda: save(1e6), args.repeat)
        size_one = out.stat().st_size
    print(f"{source.name if args.file else 'synthetic trial'}: {recording.duration:.1f} s, "
          f"{sum(len(f) for f in recording.topics.values())} messages on the replayed topics, "
          f"{mcap_mb:.1f} MB MCAP; "
          f"median of {args.repeat}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name, seconds in results.items():
        print(f"  {name:28s} {seconds:6.2f} s")
    print(f"  .rrd size: {size_blocks / 1e6:.1f} MB (5-s blocks), {size_one / 1e6:.1f} MB "
          "(one block)")


if __name__ == "__main__":
    main()
