"""Vehicle motion to cue: generated courses, recorded drives, driver variants, the catalogue.

A course (TOML) becomes a road (``course``, ``course_file``, ``geometry``) and the motion at
the driver's head (``generator``); recorded drives come from CSV (``drive_csv``) or a
smartphone log (``smartphone_drive``); ``driver_variants`` makes ``NAME@K``; ``catalogue``
finds them by name; ``consistency`` checks a motion's physics. May import
``mca_runtime.simulator``, ``motion``, ``exceptions`` and ``protocols``.
"""
