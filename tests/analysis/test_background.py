"""A computation in a forked child: same result, other process, arguments not pickled."""

import multiprocessing
import os

import pytest

from analysis._background import Background

FORK = "fork" in multiprocessing.get_all_start_methods()


def _pid_and_value(get_value):
    return os.getpid(), get_value()


def _fail(message):
    raise ValueError(message)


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
