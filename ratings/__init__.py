"""ratings: rating inputs, the MCAP trial recording, replay. Knows nothing of studies.

Subpackages, each above the ones it may import (``lint-imports`` checks it)::

    cli         mca run, recording check, replay
    replay      rated trials in Rerun
    inputs      the CR knob and its sources; PR and SPR entered by the leader
    recording   the recording format, the crash-safe recorder, the reader
    scale       the rating scale, the knob calibration, the 5 Hz rating grid
    exceptions

Everything may import ``mca_runtime``. The public API is by module
(``from ratings.recording.recorder import Recorder``).
"""
