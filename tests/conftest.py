"""Shared pytest configuration: the 5-second rule for ``slow`` marks, reported at the end."""

from __future__ import annotations

import pytest

SLOW_S = 5.0
"""A test that takes longer than this (set-up included) must be marked ``slow``."""

_unmarked: list[tuple[str, float]] = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Collect the unmarked tests whose set-up or call took longer than :data:`SLOW_S`."""
    yield
    if call.when in ("setup", "call") and call.duration > SLOW_S and not item.get_closest_marker(
        "slow"
    ):
        _unmarked.append((item.nodeid, call.duration))


def pytest_terminal_summary(terminalreporter):
    """Name the tests that broke the 5-second rule (timings vary: this warns, it never fails)."""
    if _unmarked:
        terminalreporter.section(f"tests over {SLOW_S:.0f} s without @pytest.mark.slow")
        for nodeid, seconds in _unmarked:
            terminalreporter.line(f"{seconds:6.1f} s  {nodeid}")
