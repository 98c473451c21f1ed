"""Byte layouts of the MCAP records that the scanner and the index locator read directly.

From the MCAP specification (all integers little-endian): every record is an opcode byte and
a u64 length, then its fields.
"""

from __future__ import annotations

import struct

__all__ = ["CHUNK_HEAD", "INDEX_HEAD", "MESSAGE_FIXED", "MESSAGE_HEAD", "RECORD"]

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
