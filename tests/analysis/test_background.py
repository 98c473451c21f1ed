"""A computation in a forked child: same result, other process, arguments not pickled."""

import multiprocessing
import os
import signal
import threading
import time

import pytest
from tqdm import tqdm

from analysis._background import Background

FORK = multiprocessing.get_context().get_start_method() == "fork"


def _pid_and_value(get_value):
    return os.getpid(), get_value()


def _fail(message):
    raise ValueError(message)


def _progress_bar():
    tqdm(total=3, disable=True).close()  # takes tqdm's lock, as fit_study_models' bar does
    return "done"


def _killed():
    os.kill(os.getpid(), signal.SIGKILL)


def test_the_result_comes_from_a_forked_child_that_saw_unpicklable_arguments():
    secret = [41]
    with Background(_pid_and_value, lambda: secret[0] + 1) as job:  # a lambda cannot be pickled
        secret[0] = 0  # the child's copy was taken at the fork
        pid, value = job.result()
    assert value == (42 if FORK else 1)
    assert (pid != os.getpid()) == FORK


def test_an_exception_in_the_child_is_raised_by_result():
    with Background(_fail, "no data for P07") as job, pytest.raises(ValueError,
                                                                    match="no data for P07"):
        job.result()


@pytest.mark.skipif(not FORK, reason="the call runs in this process without fork")
def test_tqdm_s_lock_held_by_another_thread_at_the_fork_does_not_block_the_child():
    held, release = threading.Event(), threading.Event()

    def hold_the_lock():  # what tqdm's monitor thread does every 10 s
        with tqdm.get_lock():
            held.set()
            release.wait()

    thread = threading.Thread(target=hold_the_lock, daemon=True)
    thread.start()
    held.wait()
    with Background(_progress_bar) as job:
        release.set()
        assert job.result(timeout=30) == "done"
    thread.join()


@pytest.mark.skipif(not FORK, reason="the call runs in this process without fork")
def test_an_error_in_the_caller_stops_the_child_at_once():
    start = time.monotonic()
    with pytest.raises(KeyError), Background(time.sleep, 60):
        raise KeyError("validity failed")
    assert time.monotonic() - start < 10  # not the 60 s of the call: the child was stopped


@pytest.mark.skipif(not FORK, reason="the call runs in this process without fork")
def test_a_child_killed_without_a_result_is_reported():
    with Background(_killed) as job, pytest.raises(RuntimeError, match="without a result"):
        job.result(timeout=30)
