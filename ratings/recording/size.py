"""How many bytes a trial recording needs at most: the estimate behind a free-space check.

Every message of the fixed-layout topics has the size of its CDR layout
(:mod:`ratings.recording.cdr`); MCAP adds a message record header and a message-index entry
to each. The estimate counts them uncompressed (the recorder's zstd chunks are smaller), and
bounds the JSON topics from above, so a disk with this much free space does not fill during
the drive.
"""

from __future__ import annotations

from ratings.recording.cdr import cdr_layout
from ratings.recording.topics import ACTUATORS, COMMAND, CONTINUOUS, CUES, VEHICLE

__all__ = ["estimated_trial_bytes"]

MESSAGE_OVERHEAD = 31 + 16
"""MCAP message record header (opcode, length, channel, sequence, two times) plus its entry
in the chunk's message index [bytes]."""

DIAGNOSTICS_BYTES = 512
"""Upper bound of one JSON ``/mca/diagnostics`` message [bytes] (measured: MCA_MPC 292 on
average, 321 at most on double-lane-change; MCA_FILT 231)."""

FIXED_BYTES = 1 << 20
"""Metadata, attachments, events, section and post-hoc ratings, summary section [bytes]."""


def estimated_trial_bytes(samples: int, *, continuous: bool, diagnostics: bool) -> int:
    """Return an upper bound of a trial recording's size [bytes].

    Parameters
    ----------
    samples : int
        Vehicle states of the drive (100 per second).
    continuous : bool
        The trial records the continuous rating (``/rating/continuous``).
    diagnostics : bool
        The trial records ``/mca/diagnostics`` (closed loop).
    """
    topics = [VEHICLE, COMMAND, CUES, ACTUATORS] + ([CONTINUOUS] if continuous else [])
    per_sample = sum(cdr_layout(topic).size + MESSAGE_OVERHEAD for topic in topics)
    if diagnostics:
        per_sample += DIAGNOSTICS_BYTES + MESSAGE_OVERHEAD
    return samples * per_sample + FIXED_BYTES
