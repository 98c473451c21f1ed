"""cuelab: the application shell — the ``cuelab`` command line and the end-to-end demo.

The science lives in the packages below it (dependencies point downwards only)::

    cuelab (CLI, demo) → analysis → study → ratings → mca_runtime
"""
