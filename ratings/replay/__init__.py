"""Replay of rated trials in Rerun: the 3-D platform, the cues, the ratings, the events.

``rerun`` is the public entry (one recording, one blueprint, trials side by side) over
``trial`` (the entities of one trial), ``signals``, ``scene`` and ``text``. May import
``ratings.inputs``, ``recording``, ``scale``, ``exceptions`` and ``mca_runtime``.
"""
