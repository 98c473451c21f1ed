"""Vestibular perception models: semicircular canals and otoliths (thesis ch. 2.7, 5.3.2).

The transfer functions (eq. 2.48, 2.52) and their thresholds (eq. 2.53) in ``models``, their
state space and exact discretisation in ``dynamics``. May import ``mca_runtime.motion`` and
``exceptions``.
"""
