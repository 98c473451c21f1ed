"""Byte layouts of the MCAP records that the scanner and the index locator read directly.

From the MCAP specification (all integers little-endian): every record is an opcode byte and
a u64 length, then its fields. :func:`records_at` reads many fixed-layout records at once.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = [
    "CHUNK_HEAD",
    "INDEX_HEAD",
    "MESSAGE_FIXED",
    "MESSAGE_HEAD",
    "MESSAGE_RECORD",
    "RECORD",
    "records_at",
]

RECORD = struct.Struct("<BQ")
"""Opcode and record length."""
CHUNK_HEAD = struct.Struct("<QQQII")
"""Chunk: message start and end time, uncompressed size, CRC, length of the compression name."""
MESSAGE_HEAD = struct.Struct("<HIQQ")
"""Message: channel, sequence, log time, publish time."""
INDEX_HEAD = struct.Struct("<HI")
"""Message index: channel, byte length of the entries."""
MESSAGE_FIXED = RECORD.size + MESSAGE_HEAD.size
"""Opcode + length + the fixed message fields: 31 bytes before a message's data."""
MESSAGE_RECORD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"),
                           ("sequence", "<u4"), ("log", "<u8"), ("publish", "<u8")])
"""The first :data:`MESSAGE_FIXED` bytes of a message record, as a numpy structured dtype."""


def records_at(buffer: np.ndarray, positions: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Return the records of ``dtype`` that start at ``positions`` in ``buffer`` (a copy).

    One numpy gather over a view of ``buffer`` with a record at every byte offset (stride 1),
    so the records need no alignment; gathered as plain bytes (one copy per record, 3x faster
    than numpy's field-by-field copy of a structured dtype), then viewed as ``dtype``. Every
    position must leave room for a whole record.

    Parameters
    ----------
    buffer : numpy.ndarray
        uint8.
    positions : numpy.ndarray
        int64 byte offsets.
    dtype : numpy.dtype
        The record layout (packed: its itemsize is the record's size).
    """
    if len(buffer) < dtype.itemsize:
        if len(positions):
            raise ValueError(f"{len(buffer)} bytes hold no {dtype.itemsize}-byte record")
        return np.zeros(0, dtype)
    raw = np.dtype((np.void, dtype.itemsize))
    every_byte = np.ndarray((len(buffer) - dtype.itemsize + 1,), raw, buffer, 0, (1,))
    return every_byte[positions].view(dtype)
