"""What one drive of a session needs: the study, the trial, the link, the console, the motion.

:func:`study.session.trial.run_trial` drives with it; :class:`study.session._drive.Drive`
records what happens during the drive under it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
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
        The attempt: planned until the simulator acknowledged the start, then ``running`` in
        the store (:func:`study.session.trial.run_trial` starts it).
    position, total : int
        Where it is in the plan (for the console).
    vehicle : VehicleMotion
        The manoeuvre the simulator plays (length, section names).
    definition : SimulatorDefinition
    bridge : Bridge or None
        Fast sessions: the session's open link (lockstep, in this process). None in real
        time: the drive process opens its own end of the link with ``link``.
    link : BridgeConfig or None
        Real time: the settings of the drive process's link.
    console : Console
    entered_by : str
        Provenance of typed ratings (``leader``, ``leader:NAME``, ``synthetic``).
    synthetic : bool
        The participant is synthetic (flag of the recording).
    fast : bool
        Fast synthetic session: the simulator runs in lockstep, nothing waits for the wall clock.
    knob_source : KnobSource or None
        The CR knob sampled in this process (a synthetic participant's); None: the value each
        sample brings — the one the real-time drive process read from ``drive_knob``, or the one
        the driving simulation forwarded.
    drive_knob : callable or None
        Real time: ``drive_knob(t) -> raw`` the drive process reads at every vehicle state (a
        knob device's value in shared memory); None: the forwarded value.
    knob_events : object or None
        Has ``take_events()``: what happened to the knob's input (gaps, refused datagrams).
    rater : SyntheticTrial or None
        The synthetic participant of this drive.
    prepared : PreparedMotion or None
        Open loop: the motion to play.
    mca : StreamingMca or None
        Closed loop: the live MCA.
    progress : callable or None
        ``progress(total, desc)`` returns an object with ``update(n)`` and ``close()`` (tqdm).
    lockstep_block : int
        Fast open loop: samples per datagram (1: one at a time).
    drive_priority : str
        Real time: the priority the drive process got (recorded in the metadata).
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
    bridge: Bridge | None
    console: Console
    entered_by: str
    synthetic: bool
    fast: bool
    link: BridgeConfig | None = None
    knob_source: KnobSource | None = None
    drive_knob: Callable[[float], float | None] | None = None
    knob_events: Any = None
    rater: SyntheticTrial | None = None
    prepared: PreparedMotion | None = None
    mca: StreamingMca | None = None
    progress: Callable[[int, str], Any] | None = None
    lockstep_block: int = 100
    cpu_latency_us: int | None = None
    drive_priority: str = ""
