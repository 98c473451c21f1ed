"""The session's own emulator in a child process hands its summary back when it stops."""

from __future__ import annotations

import socket
import time

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.simulator.definition import load_simulator
from study.session.emulator_process import EmulatorProcess
from tests.study.session_helpers import short_manoeuvre


def test_the_summary_of_the_child_comes_back_with_its_counts():
    process = EmulatorProcess(EmulatorConfig(), load_simulator("dim"), short_manoeuvre)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for _ in range(3):
            sender.sendto(b"not a cuelab datagram", ("127.0.0.1", process.port))
    time.sleep(0.3)  # the child reads them
    summary = process.stop()
    assert summary is not None and summary.runs == 0
    assert sum(summary.bad_datagrams.values()) == 3
