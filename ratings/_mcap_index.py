"""Locating a chunk's messages through its message index, compiled (numba).

A chunk's message index records give the offset of every message record in the
decompressed chunk. :func:`locate_messages` checks each offset against the record found
there — the MESSAGE opcode, a record length that stays inside the chunk, no overlap with
the previous message, the indexed channel and log time — and reads the message's fields.
One loop over the chunk's ~600 messages instead of a dozen numpy passes over them: 2 µs
instead of 70 µs per chunk (``benchmarks/reader_bench.py``; 300 chunks per 5-min trial).
"""

from __future__ import annotations

import numba
import numpy as np
from mcap.opcode import Opcode

from ratings._mcap_scan import _MESSAGE_FIXED

__all__ = ["locate_messages"]

_MESSAGE = int(Opcode.MESSAGE)


@numba.njit(cache=True, inline="always")
def _little_endian(data, p, size):
    """Unsigned little-endian integer of ``size`` bytes at ``data[p:]``, as int64 bits."""
    value = np.uint64(0)
    for i in range(size):
        value |= np.uint64(data[p + i]) << np.uint64(8 * i)
    return np.int64(value)


@numba.njit(cache=True, nogil=True)
def locate_messages(records, offset, channel, log, rows):
    """Check the indexed messages of a chunk and fill their rows; False if any does not match.

    Parameters
    ----------
    records : numpy.ndarray
        uint8, the decompressed chunk.
    offset, channel, log : numpy.ndarray
        int64 index entries sorted by offset: record offset, channel id, log time [ns].
    rows : numpy.ndarray
        (N, 6) int64, filled with channel, sequence, log time, 0, data start, record end.
    """
    size = records.shape[0]
    previous_end = 0
    for k in range(offset.shape[0]):
        start = offset[k]
        if start < previous_end or start > size - _MESSAGE_FIXED:  # (no overflow near 2**63)
            return False
        if records[start] != _MESSAGE:
            return False
        length = _little_endian(records, start + 1, 8)
        if length < _MESSAGE_FIXED - 9 or length > size - start - 9:
            return False
        if _little_endian(records, start + 9, 2) != channel[k]:
            return False
        if _little_endian(records, start + 15, 8) != log[k]:
            return False
        end = start + 9 + length
        rows[k, 0] = channel[k]
        rows[k, 1] = _little_endian(records, start + 11, 4)
        rows[k, 2] = log[k]
        rows[k, 3] = 0
        rows[k, 4] = start + _MESSAGE_FIXED
        rows[k, 5] = end
        previous_end = end
    return True
