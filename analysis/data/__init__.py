"""A study folder as tidy pandas frames: the input of every study-level analysis.

``load`` is the entry; ``reading`` reads the recordings (``trial_data``, through the
content-keyed ``trial_cache``), ``study_ratings`` the PR and SPR, ``resample`` brings 100 Hz
to the 5 Hz rating grid. May import ``analysis.omi``, ``rating_model``, ``stats``,
``exceptions``, ``study``, ``ratings`` and ``mca_runtime``.
"""
