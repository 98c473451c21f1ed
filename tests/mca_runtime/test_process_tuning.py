import gc
import os
import struct
import sys
from pathlib import Path

import pytest

import mca_runtime.process_tuning
from mca_runtime.exceptions import McaConfigError
from mca_runtime.process_tuning import (
    cpu_wakeup_latency,
    frozen_gc,
    paused_gc,
    request_refusal,
    switch_interval,
)


def stand_in_device(monkeypatch: pytest.MonkeyPatch, folder: Path) -> Path:
    """A writable file put in place of /dev/cpu_dma_latency (no root needed)."""
    device = folder / "cpu_dma_latency"
    device.write_bytes(b"")
    monkeypatch.setattr(mca_runtime.process_tuning, "QOS_DEVICE", str(device))
    return device


def holders(path: str | Path) -> int:
    """File descriptors of this process open on ``path``."""
    fds = Path("/proc/self/fd")
    return sum(1 for fd in fds.iterdir() if os.path.realpath(fd) == os.path.realpath(path))


def test_the_request_is_written_as_a_native_s32_and_held_only_inside_the_block(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with cpu_wakeup_latency(25, str(device)):
        assert holders(str(device)) == 1
        assert device.read_bytes() == struct.pack("=i", 25)
    assert holders(str(device)) == 0


def test_no_limit_touches_nothing(tmp_path):
    device = tmp_path / "absent"
    with cpu_wakeup_latency(None, str(device)):
        pass
    assert not device.exists()


@pytest.mark.parametrize(("limit", "where", "message"), [
    (-5, "x", "must be >= 0"),
    (0, "absent", "does not exist"),
    (0, "", r"cannot open .* for writing \(Is a directory"),
])
def test_bad_requests_are_clear_errors(tmp_path, limit, where, message):
    device = str(tmp_path / where)
    with pytest.raises(McaConfigError, match=message), cpu_wakeup_latency(limit, device):
        pass


def test_the_default_device_is_looked_up_when_the_request_is_made(tmp_path, monkeypatch):
    device = stand_in_device(monkeypatch, tmp_path)
    assert request_refusal() is None
    with cpu_wakeup_latency(0):
        assert holders(device) == 1
    assert device.read_bytes() == struct.pack("=i", 0) and holders(device) == 0


def test_a_missing_device_is_refused_with_its_path(tmp_path):
    absent = tmp_path / "absent"
    assert request_refusal(str(absent)) == f"{absent} does not exist (a Linux PM QoS file)"




@pytest.fixture
def gc_state():
    before = gc.isenabled()
    yield
    if before:
        gc.enable()
    else:
        gc.disable()


def test_collection_is_paused_inside_and_the_previous_setting_restored(gc_state):
    gc.enable()
    with paused_gc():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(KeyError), paused_gc():  # restored on an exception too
        raise KeyError("x")
    assert gc.isenabled()
    gc.disable()
    with paused_gc():
        assert not gc.isenabled()
    assert not gc.isenabled()  # a collector switched off before stays off


def test_explicit_collections_still_work_inside(gc_state):
    class Node:
        pass

    with paused_gc():
        a, b = Node(), Node()
        a.other, b.other = b, a  # a reference cycle only the collector frees
        del a, b
        assert gc.collect() >= 2


def test_frozen_gc_moves_existing_objects_out_of_reach_and_back():
    before = gc.get_freeze_count()
    with frozen_gc():
        assert gc.get_freeze_count() > before
    assert gc.get_freeze_count() == before


def test_switch_interval_is_held_for_the_block_and_restored():
    previous = sys.getswitchinterval()
    with switch_interval(previous / 4 + 1e-4):
        assert sys.getswitchinterval() == pytest.approx(previous / 4 + 1e-4)
    assert sys.getswitchinterval() == previous
