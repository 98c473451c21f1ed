"""The session's own emulator in a child process, so that it runs on the other CPU core.

In a lockstep drive the emulator checks every command against the simulator limits
(nonlinear inverse kinematics) while the session records the sample before: in one process
the two take turns holding the interpreter lock, in two processes they overlap
(``benchmarks/session_bench.py`` measures both). The child is forked (it inherits the
manoeuvre loader, which need not be picklable) and stops when asked, or when the session
process dies — also by kill -9 — so it never outlives it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
from collections.abc import Callable

from mca_runtime.emulator.config import EmulatorConfig, EmulatorSummary
from mca_runtime.emulator.server import Emulator
from mca_runtime.motion import VehicleMotion
from mca_runtime.simulator.definition import SimulatorDefinition
from study.exceptions import SessionError

__all__ = ["EmulatorProcess"]

_WATCH_S = 0.2  # [s] how often the child checks for a stop request and for its parent
_START_S = 30.0  # [s] longest wait for the child to report its port


def _serve(config: EmulatorConfig, definition: SimulatorDefinition,
           load: Callable[[str], VehicleMotion], conn) -> None:
    parent = os.getppid()
    emulator = Emulator(config, definition, load_scenario=load).open()
    conn.send(emulator.port)
    serving = threading.Thread(target=emulator.serve, name="emulator", daemon=True)
    serving.start()
    while serving.is_alive() and not conn.poll(_WATCH_S) and os.getppid() == parent:
        pass
    emulator.request_stop()
    serving.join()
    emulator.close()
    with contextlib.suppress(OSError):  # the parent is gone: nobody wants the summary
        conn.send(emulator.summary())


class EmulatorProcess:
    """An :class:`~mca_runtime.emulator.server.Emulator` served by a forked child process.

    Parameters
    ----------
    config : EmulatorConfig
    definition : SimulatorDefinition
    load : callable
        ``load(name) -> VehicleMotion`` for the scenario named by START.
    """

    def __init__(self, config: EmulatorConfig, definition: SimulatorDefinition,
                 load: Callable[[str], VehicleMotion]) -> None:
        context = multiprocessing.get_context("fork")
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(config, definition, load, child),
                                        name="cuelab-emulator", daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(_START_S):
            self.stop()
            raise SessionError(f"the emulator process did not start within {_START_S:.0f} s")
        self.port: int = self._conn.recv()
        """UDP port the emulator listens on (127.0.0.1)."""

    def stop(self) -> EmulatorSummary | None:
        """Ask the child to stop, wait for it and return its summary.

        The child is terminated if it does not stop within 5 s; the summary is None then.
        """
        summary = None
        if self._process.is_alive():
            with contextlib.suppress(OSError):  # the child is gone already
                self._conn.send("stop")
            if self._conn.poll(5.0):
                with contextlib.suppress(EOFError, OSError):
                    summary = self._conn.recv()
            self._process.join(5.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join()
        self._conn.close()
        return summary
