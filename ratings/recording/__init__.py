"""The MCAP trial recording: format, crash-safe recorder, damage-tolerant reader.

The format, both versions (``topics``, ``cdr``, ``messages``, ``metadata``, ``samples``,
``corrections``; docs/recording.md), writing (``recorder``, ``run_recording``, ``_writer``),
reading (``reader`` with ``trial_recording``, the scanner ``_scan``/``_index``/``_layout``,
the JSON decoder ``_decode`` and the CDR layouts of ``cdr``, the checks ``_checks`` and
``_summary``, ``_handover`` between processes). May import ``ratings.scale``, ``exceptions``
and ``mca_runtime``.
"""
