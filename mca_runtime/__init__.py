"""mca_runtime: the simulator and the motion cueing. Knows nothing of studies or ratings.

Subpackages, each above the ones it may import (``lint-imports`` checks it)::

    cli                                   the manoeuvre, sim and mca commands
    realtime | emulator | hybrid | sweep  100 Hz runner and bench; emulated simulator; MCA_HYB;
                                          tuning sweeps on Dask
    filter | mpc | offline                MCA_FILT, MCA_MPC/MCA_OPT, MCA_OFF (independent)
    link | manoeuvres | cue_targets       the simulator link (UDP); courses and recorded drives;
                                          tuning/evaluation drive sets and preset targets
    mca | cue_scores                      the interface every MCA implements, its registry;
                                          the six-channel scores of a run
    vestibular | simulator | process_tuning
    motion                                the motion containers every part shares
    exceptions

The public API is by module (``from mca_runtime.motion import VehicleMotion``).
"""
