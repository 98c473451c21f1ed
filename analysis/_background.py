"""One computation in a forked process while the caller computes something else (2 cores).

:class:`Background` starts ``function(*args, **kwargs)`` in a child forked from this process:
the child sees the caller's data as it is (copy-on-write; nothing is pickled on the way in)
and sends back only the result through a pipe. It forks only where ``fork`` is the default
start method (Linux); elsewhere (macOS, Windows) the call runs in this process when its
result is asked for. An exception in the child is raised by :meth:`Background.result`. A
child still running when the ``with`` block ends (after an error in the caller, or an
unread result) is terminated, so an error in the caller is not held up by the child's work.

A lock that another thread held at the moment of the fork stays held in the child forever
(threads are not copied). tqdm's lock is one (its monitor thread takes it every 10 s, and
every progress bar, even a disabled one, takes it when created), so the child gets a new one.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from typing import Any

__all__ = ["Background"]


def _child(connection, function: Callable, args: tuple, kwargs: dict) -> None:
    import threading

    from tqdm import tqdm
    from tqdm.std import TqdmDefaultWriteLock

    # the copied thread lock (shared by all of tqdm's locks) may be held by a thread that
    # does not exist here; its process lock is shared with the parent and gets released
    TqdmDefaultWriteLock.th_lock = threading.RLock()
    tqdm.set_lock(TqdmDefaultWriteLock())
    try:
        outcome = ("result", function(*args, **kwargs))
    except BaseException as error:  # handed to the parent, which raises it
        outcome = ("error", error)
    try:
        connection.send(outcome)
    except Exception as error:  # the result or the exception cannot be pickled
        connection.send(("error", RuntimeError(f"{function.__name__}: {outcome[0]} not "
                                               f"picklable: {error}")))
    connection.close()


class Background:
    """Compute ``function(*args, **kwargs)`` in a forked child; use as a context manager.

    The result (or exception) is pickled back, so it must be picklable; the arguments need
    not be.
    """

    def __init__(self, function: Callable, *args: Any, **kwargs: Any) -> None:
        self._call = (function, args, kwargs)
        self._process = None
        self._connection = None

    def __enter__(self) -> Background:
        context = multiprocessing.get_context()
        if context.get_start_method() == "fork":
            self._connection, theirs = context.Pipe(duplex=False)
            self._process = context.Process(target=_child, args=(theirs, *self._call),
                                            name="cuelab-background", daemon=True)
            self._process.start()
            theirs.close()
        return self

    def result(self, timeout: float | None = None) -> Any:
        """Wait for the result (at most ``timeout`` s), or compute it here without fork.

        Raises
        ------
        TimeoutError
            The child has not finished within ``timeout``.
        RuntimeError
            The child ended without a result (killed, or crashed in C code).
        """
        if self._process is None:
            function, args, kwargs = self._call
            return function(*args, **kwargs)
        if not self._connection.poll(timeout):
            raise TimeoutError(f"{self._call[0].__name__} not finished after {timeout} s")
        try:
            kind, value = self._connection.recv()
        except EOFError:
            self._process.join()
            raise RuntimeError(f"{self._call[0].__name__}: the child process ended without a "
                               f"result (exit code {self._process.exitcode})") from None
        if kind == "error":
            raise value
        return value

    def __exit__(self, *exc: object) -> None:
        if self._process is not None:
            if self._process.is_alive():  # result unread (or being sent): not wanted
                self._process.terminate()
            self._process.join()
            self._connection.close()
