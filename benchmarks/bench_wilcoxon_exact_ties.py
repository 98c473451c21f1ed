"""Exact Wilcoxon p with tied ranks: cuelab's convolution vs SciPy's explicit enumeration.

Why ``analysis._stats.paired._exact_p_tied`` exists: SciPy's exact null distribution assumes
untied ranks; with ties its only exact option is ``PermutationMethod`` over all 2^n sign
flips. Both give the same p (asserted here); the script prints the time per call.

Run: ``.venv/bin/python benchmarks/bench_wilcoxon_exact_ties.py``
"""

import time

import numpy as np
from scipy import stats

from analysis.stats import wilcoxon_signed_rank


def _time(function, repeats):
    start = time.perf_counter()
    for _ in range(repeats):
        result = function()
    return (time.perf_counter() - start) / repeats, result


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'n':>3} {'cuelab [ms]':>12} {'scipy permutation [ms]':>23} {'p':>10}")
    for n in (8, 12, 15):
        a = np.round(rng.normal(size=n), 1)
        b = np.round(a - 0.3 + rng.normal(size=n), 1)  # one decimal: ties are common
        d = np.round(a - b, 1)  # exact decimal ties for SciPy (cuelab snaps float noise)
        d = d[d != 0]
        ours, res = _time(lambda a=a, b=b: wilcoxon_signed_rank(a, b), 20)
        theirs, ref = _time(
            lambda d=d: stats.wilcoxon(d, method=stats.PermutationMethod(n_resamples=np.inf)),
            3,
        )
        assert res.p_method.startswith("exact")
        np.testing.assert_allclose(res.p, ref.pvalue, rtol=1e-12)
        print(f"{n:>3} {1e3 * ours:>12.2f} {1e3 * theirs:>23.1f} {res.p:>10.5f}")


if __name__ == "__main__":
    main()
