"""Reader benchmark: a participant's 9 trials (5 min, all topics at 100 Hz) into DataFrames.

Side by side, in the same run:

* baseline — ``mcap.reader`` message iteration, per-message ``json.loads`` and fastjsonschema
  validation, ``pandas.json_normalize`` (measured on one trial, times 9);
* the reader of an earlier revision (``--before``, default: the last one before the compiled
  decoder) and of this tree, each in a fresh process, alternating run by run so that load
  from other work on the machine hits both alike; per reader:

  - ``read_recording`` on the 9 files one after the other (one process),
  - ``read_trials`` on the 9 files with 2 processes (the target: <= 2 s on 2 cores),
  - ``read_trials`` of the analysis topics only (``topics=``).

The earlier revision is exported with ``git archive`` into a temporary folder and put first
on ``PYTHONPATH``. The trial files are generated once with the recorder
(``benchmarks/_synthetic_trial.py``) into ``--dir`` and reused.

The warm-up read in each fresh process (decoder construction and, for the compiled decoder,
numba's one-time start, ~0.5 s) is not in the times; it is printed on its own row.

Usage::

    .venv/bin/python benchmarks/reader_bench.py [--dir /tmp/cuelab-reader-bench] [--repeat 3]
        [--before 510d723] [--no-baseline]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).parent))
from _revision import export_revision  # noqa: E402

TRIALS = 9
BEFORE = "510d723"  # main before the compiled decoder of numeric topics
MODES = ("one", "two", "analysis")


def make_trials(folder: Path, seconds: float) -> list[Path]:
    from _synthetic_trial import CALIBRATION, trial_messages

    from ratings.recording.metadata import TrialMetadata
    from ratings.recording.recorder import Recorder

    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{k + 1:02d}_trial.mcap" for k in range(TRIALS)]
    for k, path in enumerate(paths):
        if path.exists():
            continue
        print(f"writing {path} ...", file=sys.stderr)
        partial = path.with_suffix(".partial")
        partial.unlink(missing_ok=True)
        metadata = TrialMetadata(participant="BENCH", trial_index=k + 1, synthetic=True)
        with Recorder(partial, metadata, knob_calibration=CALIBRATION) as rec:
            for topic, message in trial_messages(seconds, seed=k):
                rec.write(topic, message)
        partial.rename(path)
    return paths


def baseline(path: Path) -> float:
    import fastjsonschema
    import pandas as pd
    from mcap.reader import make_reader

    from ratings.recording.topics import TOPICS, json_schema

    start = time.perf_counter()
    validators = {name: fastjsonschema.compile(json_schema(t)) for name, t in TOPICS.items()}
    rows: dict[str, list] = {name: [] for name in TOPICS}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            decoded = json.loads(message.data)
            validators[channel.topic](decoded)
            rows[channel.topic].append(decoded)
    frames = {name: pd.json_normalize(r) for name, r in rows.items() if r}
    assert sum(len(f) for f in frames.values()) > 0
    return time.perf_counter() - start


def measure(paths: list[Path], mode: str) -> tuple[float, float]:
    """Wall time [s] of one run of ``mode``, and the CPU time of this process [s]."""
    from analysis.data.trial_data import ANALYSIS_TOPICS
    from ratings.recording.reader import read_recording, read_trials

    runs = {
        "one": lambda: [read_recording(p) for p in paths],
        "two": lambda: read_trials(paths, processes=2),
        "analysis": lambda: read_trials(paths, processes=2, topics=ANALYSIS_TOPICS),
    }
    start, cpu = time.perf_counter(), time.process_time()
    runs[mode]()
    return time.perf_counter() - start, time.process_time() - cpu


def _measure_main(paths: list[Path], mode: str) -> None:
    """Child process: warm up, run ``mode`` once, print the times as JSON."""
    import ratings
    from ratings.recording.reader import read_recording

    start = time.perf_counter()
    read_recording(paths[0])  # decoder construction, numba's start (imports: before start)
    warm_up = time.perf_counter() - start
    wall, cpu = measure(paths, mode)
    source = str(Path(ratings.__file__).parent)
    print(json.dumps({"wall": wall, "cpu": cpu, "warm_up": warm_up, "source": source}))


def _run(source: Path, paths: list[Path], mode: str) -> dict:
    environment = dict(os.environ, PYTHONPATH=str(source))
    command = [sys.executable, __file__, "--measure", mode, "--dir", str(paths[0].parent)]
    output = subprocess.run(command, env=environment, capture_output=True, text=True, check=True)
    result = json.loads(output.stdout.strip().splitlines()[-1])
    if Path(result["source"]).parent.resolve() != source.resolve():
        raise RuntimeError(f"measured the reader in {result['source']}, expected {source}")
    return result


NUMBER_CHARS = b"0123456789.eE+-"
NUMERIC_TOPICS = ("/vehicle/motion", "/sim/command", "/sim/cues")


def _seconds(run) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/cuelab-reader-bench"))
    parser.add_argument("--seconds", type=float, default=300.0, help="trial length [s]")
    parser.add_argument("--repeat", type=int, default=3, help="best of N")
    parser.add_argument("--before", default=BEFORE, help="git revision of the earlier reader")
    parser.add_argument("--no-baseline", action="store_true", help="skip the slow baseline")
    parser.add_argument("--measure", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    paths = make_trials(args.dir, args.seconds)
    if args.measure:
        _measure_main(paths, args.measure)
        return
    from ratings.recording.reader import read_recording

    messages = sum(sum(len(df) for df in read_recording(p).topics.values()) for p in paths)
    size = sum(p.stat().st_size for p in paths) / 1e6
    print(f"{TRIALS} trials x {args.seconds:g} s, {messages} messages, {size:.1f} MB")
    print(
        f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
        f"(other work on the {os.cpu_count()} cores slows every number below)"
    )
    if not args.no_baseline:
        base = baseline(paths[0]) * TRIALS
        print(f"baseline (mcap.reader + json.loads + fastjsonschema), x{TRIALS}: {base:8.2f} s")
    with tempfile.TemporaryDirectory(prefix="cuelab-reader-before-") as folder:
        sources = {args.before: export_revision(args.before, Path(folder)), "this tree": ROOT}
        best: dict[tuple[str, str], dict] = {}
        for _ in range(args.repeat):
            for mode in MODES:
                for label, source in sources.items():
                    result = _run(source, paths, mode)
                    if (label, mode) not in best or result["wall"] < best[label, mode]["wall"]:
                        best[label, mode] = result
    names = {
        "one": "read_recording, 1 process",
        "two": "read_trials, 2 processes (target <= 2 s)",
        "analysis": "read_trials, 2 processes, analysis topics",
    }
    print(f"best of {args.repeat} wall times [s]:".ljust(44) + "".join(f"{s:>14}" for s in sources))
    for mode in MODES:
        cells = "".join(f"{best[label, mode]['wall']:14.2f}" for label in sources)
        print(f"{names[mode]:44s}{cells}")
    cells = "".join(f"{best[label, 'one']['cpu'] / TRIALS:14.3f}" for label in sources)
    print(f"{'  CPU s per trial (1 process)':44s}{cells}")
    cells = "".join(f"{best[label, 'one']['warm_up']:14.2f}" for label in sources)
    print(f"{'  first read in a process (not timed above)':44s}{cells}")
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
