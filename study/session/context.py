"""What one drive of a session needs: the study, the trial, the link, the console, the motion.

:func:`study.session.trial.run_trial` drives with it; :class:`study.session._drive.Drive`
records what happens during the drive under it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mca_runtime.link.bridge import Bridge
from mca_runtime.mca import StreamingMca
from mca_runtime.motion import VehicleMotion
from mca_runtime.simulator.definition import SimulatorDefinition
from ratings.inputs.knob.sampler import KnobSource
from study.console.terminal import Console
from study.session.motions import PreparedMotion
from study.store.folder import Study
from study.store.records import TrialRecord
from study.synthetic.participant import SyntheticTrial

__all__ = ["TrialContext"]


@dataclass(frozen=True)
class TrialContext:
    """Everything one drive needs.

    Attributes
    ----------
    study : Study
    trial : TrialRecord
        The attempt, already ``running`` in the store.
    position, total : int
        Where it is in the plan (for the console).
    vehicle : VehicleMotion
        The manoeuvre the simulator plays (length, section names).
    definition : SimulatorDefinition
    bridge : Bridge
        Its run of the trial's manoeuvre started (``Bridge.start``), no sample taken yet.
    console : Console
    entered_by : str
        Provenance of typed ratings (``leader``, ``leader:NAME``, ``synthetic``).
    synthetic : bool
        The participant is synthetic (flag of the recording).
    fast : bool
        Fast synthetic session: the simulator runs in lockstep, nothing waits for the wall clock.
    knob_source : KnobSource or None
        The CR knob (None: the value the driving simulation forwards with each vehicle state).
    rater : SyntheticTrial or None
        The synthetic participant of this drive.
    prepared : PreparedMotion or None
        Open loop: the motion to play.
    mca : StreamingMca or None
        Closed loop: the live MCA.
    progress : callable or None
        ``progress(total, desc)`` returns an object with ``update(n)`` and ``close()`` (tqdm).
    cpu_latency_us : int or None
        CPU wake-up latency request held during the drive [µs]
        (:func:`mca_runtime.process_tuning.cpu_wakeup_latency`); None: none.
    """

    study: Study
    trial: TrialRecord
    position: int
    total: int
    vehicle: VehicleMotion
    definition: SimulatorDefinition
    bridge: Bridge
    console: Console
    entered_by: str
    synthetic: bool
    fast: bool
    knob_source: KnobSource | None = None
    rater: SyntheticTrial | None = None
    prepared: PreparedMotion | None = None
    mca: StreamingMca | None = None
    progress: Callable[[int, str], Any] | None = None
    cpu_latency_us: int | None = None
