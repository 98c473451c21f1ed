"""Reader benchmark: a participant's 9 trials (5 min, all topics at 100 Hz) into DataFrames.

Side by side, in the same run, the reader of an earlier revision (``--before``, default
``main``) and of this tree, each on the same 9 trials written by its own revision's recorder
(``benchmarks/_synthetic_trial.py``: the same messages; the earlier revision may write
another format version), in ``--dir/<revision>`` and ``--dir/this-tree-format<N>``, written
once and reused. Each measurement runs in a fresh process, alternating between the two
readers run by run so that load from other work on the machine hits both alike:

- ``read_recording`` on the 9 files one after the other (one process),
- ``read_trials`` on the 9 files with 2 processes (the target: <= 2 s on 2 cores),
- ``read_trials`` of the analysis topics only (``topics=``),
- the first read in a fresh process (imports done; the decoders' construction, and for a
  reader with a compiled decoder its one-time start), printed on its own row and not in the
  times above;

plus the files' sizes and, with ``--baseline``, ``mcap.reader`` message iteration with
``json.loads``, fastjsonschema and ``pandas.json_normalize`` on one file of the earlier
revision (format 1: all JSON), times 9. The earlier revision is exported with ``git
archive`` into a temporary folder and put first on ``PYTHONPATH``.

Usage::

    .venv/bin/python benchmarks/reader_bench.py [--dir /tmp/cuelab-reader-bench] [--repeat 3]
        [--before main] [--before-python PYTHON] [--baseline]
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
MODES = ("one", "two", "analysis")


def trial_paths(folder: Path) -> list[Path]:
    return [folder / f"{k + 1:02d}_trial.mcap" for k in range(TRIALS)]


def make_trials(folder: Path, seconds: float) -> list[Path]:
    """Write the 9 trials with the recorder importable here (``PYTHONPATH``), once.

    The trial comes from the same tree's ``benchmarks/_synthetic_trial.py`` (its APIs).
    """
    import ratings

    sys.path.insert(0, str(Path(ratings.__file__).parents[1] / "benchmarks"))
    from _synthetic_trial import CALIBRATION, trial_messages

    from ratings.recording.metadata import TrialMetadata
    from ratings.recording.recorder import Recorder

    folder.mkdir(parents=True, exist_ok=True)
    paths = trial_paths(folder)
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
    read_recording(paths[0])  # the first read in this process (imports: before start)
    warm_up = time.perf_counter() - start
    wall, cpu = measure(paths, mode)
    source = str(Path(ratings.__file__).parent)
    print(json.dumps({"wall": wall, "cpu": cpu, "warm_up": warm_up, "source": source}))


def _child(source: Path, python: str, *arguments: str) -> str:
    """Run this script with ``python``, the tree at ``source`` first on the path; its stdout."""
    environment = dict(os.environ, PYTHONPATH=str(source))
    command = [python, __file__, *arguments]
    return subprocess.run(command, env=environment, capture_output=True, text=True,
                          check=True).stdout


def _run(source: Path, python: str, folder: Path, mode: str) -> dict:
    output = _child(source, python, "--measure", mode, "--dir", str(folder))
    result = json.loads(output.strip().splitlines()[-1])
    if Path(result["source"]).parent.resolve() != source.resolve():
        raise RuntimeError(f"measured the reader in {result['source']}, expected {source}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/cuelab-reader-bench"))
    parser.add_argument("--seconds", type=float, default=300.0, help="trial length [s]")
    parser.add_argument("--repeat", type=int, default=3, help="best of N")
    parser.add_argument("--before", default="main", help="git revision of the earlier reader")
    parser.add_argument("--before-python", default=sys.executable,
                        help="interpreter with the earlier revision's dependencies (e.g. numba "
                        "for a revision before format 2); default: this one")
    parser.add_argument("--baseline", action="store_true",
                        help="also time mcap.reader + json.loads (slow)")
    parser.add_argument("--measure", choices=MODES, help=argparse.SUPPRESS)
    parser.add_argument("--write", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure or args.write:  # a child: the files in --dir, by the recorder on the path
        paths = make_trials(args.dir, args.seconds)
        if args.measure:
            _measure_main(paths, args.measure)
        return
    from ratings.recording.recorder import FORMAT_VERSION

    revision = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.before],
                              capture_output=True, text=True, check=True).stdout.strip()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"(other work on the {os.cpu_count()} cores slows every number below)")
    with tempfile.TemporaryDirectory(prefix="cuelab-reader-before-") as folder:
        sources = {f"{args.before} ({revision})": export_revision(revision, Path(folder)),
                   "this tree": ROOT}
        folders = {f"{args.before} ({revision})": args.dir / revision,
                   "this tree": args.dir / f"this-tree-format{FORMAT_VERSION}"}
        pythons = {f"{args.before} ({revision})": args.before_python,
                   "this tree": sys.executable}
        for label, source in sources.items():
            _child(source, pythons[label], "--write", "--dir", str(folders[label]), "--seconds",
                   str(args.seconds))
            size = sum(p.stat().st_size for p in trial_paths(folders[label])) / 1e6
            print(f"{label}: {TRIALS} trials x {args.seconds:g} s written by its recorder, "
                  f"{size:.1f} MB ({size / TRIALS:.2f} MB per trial), {folders[label]}")
        if args.baseline:
            base = baseline(trial_paths(folders[f"{args.before} ({revision})"])[0]) * TRIALS
            print(f"baseline (mcap.reader + json.loads + fastjsonschema), x{TRIALS}: "
                  f"{base:8.2f} s")
        best: dict[tuple[str, str], dict] = {}
        for _ in range(args.repeat):
            for mode in MODES:
                for label, source in sources.items():
                    result = _run(source, pythons[label], folders[label], mode)
                    if (label, mode) not in best or result["wall"] < best[label, mode]["wall"]:
                        best[label, mode] = result
    names = {
        "one": "read_recording, 1 process",
        "two": "read_trials, 2 processes (target <= 2 s)",
        "analysis": "read_trials, 2 processes, analysis topics",
    }
    print(f"best of {args.repeat} wall times [s]:".ljust(44)
          + "".join(f"{s:>18}" for s in sources))
    for mode in MODES:
        cells = "".join(f"{best[label, mode]['wall']:18.2f}" for label in sources)
        print(f"{names[mode]:44s}{cells}")
    cells = "".join(f"{best[label, 'one']['cpu'] / TRIALS:18.3f}" for label in sources)
    print(f"{'  CPU s per trial (1 process)':44s}{cells}")
    cells = "".join(f"{min(best[label, m]['warm_up'] for m in MODES):18.2f}"
                    for label in sources)
    print(f"{'  first read in a fresh process (best)':44s}{cells}")
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
