"""Tuning sweeps of MCA parameters over drives, on a Dask cluster (``cuelab mca sweep``).

Modules, each above the ones it may import::

    run          the sweep: cache, Dask client (LocalCluster or --scheduler), tables, plot
    pareto       the Pareto front of the points and its plot
    evaluate     one point on one drive: the MCA run and its scores, as one table row
    spec         the sweep specification (TOML): MCA, drives, fixed, grid or random parameters
"""
