"""Running a participant's session: plan, drives, ratings, breaks — against the simulator.

``runner`` runs what is left of a participant's plan (and resumes it after any interruption);
``trial`` runs one drive with its ``context`` and live state (``_drive``); ``motions``
prepares the open-loop motions; ``emulator_process`` serves the session's own emulator;
``batch`` runs several synthetic sessions in worker processes. May import everything of
``study`` below it, ``ratings`` and ``mca_runtime``.
"""
