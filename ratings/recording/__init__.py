"""The MCAP trial recording: format, crash-safe recorder, damage-tolerant reader.

The format (``topics``, ``messages``, ``metadata``, ``samples``, ``corrections``;
docs/recording.md), writing (``recorder``, ``run_recording``, ``_writer``), reading
(``reader`` with ``trial_recording``, the scanner ``_scan``/``_index``/``_layout``, the
decoders ``_decode``/``_numeric_json``, the checks ``_checks``, ``_handover`` between
processes). May import ``ratings.scale``, ``exceptions`` and ``mca_runtime``.
"""
