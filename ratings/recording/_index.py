"""Locating the chunks' messages through their message indexes, compiled (numba).

A chunk's message index records give the offset of every message record in the
decompressed chunk. :func:`locate_messages` checks each offset against the record found
there — the MESSAGE opcode, a record length that stays inside the chunk, no overlap with
the previous message, the indexed channel and log time — and reads the message's fields.
One loop over the messages of all chunks of a file (joined in one array), instead of a
dozen numpy passes per chunk (70 µs each; 300-600 chunks per 5-min trial).
"""

from __future__ import annotations

import numba
import numpy as np
from mcap.opcode import Opcode

from ratings.recording._layout import MESSAGE_FIXED

__all__ = ["gather_entries", "locate_messages"]

_MESSAGE = int(Opcode.MESSAGE)


@numba.njit(cache=True, inline="always")
def _little_endian(data, p, size):
    """Unsigned little-endian integer of ``size`` bytes at ``data[p:]``, as int64 bits."""
    value = np.uint64(0)
    for i in range(size):
        value |= np.uint64(data[p + i]) << np.uint64(8 * i)
    return np.int64(value)


@numba.njit(cache=True, nogil=True)
def gather_entries(data, positions, counts, offset, log):
    """Read the (log time, offset) entries of message index records into two arrays.

    Parameters
    ----------
    data : numpy.ndarray
        uint8, the file.
    positions, counts : numpy.ndarray
        int64 per index record: file offset of its entries and their number (16 bytes each).
    offset, log : numpy.ndarray
        int64, ``counts.sum()`` each: filled with the entries' record offsets and log times
        [ns], record after record (u64 values above 2**63 - 1 wrap to negative numbers).
    """
    k = 0
    for r in range(positions.shape[0]):
        p = positions[r]
        for _ in range(counts[r]):
            log[k] = _little_endian(data, p, 8)
            offset[k] = _little_endian(data, p + 8, 8)
            p += 16
            k += 1


@numba.njit(cache=True, nogil=True)
def locate_messages(arena, starts, sizes, numbers, first, offset, channel, log, rows, bad,
                    holes):
    """Check the indexed messages of all chunks and fill their rows; flag chunks that fail.

    Parameters
    ----------
    arena : numpy.ndarray
        uint8, the decompressed chunks one after the other.
    starts, sizes, numbers : numpy.ndarray
        int64 per chunk: where it starts in ``arena``, its size [bytes], its segment number.
    first : numpy.ndarray
        int64, one more than chunks: the entries of chunk c are ``first[c]:first[c + 1]``.
    offset, channel, log : numpy.ndarray
        int64 per index entry: the record offset in its chunk, the channel id and the log
        time [ns] (in any order within a chunk; sorted by offset here).
    rows : numpy.ndarray
        (N, 6) int64, filled chunk by chunk in offset order with channel, sequence, log time,
        segment number, data start and record end (offsets in the chunk).
    bad : numpy.ndarray
        bool per chunk, set where an entry does not match the chunk, or it has none (its
        rows are then meaningless).
    holes : numpy.ndarray
        (N + chunks, 3) int64, filled with the byte ranges (chunk, start, stop) of the chunks
        that match which lie between indexed messages (schemas, channels, unindexed
        messages) or after the last one.

    Returns
    -------
    int
        The number of holes.
    """
    n_holes = 0
    for c in range(starts.shape[0]):
        a, b = first[c], first[c + 1]
        if a == b:
            bad[c] = True
            continue
        order = np.argsort(offset[a:b], kind="mergesort")
        size, base, mark = sizes[c], starts[c], n_holes
        previous_end = 0
        for j in range(b - a):
            k = a + order[j]
            start = offset[k]
            if start < previous_end or start > size - MESSAGE_FIXED:  # (no overflow near 2**63)
                bad[c] = True
                break
            at = base + start
            length = _little_endian(arena, at + 1, 8)
            if (arena[at] != _MESSAGE or length < MESSAGE_FIXED - 9
                    or length > size - start - 9
                    or _little_endian(arena, at + 9, 2) != channel[k]
                    or _little_endian(arena, at + 15, 8) != log[k]):
                bad[c] = True
                break
            if start > previous_end:
                holes[n_holes, 0], holes[n_holes, 1], holes[n_holes, 2] = c, previous_end, start
                n_holes += 1
            end = start + 9 + length
            row = a + j
            rows[row, 0] = channel[k]
            rows[row, 1] = _little_endian(arena, at + 11, 4)
            rows[row, 2] = log[k]
            rows[row, 3] = numbers[c]
            rows[row, 4] = start + MESSAGE_FIXED
            rows[row, 5] = end
            previous_end = end
        if bad[c]:
            n_holes = mark
        elif previous_end < size:
            holes[n_holes, 0], holes[n_holes, 1], holes[n_holes, 2] = c, previous_end, size
            n_holes += 1
    return n_holes
