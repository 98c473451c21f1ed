"""MPC step time of `cuelab mca bench` on this branch and on a baseline revision, side by side.

Each revision runs `cuelab mca bench --json` in its own process (the baseline exported with
git archive and put first on PYTHONPATH), alternating, ``--repeat`` times; prints the step
p50/p99 and the load average of each run. Run under the bench lock:

    flock /tmp/cuelab-bench.lock nice -n 0 .venv/bin/python benchmarks/mca_step_side_by_side.py \
        --baseline main --manoeuvre thesis-urban
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _revision import ROOT, export_revision


def _bench(pythonpath: Path | None, args: argparse.Namespace) -> dict:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    params = [item for p in args.param for item in ("--param", p)]
    command = [sys.executable, "-m", "cuelab", "mca", "bench", "--mca", args.mca,
               "--manoeuvre", args.manoeuvre, "--json", *params]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True,
                          cwd=pythonpath or ROOT)
    return json.loads(done.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", default="main")
    parser.add_argument("--mca", default="mpc")
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--param", action="append", default=[], help="for this branch only")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        base = export_revision(args.baseline, Path(folder))
        baseline_args = argparse.Namespace(**{**vars(args), "param": []})
        for k in range(args.repeat):
            for label, path, run_args in (("baseline " + args.baseline, base, baseline_args),
                                          ("this branch", None, args)):
                result = _bench(path, run_args)
                step = result["step_ms"]
                print(f"run {k + 1} {label:>16}: step p50 {step['p50']:.3f} ms, p99 "
                      f"{step['p99']:.3f} ms, max {step['max']:.3f} ms; load average "
                      f"{result['machine']['load_average_1min']:.2f}; "
                      f"weights {result['qp']['weights'] if result['qp'] else '-'}",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
