"""MCA_HYB, the hybrid MCA (thesis ch. 8.4, Fig. 8.5): MCA_OFF's trajectory in a live drive.

The reference database built offline (``reference_db``), position matching (``position_matching``,
eq. 8.4-8.6), event-based pre-positioning (``event_prepositioning``) and the MCA (``mca``), which
falls back on MCA_FILT. May import ``mca_runtime.filter``, ``offline``, ``manoeuvres`` and
everything below them.
"""
