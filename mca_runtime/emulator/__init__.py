"""An emulated motion simulator and driving simulation on 127.0.0.1 (``cuelab sim emulate``).

The server end of the simulator link (``server``), its settings and summary (``config``) and
the motion system that follows commands within the limits (``motion_system``). May import
``mca_runtime.link``, ``manoeuvres``, ``simulator``, ``motion`` and ``exceptions``.
"""
