"""Results handed from worker processes to the parent through shared memory."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ratings.exceptions import RecordingFormatError
from ratings.recording import _handover as handover
from ratings.recording._handover import pack, unpack
from ratings.recording.reader import read_trials
from tests import REPO
from tests.ratings.trial_data import record_trial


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
        from ratings.recording._handover import run_packed, unpack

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
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert result.stdout.strip() == "ok", result.stderr
    assert "resource_tracker" not in result.stderr and "leaked" not in result.stderr


def _blocks() -> set[str]:
    return {p.name for p in Path("/dev/shm").glob("psm_*")}


def test_without_room_in_shared_memory_the_value_goes_in_band(monkeypatch):
    monkeypatch.setattr(handover, "_room_for", lambda size: False)
    value = {"a": np.arange(100_000.0)}
    data, name, sizes = pack(value)
    assert name is None and sizes == [] and len(data) > 800_000
    assert np.array_equal(unpack((data, name, sizes))["a"], value["a"])


def test_a_failed_read_in_the_parent_frees_the_worker_s_block(tmp_path):
    good = record_trial(tmp_path / "good.mcap", 2.0)
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a recording")
    before = _blocks()
    with pytest.raises(RecordingFormatError):
        read_trials([bad, good], processes=2)  # the parent reads bad, the worker good
    assert _blocks() == before
