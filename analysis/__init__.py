"""analysis: tidy data, OMI metrics, reliability, validity, tests, rating models, the report.

Layers, each above the ones it may import (``lint-imports`` checks it)::

    cli, report, study_analysis, planted, rating_fits,
    omi_report | condition_tests | reliability | validity, _measures,
    data (the study as tidy frames), stats | rating_model | omi | _background,
    _stats (private: behind the public ``analysis.stats``), exceptions

Everything may import ``study``, ``ratings`` and ``mca_runtime``. The public API is by
module; ``analysis.stats`` is the stable statistics API of DESIGN.md.
"""
