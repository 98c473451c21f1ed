"""MCA_FILT, the filter-based MCA (thesis ch. 3, Fig. 3.8), and workspace supervision.

The filter sections (``sections``), tilt coordination (``tilt``), pre-positioning
(``prepositioning``), the supervision that keeps commands inside the limits
(``supervision``, ch. 3.7.1), the configuration (``config``) and the MCA (``mca``). May import
``mca_runtime.mca``, ``vestibular``, ``simulator``, ``motion``, ``exceptions`` and
``protocols``; not ``mpc`` or ``offline``.
"""
