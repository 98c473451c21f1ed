"""Wall time of preparing an open-loop motion, per MCA kind: the numbers behind the estimate.

``study.session.preparation.estimate_s`` tells the leader how long ``study prepare`` and a
session's first preparation will take from ``protocols/mca/preparation-time.toml`` (seconds
per 1000 samples of the manoeuvre, per MCA kind). This script measures them: each kind's
motion computed once on the manoeuvre (default thesis-urban, 29 949 samples) with the
defaults of a shipped protocol's condition, one at a time in this process, no cache
(MCA_OFF's solver cache is pointed at a new folder). It prints the seconds and the seconds
per 1000 samples, and with ``--json`` the numbers as JSON.

Usage::

    flock /tmp/cuelab-bench.lock .venv/bin/python benchmarks/preparation_time.py \
        [--manoeuvre thesis-urban] [--kinds filt,mpc,opt,off] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.simulator.definition import load_simulator
from study.protocol.definition import load_protocol
from study.session.motions import mca_params

# The condition of a shipped study each kind is measured with (its protocol params).
CONDITIONS = {"filt": ("thesis-ch8", "MCA_FILT-open"), "mpc": ("thesis-ch7", "MCA_MPC"),
              "opt": ("thesis-ch6", "MCA_OPT"), "off": ("thesis-ch7", "MCA_OFF")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--kinds", default="filt,mpc,opt,off")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ["CUELAB_CACHE_DIR"] = tempfile.mkdtemp(prefix="cuelab-prep-")  # no cached solve
    vehicle, simulator = load_manoeuvre(args.manoeuvre), load_simulator("dim")
    report = {"manoeuvre": args.manoeuvre, "samples": vehicle.n,
              "load_average_start": os.getloadavg(), "kinds": {}}
    for kind in args.kinds.split(","):
        study, name = CONDITIONS[kind]
        condition = load_protocol(f"protocols/studies/{study}.toml").condition(name)
        start = time.perf_counter()
        mca = make_mca(kind, simulator, mca_params(condition.params), vehicle)
        run_streaming(mca, vehicle)
        seconds = time.perf_counter() - start
        report["kinds"][kind] = {"condition": f"{study}: {name}", "seconds": seconds,
                                 "seconds_per_1000_samples": 1000 * seconds / vehicle.n}
    report["load_average_end"] = os.getloadavg()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{args.manoeuvre}: {vehicle.n} samples; load average {report['load_average_start']}")
    for kind, row in report["kinds"].items():
        print(f"  {kind:<4} {row['seconds']:8.1f} s  {row['seconds_per_1000_samples']:7.3f} s per "
              f"1000 samples  ({row['condition']})")
    print(f"load average at the end {report['load_average_end']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
