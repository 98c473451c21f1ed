import os
import struct
from pathlib import Path

import pytest

import mca_runtime.cpu_wakeup
from mca_runtime.cpu_wakeup import cpu_wakeup_latency, request_refusal
from mca_runtime.exceptions import McaConfigError


def stand_in_device(monkeypatch: pytest.MonkeyPatch, folder: Path) -> Path:
    """A writable file put in place of /dev/cpu_dma_latency (no root needed)."""
    device = folder / "cpu_dma_latency"
    device.write_bytes(b"")
    monkeypatch.setattr(mca_runtime.cpu_wakeup, "QOS_DEVICE", str(device))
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
