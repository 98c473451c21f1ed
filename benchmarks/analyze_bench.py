"""Benchmark of ``cuelab analyze``: 30 participants × 9 trials × 5 min (target ≤ 30 s, 2 cores).

The study folder is built once (``tests/analysis/planted_study.py``: study.db through the
Study API, recordings through ``ratings.recorder.Recorder`` with every topic at 100 Hz — vehicle
motion, command, cues, actuators, diagnostics, knob — as a computed run plus ratings has them,
~28 MB per trial) into ``--dir`` and reused. Side by side:

* baseline — ``ratings.reader.read_trials`` of the 270 recordings with 2 processes, analysis
  topics only (what the analysis must read at least) and, with ``--all-topics``, all topics;
* ``cuelab analyze`` cold — the analysis cache ``DIR/.cache/analysis`` removed first, so
  every recording is read, hashed and derived;
* ``cuelab analyze`` warm — the cache of the cold run reused (recordings unchanged).

Each ``cuelab analyze`` runs as its own process (interpreter start and imports included) and
prints its split into load / analysis / report. The load average is printed because the
machine is shared.

Usage::

    .venv/bin/python benchmarks/analyze_bench.py [--dir /tmp/cuelab-analyze-bench]
        [--participants 30] [--seconds 300] [--all-topics]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis._trial_data import ANALYSIS_TOPICS  # noqa: E402
from ratings.reader import read_trials  # noqa: E402
from tests.analysis.planted_study import OPEN_LOOP_PROTOCOL, build_planted_study  # noqa: E402


def build(folder: Path, participants: int, seconds: float) -> Path:
    study = folder / "study"
    stamp = folder / f"built-{participants}x{seconds:g}s"
    if stamp.is_file():
        return study
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    print(f"building {participants} participants x 9 trials x {seconds:g} s into {study} "
          "(once; takes minutes) ...", file=sys.stderr)
    start = time.perf_counter()
    ids = [f"P{k + 1:02d}" for k in range(participants)]
    build_planted_study(study, participants=ids, seconds=seconds, processes=2,
                        full_topics=True, protocol_text=OPEN_LOOP_PROTOCOL, dropout=None,
                        missing=None, corrected=None)
    stamp.write_text(f"{time.perf_counter() - start:.0f} s\n")
    return study


def analyze(study: Path, out: Path) -> tuple[float, str]:
    start = time.perf_counter()
    result = subprocess.run([str(ROOT / ".venv" / "bin" / "cuelab"), "analyze", str(study),
                             "--out", str(out), "--quiet"], capture_output=True, text=True,
                            check=True)
    wall = time.perf_counter() - start
    split = re.search(r"time: (.*)", result.stderr)
    return wall, split.group(1) if split else result.stderr.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/cuelab-analyze-bench"))
    parser.add_argument("--participants", type=int, default=30)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--all-topics", action="store_true",
                        help="also time read_trials of every topic (baseline)")
    args = parser.parse_args()
    study = build(args.dir, args.participants, args.seconds)
    files = sorted((study / "recordings").glob("*/*.mcap"))
    files = [f for f in files if f.stat().st_size > 1000]  # not the training stand-ins
    size = sum(f.stat().st_size for f in files) / 1e9
    print(f"{len(files)} recordings, {size:.2f} GB; load average {os.getloadavg()[0]:.1f}")
    rows = []
    for label, topics in (("read_trials, analysis topics", ANALYSIS_TOPICS),
                          *((("read_trials, all topics", None),) if args.all_topics else ())):
        start = time.perf_counter()
        cpu = time.process_time()
        for k in range(0, len(files), 18):  # in batches: the recordings do not fit in memory
            read_trials(files[k:k + 18], processes=2, topics=topics)
        rows.append((f"baseline {label}", time.perf_counter() - start,
                     f"parent CPU {time.process_time() - cpu:.1f} s"))
    shutil.rmtree(study / ".cache", ignore_errors=True)
    out = args.dir / "report"
    rows.append(("cuelab analyze, cold (no cache)", *analyze(study, out)))
    rows.append(("cuelab analyze, warm (cache)", *analyze(study, out)))
    print(f"load average {os.getloadavg()[0]:.1f}")
    width = max(len(r[0]) for r in rows)
    for label, wall, detail in rows:
        print(f"{label:<{width}}  {wall:7.1f} s   {detail}")


if __name__ == "__main__":
    main()
