"""Regenerate the golden recording of the current format (only when it changes, on purpose).

PYTHONPATH=. .venv/bin/python tests/ratings/recording/golden/make_golden.py

Each format version keeps its golden file: ``trial-format1.mcap`` was written by the format-1
recorder (every topic JSON) and stays as it is; this script writes ``trial-format2.mcap`` with
today's recorder. Both hold the same trial (``trial_messages(1.2, seed=11)``, exactly rounded
values: the same bits on every CPU).
"""

from pathlib import Path

from ratings.recording.metadata import Attachment, TrialMetadata
from ratings.recording.recorder import Recorder
from tests.ratings.trial_data import CALIBRATION, trial_messages

GOLDEN_FORMAT_1 = Path(__file__).with_name("trial-format1.mcap")
GOLDEN = Path(__file__).with_name("trial-format2.mcap")
METADATA = TrialMetadata(
    study="golden",
    participant="G01",
    session=1,
    trial_index=1,
    condition="filt",
    blinded_code="K",
    repetition=1,
    protocol_sha256="0" * 64,
    simulator_sha256="1" * 64,
    software_version="cuelab 0.1.0",
    wall_clock_start="2025-01-01T00:00:00+00:00",
    synthetic=True,
)
PROTOCOL = Attachment("protocol.toml", "application/toml", b"[study]\nid = 'golden'\n")

if __name__ == "__main__":
    GOLDEN.unlink(missing_ok=True)
    with Recorder(GOLDEN, METADATA, attachments=[PROTOCOL], knob_calibration=CALIBRATION) as rec:
        for topic, message in trial_messages(1.2, seed=11):
            rec.write(topic, message)
    print(GOLDEN, GOLDEN.stat().st_size, "bytes")
