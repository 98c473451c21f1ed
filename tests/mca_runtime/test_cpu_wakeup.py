import os
import struct
from pathlib import Path

import pytest

from mca_runtime.cpu_wakeup import cpu_wakeup_latency
from mca_runtime.exceptions import McaConfigError


def holders(path: str) -> int:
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
