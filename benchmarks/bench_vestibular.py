"""Vestibular filters: per-step cost of VestibularFilter and batch cost of perceive.

Run: .venv/bin/python benchmarks/bench_vestibular.py
Baselines: the textbook per-step update (x = Ad x + Bd u; y = Cd x + Dd u, four products) and
scipy.signal.dlsim on the same discrete system (batch).
"""

import time

import numpy as np
from scipy import signal

from mca_runtime.vestibular.dynamics import VestibularFilter, discretize, perceive
from mca_runtime.vestibular.models import MPC_OTOLITH, SEMI_1

N = 30000  # a 5-min trial at 100 Hz
DT = 0.01
REPEATS = 5


def per_step_us(step, u):
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for sample in u:
            step(sample)
        best = min(best, (time.perf_counter() - t0) / len(u) * 1e6)
    return best


def batch_ms(fn):
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) * 1e3)
    return best


def main():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(N, 3))
    print(f"{'model':6} {'case':42} {'time':>12}")
    for model in (MPC_OTOLITH, SEMI_1):
        filt = VestibularFilter(model, DT)
        Ad, Bd, Cd, Dd = discretize(model, DT)
        state = {"x": np.zeros(Ad.shape[0])}

        def naive(sample, Ad=Ad, Bd=Bd, Cd=Cd, Dd=Dd, state=state):
            y = Cd @ state["x"] + Dd @ sample
            state["x"] = Ad @ state["x"] + Bd @ sample
            return y

        rows = [
            ("VestibularFilter.step [µs/step]", per_step_us(filt.step, u)),
            ("baseline: 4 matrix products [µs/step]", per_step_us(naive, u)),
            ("perceive, 30000 samples [ms]", batch_ms(lambda m=model: perceive(m, u, DT))),
            ("baseline: scipy.signal.dlsim [ms]",
             batch_ms(lambda s=(Ad, Bd, Cd, Dd, DT): signal.dlsim(s, u))),
        ]
        for case, value in rows:
            print(f"{model.name:6} {case:42} {value:12.2f}")


if __name__ == "__main__":
    main()
