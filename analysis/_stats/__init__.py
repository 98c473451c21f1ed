"""The implementation behind :mod:`analysis.stats` (import that, not these modules).

Reliability, paired tests, repeated measures with sphericity, correlation and descriptives,
their input coercion and result records. May import ``analysis.exceptions`` only.
"""
