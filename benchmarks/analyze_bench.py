"""Benchmark of ``cuelab analyze``: 30 participants × 9 trials × 5 min (target ≤ 30 s, 2 cores).

The study folder is built once (``tests/analysis/planted_study.py``: study.db through the
Study API, recordings through ``ratings.recording.recorder.Recorder`` with every topic at 100 Hz —
vehicle motion, command, cues, actuators, diagnostics, knob — as a computed run plus ratings has
them, ~18-20 MB per trial) into ``--dir`` and reused; the revision that built it is kept in the
stamp file and printed, with the chunk layout of its recordings. Side by side:

* baseline — ``ratings.recording.reader.read_trials`` of the 270 recordings with 2 processes,
  analysis topics only (what the analysis must read at least) and, with ``--all-topics``,
  all topics;
* ``cuelab analyze`` cold — the analysis cache ``DIR/.cache/analysis`` removed first, so
  every recording is read, hashed and derived (one recording read before by each tree, not
  timed: the interpreter's caches, and a compiled decoder's one-time start where a revision
  has one); ``--repeat`` times, alternating with
* with ``--before REV``: REV's ``cuelab analyze`` cold on a study built by REV's recorder
  (``--before-dir``, default ``DIR-REV``; built once, ~10 min; run by ``--before-python``,
  an interpreter with REV's dependencies), and this tree's on that study (recordings of the
  earlier layout, or format);
* ``cuelab analyze`` warm — the cache of the cold run reused (recordings unchanged).

Each ``cuelab analyze`` runs as its own process (interpreter start and imports included) and
prints its split into load / analysis / report. The load average is printed because the
machine is shared.

Usage::

    .venv/bin/python benchmarks/analyze_bench.py [--dir /tmp/cuelab-analyze-bench]
        [--participants 30] [--seconds 300] [--all-topics]
        [--before REV [--before-dir D] [--before-python PYTHON]] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _revision import export_revision  # noqa: E402

from analysis.data.trial_data import ANALYSIS_TOPICS  # noqa: E402
from ratings.recording.reader import read_trials  # noqa: E402

_BUILD = """
import sys
from pathlib import Path
from tests.analysis.planted_study import OPEN_LOOP_PROTOCOL, build_planted_study
study, participants, seconds = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
build_planted_study(study, participants=[f"P{k + 1:02d}" for k in range(participants)],
                    seconds=seconds, processes=2, full_topics=True,
                    protocol_text=OPEN_LOOP_PROTOCOL, dropout=None, missing=None,
                    corrected=None)
"""


def build(folder: Path, participants: int, seconds: float, source: Path = ROOT,
          revision: str | None = None, python: str = sys.executable) -> Path:
    """Build the study in ``folder`` (once) with the recorder of the tree at ``source``."""
    study = folder / "study"
    stamp = folder / f"built-{participants}x{seconds:g}s"
    if stamp.is_file():
        return study
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    print(f"building {participants} participants x 9 trials x {seconds:g} s into {study} "
          f"with the recorder in {source} (once; takes minutes) ...", file=sys.stderr)
    start = time.perf_counter()
    subprocess.run([python, "-c", _BUILD, str(study), str(participants), str(seconds)],
                   cwd=source, env=dict(os.environ, PYTHONPATH=str(source)), check=True)
    stamp.write_text(f"{time.perf_counter() - start:.0f} s\n"
                     f"revision {revision or _revision(ROOT)}\n")
    return study


def _revision(tree: Path) -> str:
    result = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain"],
                           capture_output=True, text=True).stdout.strip()
    return (result.stdout.strip() or "unknown") + (" (uncommitted changes)" if dirty else "")


def describe(folder: Path, files: list[Path]) -> str:
    """Who built the study, and the chunk layout of its first recording."""
    from mcap.reader import make_reader

    from ratings.recording.topics import TOPICS

    stamp = next(folder.glob("built-*")).read_text().split("\n")
    built_by = next((line for line in stamp if line.startswith("revision")), "revision unknown")
    with open(files[0], "rb") as stream:
        summary = make_reader(stream).get_summary()
    groups = [{TOPICS[summary.channels[c].topic].chunk_group if summary.channels[c].topic in
               TOPICS else "other" for c in index.message_index_offsets}
              for index in summary.chunk_indexes]
    single = sum(len(g) == 1 for g in groups)
    return (f"{folder}: built by {built_by}; first recording: {len(groups)} chunks, "
            f"{single} of them holding one chunk group only")


def analyze(study: Path, out: Path, source: Path = ROOT,
            python: str = sys.executable) -> tuple[float, str]:
    """Run ``cuelab analyze`` of the tree at ``source`` as a process; wall time and its split."""
    start = time.perf_counter()
    result = subprocess.run([python, "-m", "cuelab", "analyze", str(study),
                             "--out", str(out), "--quiet"], capture_output=True, text=True,
                            check=True, cwd="/", env=dict(os.environ, PYTHONPATH=str(source)))
    wall = time.perf_counter() - start
    split = re.search(r"time: (.*)", result.stderr)
    return wall, split.group(1) if split else result.stderr.strip()


def _warm_up(source: Path, python: str, recording: Path) -> None:
    """Read one recording with the tree at ``source`` (one-time starts, not timed)."""
    code = "import sys; from analysis.data.trial_data import read_trial; read_trial(sys.argv[1])"
    subprocess.run([python, "-c", code, str(recording)], cwd="/",
                   env=dict(os.environ, PYTHONPATH=str(source)), check=True)


def _recordings(study: Path) -> list[Path]:
    files = sorted((study / "recordings").glob("*/*.mcap"))
    return [f for f in files if f.stat().st_size > 1000]  # not the training stand-ins


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/cuelab-analyze-bench"))
    parser.add_argument("--participants", type=int, default=30)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--all-topics", action="store_true",
                        help="also time read_trials of every topic (baseline)")
    parser.add_argument("--before", help="git revision to compare with (its recorder, its "
                        "cuelab analyze)")
    parser.add_argument("--before-dir", type=Path,
                        help="study folder built by --before's recorder (default DIR-REV)")
    parser.add_argument("--before-python", default=sys.executable,
                        help="interpreter with --before's dependencies (default: this one)")
    parser.add_argument("--repeat", type=int, default=2, help="cold runs of each (default 2)")
    args = parser.parse_args()
    study = build(args.dir, args.participants, args.seconds)
    files = _recordings(study)
    size = sum(f.stat().st_size for f in files) / 1e9
    print(f"{len(files)} recordings, {size:.2f} GB; load average {os.getloadavg()[0]:.1f}")
    print(describe(args.dir, files))
    rows = []
    for label, topics in (("read_trials, analysis topics", ANALYSIS_TOPICS),
                          *((("read_trials, all topics", None),) if args.all_topics else ())):
        start = time.perf_counter()
        cpu = time.process_time()
        for k in range(0, len(files), 18):  # in batches: the recordings do not fit in memory
            read_trials(files[k:k + 18], processes=2, topics=topics)
        rows.append((f"baseline {label}", time.perf_counter() - start,
                     f"parent CPU {time.process_time() - cpu:.1f} s"))
    with tempfile.TemporaryDirectory(prefix="cuelab-analyze-before-") as folder:
        configs = [("this tree, its recordings", ROOT, sys.executable, study)]
        if args.before:
            source = export_revision(args.before, Path(folder))
            before_dir = args.before_dir or Path(f"{args.dir}-{args.before}")
            before_study = build(before_dir, args.participants, args.seconds, source,
                                 args.before, args.before_python)
            print(describe(before_dir, _recordings(before_study)))
            configs += [(f"{args.before}, its recordings", source, args.before_python,
                         before_study),
                        (f"this tree, {args.before}'s recordings", ROOT, sys.executable,
                         before_study)]
        for _, source, python, folder_study in configs:
            _warm_up(source, python, _recordings(folder_study)[0])
        for repeat in range(args.repeat):
            for label, source, python, folder_study in configs:
                shutil.rmtree(folder_study / ".cache", ignore_errors=True)
                wall, split = analyze(folder_study, args.dir / "report", source, python)
                rows.append((f"cuelab analyze cold #{repeat + 1}: {label}", wall,
                             f"{split}; load {os.getloadavg()[0]:.1f}"))
    rows.append(("cuelab analyze, warm (cache): this tree", *analyze(study, args.dir / "report")))
    print(f"load average {os.getloadavg()[0]:.1f}")
    width = max(len(r[0]) for r in rows)
    for label, wall, detail in rows:
        print(f"{label:<{width}}  {wall:7.1f} s   {detail}")


if __name__ == "__main__":
    main()
