"""One computation in a forked process while the caller computes something else (2 cores).

:class:`Background` starts ``function(*args, **kwargs)`` in a child forked from this process:
the child sees the caller's data as it is (copy-on-write; nothing is pickled on the way in)
and sends back only the result. Where ``fork`` does not exist (Windows, macOS defaults) the
call runs in this process when its result is asked for. An exception in the child is raised
by :meth:`Background.result`, as the call would raise it here.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

__all__ = ["Background"]

_PENDING: tuple[Callable, tuple, dict] | None = None
"""The call a newly forked child runs (set just before the fork)."""


def _run_pending() -> Any:
    function, args, kwargs = _PENDING
    return function(*args, **kwargs)


class Background:
    """Compute ``function(*args, **kwargs)`` in a forked child; use as a context manager.

    The result is pickled back, so it must be picklable; the arguments need not be.
    """

    def __init__(self, function: Callable, *args: Any, **kwargs: Any) -> None:
        self._call = (function, args, kwargs)
        self._pool: ProcessPoolExecutor | None = None
        self._future = None

    def __enter__(self) -> Background:
        global _PENDING
        if "fork" in multiprocessing.get_all_start_methods():
            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
            _PENDING = self._call
            try:
                self._future = self._pool.submit(_run_pending)  # forks the child now
            finally:
                _PENDING = None
        return self

    def result(self) -> Any:
        """Wait for the result (or compute it here, without fork)."""
        if self._future is None:
            function, args, kwargs = self._call
            return function(*args, **kwargs)
        return self._future.result()

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
