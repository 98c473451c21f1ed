"""MCA_OFF, the full-horizon optimal trajectory solved offline (thesis ch. 4, appendix C).

The optimal control problem (``ocp``, eq. 4.1-4.9) with the exact derivatives of the kinematics
(``forward_diff``), its interior-point solver (``ipm``) and the MCA that plays the solution back
(``mca``). May import ``mca_runtime.mca``, ``simulator``, ``process_tuning``, ``motion``,
``exceptions`` and ``protocols``; not ``filter`` or ``mpc``.
"""
