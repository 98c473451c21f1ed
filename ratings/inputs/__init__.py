"""Rating inputs: the continuous-rating knob (CR) and the leader's PR and SPR entries.

``knob`` samples a knob source at 100 Hz (UDP, keyboard, synthetic) through the calibration
of :mod:`ratings.scale`; ``leader_ratings`` validates PR and SPR (with corrections) and builds
their messages. May import ``ratings.recording``, ``scale``, ``exceptions`` and
``mca_runtime``.
"""
