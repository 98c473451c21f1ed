"""MCA_MPC and MCA_OPT, the model predictive MCAs (thesis ch. 5, 6, 7; appendix D).

The linearised prediction model (``model``, ch. 5.3-5.5), the objective weights (``weights``,
eq. 5.37-5.40), the condensed QP (``qp``), the solver backends DAQP and OSQP (``backends``),
the configuration (``config``) and the MCA (``mca``). May import ``mca_runtime.mca``,
``vestibular``, ``simulator``, ``motion``, ``exceptions`` and ``protocols``; not ``filter`` or
``offline``.
"""
