"""Results handed from worker processes to the parent through shared memory."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd

from ratings._handover import pack, unpack

ROOT = Path(__file__).resolve().parents[2]


def test_arrays_and_frames_round_trip_and_the_block_is_freed():
    frame = pd.DataFrame({"x": np.arange(5.0), "n": np.arange(5), "s": list("abcde")})
    value = {"a": np.linspace(0, 1, 1000), "b": np.arange(7, dtype=np.int16), "frame": frame}
    packed = pack(value)
    data, name, sizes = packed
    assert name is not None and sum(sizes) >= 1000 * 8 + 5 * 8 + 7 * 2
    assert len(data) < 2000  # the arrays travel out of band
    assert Path("/dev/shm", name).exists()
    back = unpack(packed)
    assert not Path("/dev/shm", name).exists()
    assert np.array_equal(back["a"], value["a"]) and back["b"].dtype == np.int16
    pd.testing.assert_frame_equal(back["frame"], frame)


def test_values_without_buffers_need_no_block():
    packed = pack({"k": [1, 2, "three"]})
    assert packed[1] is None
    assert unpack(packed) == {"k": [1, 2, "three"]}


def test_worker_results_arrive_without_resource_tracker_warnings():
    script = textwrap.dedent(
        """
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        import numpy as np
        from ratings._handover import run_packed, unpack

        def make(n):
            return np.arange(n, dtype=float)

        if __name__ == "__main__":
            context = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(1, mp_context=context) as pool:
                futures = [pool.submit(run_packed, make, n) for n in (10, 100_000)]
                values = [unpack(f.result()) for f in futures]
            assert [v.tolist() for v in values] == [list(map(float, range(n)))
                                                    for n in (10, 100_000)]
            print("ok")
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert result.stdout.strip() == "ok", result.stderr
    assert "resource_tracker" not in result.stderr and "leaked" not in result.stderr
