"""Time manoeuvre generation and import; compare the speed envelope with a loop baseline.

Run: ``.venv/bin/python benchmarks/bench_manoeuvres.py``

* Cold generation (caches cleared) of every shipped course, a driver variant and the
  Dresden import, median of 5 runs, against the 1 s budget for a 5-min course.
* The speed-envelope passes of ``course_motion`` (closed-form min-plus recursions with
  ``np.minimum.accumulate``) side by side with the obvious per-node Python loops on the
  thesis-urban path, checking that both give the same envelope.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

import protocols
from mca_runtime.manoeuvres import generator as course_motion
from mca_runtime.manoeuvres.catalogue import list_manoeuvres
from mca_runtime.manoeuvres.course_file import load_course
from mca_runtime.manoeuvres.driver_variants import variant_motion
from mca_runtime.manoeuvres.geometry import centreline
from mca_runtime.manoeuvres.smartphone_drive import read_smartphone_drive


def median_time(function, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        centreline.cache_clear()
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def loop_backward(limit, ell, decel):
    w = limit.copy()
    for i in range(w.size - 2, -1, -1):
        w[i] = min(w[i], w[i + 1] + 2 * decel * (ell[i + 1] - ell[i]))
    return w


def loop_forward(limit, ell, accel):
    w = limit.copy()
    for i in range(w.size - 1):
        w[i + 1] = min(w[i + 1], w[i] + 2 * accel[i] * (ell[i + 1] - ell[i]))
    return w


def main() -> None:
    print("cold generation, median of 5 [s] (budget: 1 s for a 5-min course)")
    for name in list_manoeuvres():
        if name == "dresden-2014":
            source = protocols.data_path("manoeuvres", "dresden-2014-03-26.csv")
            seconds = median_time(lambda source=source: read_smartphone_drive(source))
            print(f"  {name:<20} {seconds:.3f}   (smartphone import, 10 800 rows)")
            continue
        course = load_course(name)
        seconds = median_time(lambda course=course: course_motion.generate_drive(course))
        duration = course_motion.generate_drive(course).motion.duration
        print(f"  {name:<20} {seconds:.3f}   ({duration:.0f} s drive, "
              f"{duration / seconds:.0f}× faster than real time)")
    urban = load_course("thesis-urban")
    print(f"  {'thesis-urban@3':<20} {median_time(lambda: variant_motion(urban, 3)):.3f}")

    path = centreline(urban)
    rng = np.random.default_rng(0)
    limit = rng.uniform(0, 600, path.length.size)
    limit[0] = 0.0
    accel = rng.uniform(1.0, 3.0, path.length.size)
    print(f"\nspeed-envelope passes on {path.length.size} nodes, median of 5 [s]")
    for label, fast, slow in (
        ("backward", lambda: course_motion._backward(limit, path.length, 2.5),
         lambda: loop_backward(limit, path.length, 2.5)),
        ("forward", lambda: course_motion._forward(limit, path.length, accel),
         lambda: loop_forward(limit, path.length, accel)),
    ):
        np.testing.assert_allclose(fast(), slow(), rtol=1e-9, atol=1e-9)
        t_fast, t_slow = median_time(fast), median_time(slow)
        print(f"  {label:<9} vectorised {t_fast:.5f}   loop {t_slow:.5f}   "
              f"({t_slow / t_fast:.0f}× faster, same result)")


if __name__ == "__main__":
    main()
