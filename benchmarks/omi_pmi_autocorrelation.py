"""False positives of the OMI–PMI correlation test for autocorrelated series (issue 19, case 4).

Two *independent* AR(1) series (φ = 0.95, 300 samples: the 5 Hz OMI and mean-CR courses of a
one-minute section group are at least that persistent) are correlated ``--draws`` times. The
share of draws with p < 0.05 is the false-positive rate: 5 % for a correct test. Printed for
the t test that treats the samples as independent (``analysis.stats.pearson``) and for the
effective-sample-size test the report uses (``analysis.stats.pearson_autocorrelated``), with
the binomial standard error and, for reference, the lag limits J = n/10 … n/2.

    .venv/bin/python benchmarks/omi_pmi_autocorrelation.py [--draws 2000] [--seed 1]

A simulation, not a timing: it needs no lock.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from scipy import signal

from analysis.stats import pearson, pearson_autocorrelated


def ar1(rng: np.random.Generator, draws: int, n: int, phi: float) -> np.ndarray:
    """``draws`` stationary AR(1) series of length n (a burn-in of 20/(1 − φ) samples)."""
    burn = int(20 / (1 - phi))
    noise = rng.standard_normal((draws, n + burn))
    return signal.lfilter([1.0], [1.0, -phi], noise, axis=1)[:, burn:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--n", type=int, default=300)
    parser.add_argument("--phi", type=float, default=0.95)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    x, y = ar1(rng, args.draws, args.n, args.phi), ar1(rng, args.draws, args.n, args.phi)
    level = 0.05
    se = float(np.sqrt(level * (1 - level) / args.draws))
    naive = np.mean([pearson(a, b).p < level for a, b in zip(x, y, strict=True)])
    results = {"draws": args.draws, "n": args.n, "phi": args.phi, "seed": args.seed,
               "binomial_se_at_5_percent": se, "independent_t_test": float(naive)}
    for share in (0.1, 0.2, 0.33, 0.5):
        tested = [pearson_autocorrelated(a, b, share) for a, b in zip(x, y, strict=True)]
        results[f"effective_n_lags_{share:g}n"] = {
            "false_positive_rate": float(np.mean([t.p < level for t in tested])),
            "median_n_effective": float(np.median([t.n_effective for t in tested]))}
    results["theoretical_n_effective"] = args.n * (1 - args.phi**2) / (1 + args.phi**2)
    results["load_average"] = os.getloadavg()
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
