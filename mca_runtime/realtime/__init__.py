"""The 100 Hz real-time loop that drives a live MCA, and its benchmark.

``runner`` steps an MCA on a 10 ms clock with the deadline fallback (thesis ch. 7.2.2);
``bench`` times an MCA over a whole manoeuvre (``cuelab mca bench``). May import
``mca_runtime.mca``, ``simulator``, ``process_tuning``, ``motion`` and ``exceptions``.
"""
