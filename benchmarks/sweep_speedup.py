"""Speed-up of `cuelab mca sweep` with 2 LocalCluster workers against 1 (issue 17).

A 16-point grid of MCA_FILT (k_x × k_y, 4 × 4) on one drive, each worker count in a fresh
output folder (nothing cached); prints the wall time of each and the speed-up, with the load
average. Run under the bench lock:

    flock /tmp/cuelab-bench.lock nice -n 0 .venv/bin/python benchmarks/sweep_speedup.py
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from mca_runtime.sweep.run import run_sweep
from mca_runtime.sweep.spec import load_spec

SPEC = """
mca = "{mca}"
drives = ["{drive}"]
search = "grid"
[grid]
k_x = [0.1, 0.2, 0.3, 0.4]
k_y = [0.1, 0.2, 0.3, 0.4]
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drive", default="roundabout")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_text(SPEC.format(mca="filt", drive=args.drive), encoding="utf-8")
        spec = load_spec(path)
        wall = {}
        for workers in (1, 2):
            load = os.getloadavg()[0]
            start = time.perf_counter()
            result = run_sweep(spec, Path(folder) / f"out-{workers}", workers=workers)
            wall[workers] = time.perf_counter() - start
            print(f"{workers} worker(s): {len(spec.points)} points on {args.drive}, "
                  f"{result.computed} runs in {wall[workers]:.1f} s (load average before "
                  f"{load:.2f}, after {os.getloadavg()[0]:.2f})", flush=True)
        print(f"speed-up 2 vs 1 workers: {wall[1] / wall[2]:.2f}x on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
