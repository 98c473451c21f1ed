"""Locating the chunks' messages through their message indexes, all chunks at once (numpy).

A chunk's message index records give the offset of every message record in the
decompressed chunk. :func:`locate_messages` checks each offset against the record found
there — the MESSAGE opcode, a record length that stays inside the chunk, no overlap with
the previous message, the indexed channel and log time — and reads the message's fields.
The entries of all index records are read with one gather from the file
(:func:`index_entries`), the record heads of all chunks with one gather from the joined
decompressed chunks (:func:`ratings.recording._layout.records_at`), and checked column by
column: no loop over messages or chunks in Python (300-600 chunks per 5-minute trial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mcap.opcode import Opcode

from ratings.recording._layout import MESSAGE_FIXED, MESSAGE_RECORD, records_at

__all__ = ["Located", "index_entries", "locate_messages"]

_ENTRY = np.dtype([("log", "<u8"), ("offset", "<u8")])
"""One message index entry: log time [ns], offset of the message record in the chunk."""
_LONGEST = 2**62  # record lengths are compared after clipping to this (no int64 overflow)


def index_entries(data: np.ndarray, positions: np.ndarray,
                  counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Read the entries of message index records.

    Parameters
    ----------
    data : numpy.ndarray
        uint8, the file.
    positions, counts : numpy.ndarray
        int64 per index record: file offset of its entries and their number (16 bytes each,
        inside the file).

    Returns
    -------
    offset, log : numpy.ndarray
        int64 per entry, record after record: the message record's offset in its chunk and
        its log time [ns] (u64 values above 2**63 - 1 wrap to negative numbers).
    """
    total = int(counts.sum())
    first = np.repeat(positions - 16 * (np.cumsum(counts) - counts), counts)
    entries = records_at(data, first + 16 * np.arange(total, dtype=np.int64), _ENTRY)
    return entries["offset"].astype(np.int64), entries["log"].astype(np.int64)


@dataclass(frozen=True)
class Located:
    """What :func:`locate_messages` found.

    Attributes
    ----------
    rows : numpy.ndarray
        (N, 6) int64, the messages of the chunks that match their index, chunk by chunk in
        offset order: channel, sequence, log time, chunk position (in the arguments),
        data start and record end (offsets in the chunk).
    bad : numpy.ndarray
        bool per chunk: an entry does not match the chunk, or it has none.
    holes : numpy.ndarray
        (H, 3) int64, byte ranges (chunk position, start, stop) of the chunks that match
        which lie between indexed messages (schemas, channels, unindexed messages) or after
        the last one.
    """

    rows: np.ndarray
    bad: np.ndarray
    holes: np.ndarray


def locate_messages(arena: np.ndarray, starts: np.ndarray, sizes: np.ndarray,
                    chunk: np.ndarray, offset: np.ndarray, channel: np.ndarray,
                    log: np.ndarray) -> Located:
    """Check the indexed messages of all chunks against the records they point at.

    Parameters
    ----------
    arena : numpy.ndarray
        uint8, the decompressed chunks one after the other.
    starts, sizes : numpy.ndarray
        int64 per chunk: where it starts in ``arena``, its size [bytes].
    chunk, offset, channel, log : numpy.ndarray
        int64 per index entry: its chunk (position in ``starts``), the record offset in the
        chunk, the channel id and the log time [ns], in any order.

    Returns
    -------
    Located
    """
    n_chunks = len(starts)
    inside = (offset >= 0) & (offset <= sizes[chunk] - MESSAGE_FIXED)
    key = (chunk << 32) | np.where(inside & (offset < 2**32), offset, 0)
    order = np.argsort(key, kind="stable")
    c, o, ch, lg, ok = chunk[order], offset[order], channel[order], log[order], inside[order]
    heads = records_at(arena, np.where(ok, starts[c] + o, 0), MESSAGE_RECORD)
    length = np.minimum(heads["length"], _LONGEST).astype(np.int64)
    end = o + 9 + length
    ok &= ((heads["op"] == Opcode.MESSAGE) & (length >= MESSAGE_FIXED - 9)
           & (end <= sizes[c]) & (heads["channel"] == ch) & (heads["log"].astype(np.int64) == lg))
    first = np.r_[True, c[1:] != c[:-1]] if len(c) else np.zeros(0, bool)
    ok[1:] &= first[1:] | (o[1:] >= end[:-1])  # no overlap with the message before
    bad = np.ones(n_chunks, bool)
    bad[c] = False
    bad[c[~ok]] = True
    sequence = heads["sequence"]
    if bad.any():
        keep = ~bad[c]
        c, o, ch, lg, end, first, sequence = (x[keep] for x in (c, o, ch, lg, end, first,
                                                                 sequence))
    rows = np.empty((len(c), 6), np.int64)
    for k, column in enumerate((ch, sequence, lg, c, o + MESSAGE_FIXED, end)):
        rows[:, k] = column
    before = np.r_[0, end[:-1]] if len(end) else end
    before[first] = 0
    last = np.r_[first[1:], True] if len(c) else first
    gaps = np.flatnonzero(o > before)
    tails = np.flatnonzero(last & (end < sizes[c]))
    holes = np.concatenate([np.column_stack([c[gaps], before[gaps], o[gaps]]),
                            np.column_stack([c[tails], end[tails], sizes[c[tails]]])])
    holes = holes[np.lexsort((holes[:, 1], holes[:, 0]))] if len(holes) else holes
    return Located(rows, bad, holes.astype(np.int64).reshape(-1, 3))
