"""Synthetic participants for demos and tests, always flagged as synthetic.

A planted rating model that generates CR, PR and SPR (``participant``) and the console input
of a synthetic session (``leader``). May import ``study.console``, ``store``, ``protocol``,
``exceptions``, ``ratings``, ``mca_runtime`` and ``protocols``.
"""
