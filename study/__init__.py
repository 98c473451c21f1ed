"""study: protocols, participants, sessions, their SQLite store, the leader's console.

Subpackages, each above the ones it may import (``lint-imports`` checks it)::

    cli         study, participant and session commands
    session     running a participant's session against the simulator
    synthetic   synthetic participants (flagged as such everywhere) and their scripted leader
    console     the experiment leader's console
    store       the study folder, study.db and its state machines
    protocol    study protocols, randomization, session plans, inclusion rules
    exceptions

Everything may import ``ratings`` and ``mca_runtime``. The public API is by module.
"""
