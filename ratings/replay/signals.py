"""Signals of a replayed trial, computed from a read recording (no Rerun here).

Everything :mod:`ratings.replay.rerun` shows over time is prepared here as plain numpy arrays on
integer-nanosecond time stamps: the time line itself, vehicle and simulator cues side by side
(physical and perceived through the vestibular models of eq. 5.10), the knob's flagged
samples, the rated sections, and the actuators' use of their limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from itertools import pairwise

import numpy as np
import pandas as pd

from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.vestibular.dynamics import perceive
from mca_runtime.vestibular.models import VestibularModel
from ratings.recording.metadata import TrialMetadata

__all__ = [
    "GAP_FACTOR",
    "SectionSpan",
    "actuator_usage",
    "flag_runs",
    "pair_on_union",
    "perceived",
    "section_spans",
    "sim_time_ns",
    "wall_clock_start_ns",
]

GAP_FACTOR = 1.5
"""A spacing above this many nominal sample times is a gap (the perception filters restart)."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def sim_time_ns(t: np.ndarray) -> np.ndarray:
    """Trial times [s] as integer nanoseconds, exactly as the MCAP ``log_time`` (ties to even).

    Equals :func:`ratings.recording.topics.t_to_ns` element by element: ``np.rint`` rounds the same
    float64 product ``t * 1e9`` half to even, as Python's ``round`` does.
    """
    return np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def wall_clock_start_ns(metadata: TrialMetadata | None) -> int | None:
    """Wall-clock time of trial start [ns since the Unix epoch], None if unknown.

    From ``wall_clock_start`` (ISO 8601 with UTC offset); exact to the microsecond the
    recorder writes.
    """
    if metadata is None or not metadata.wall_clock_start:
        return None
    try:
        start = datetime.fromisoformat(metadata.wall_clock_start)
    except ValueError:
        return None
    if start.tzinfo is None:
        return None
    return (start - _EPOCH) // timedelta(microseconds=1) * 1000


def pair_on_union(
    t_a: np.ndarray, a: np.ndarray, t_b: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Put two sampled signals side by side on the union of their time stamps.

    Parameters
    ----------
    t_a, t_b : numpy.ndarray of int64, shapes (Na,), (Nb,)
        Sorted time stamps [ns] (e.g. ``/vehicle/motion`` and ``/sim/cues``).
    a, b : numpy.ndarray, shapes (Na,), (Nb,)
        The signals.

    Returns
    -------
    t : numpy.ndarray of int64, shape (M,)
        Union of the time stamps; equal to ``t_a`` when both grids are the same.
    pair : numpy.ndarray, shape (M, 2)
        ``[a, b]`` per time stamp, NaN where a signal has no sample (nothing is dropped).
    """
    if np.array_equal(t_a, t_b):
        return t_a, np.column_stack((a, b))
    t = np.union1d(t_a, t_b)
    pair = np.full((t.size, 2), np.nan)
    pair[np.searchsorted(t, t_a), 0] = a
    pair[np.searchsorted(t, t_b), 1] = b
    return t, pair


def _segments(t_ns: np.ndarray) -> tuple[float, list[slice]]:
    """Nominal sample time [s] (median spacing) and the runs of samples without a gap."""
    if t_ns.size < 2:
        return 0.01, [slice(0, t_ns.size)]
    steps = np.diff(t_ns)
    nominal = float(np.median(steps))
    breaks = np.flatnonzero(steps > GAP_FACTOR * nominal) + 1
    edges = [0, *breaks.tolist(), t_ns.size]
    return nominal / 1e9, [slice(lo, hi) for lo, hi in pairwise(edges)]


def perceived(model: VestibularModel, t_ns: np.ndarray, physical: np.ndarray) -> np.ndarray:
    """Perceived signal of a recorded one through a vestibular model (eq. 2.46-2.53, 5.10).

    :func:`mca_runtime.vestibular.dynamics.perceive` with ``start="steady"``: a trial starts
    at rest, so the otoliths are taken as adapted to gravity (not switched on at t = 0). The
    sample time is the median spacing; where the recording has a gap (a lost chunk), the
    filter restarts in steady state for the first sample after it, since its state across the
    gap is unknown.

    Parameters
    ----------
    model : VestibularModel
        ``MPC_OTOLITH`` for specific force, ``MPC_SEMICIRCULAR`` for angular velocity.
    t_ns : numpy.ndarray of int64, shape (N,)
        Sample times [ns].
    physical : numpy.ndarray, shape (N, 3)
        Specific force [m/s²] or angular velocity [rad/s].

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Perceived signal, same unit.
    """
    dt, segments = _segments(t_ns)
    out = np.empty((t_ns.size, 3))
    for segment in segments:
        out[segment] = perceive(model, physical[segment], dt, start="steady")
    return out


@dataclass(frozen=True)
class SectionSpan:
    """A rated section as driven in the trial.

    Attributes
    ----------
    section : int
        Rated-section id (1-based).
    name : str
        Its name ("" if the recording does not say).
    enter_ns : int
        Trial time of entry [ns].
    exit_ns : int
        Trial time of exit [ns] (the last sample if the trial ended inside it).
    """

    section: int
    name: str
    enter_ns: int
    exit_ns: int


def _event_names(events: pd.DataFrame) -> dict[int, str]:
    names: dict[int, str] = {}
    if len(events):
        for kind, detail in zip(events["kind"], events["detail"], strict=True):
            if kind in ("section_enter", "section_exit") and isinstance(detail, dict):
                section, name = detail.get("section"), detail.get("name")
                if isinstance(section, int) and isinstance(name, str):
                    names.setdefault(section, name)
    return names


def _runs(values: np.ndarray) -> list[tuple[int, int]]:
    """``(first, stop)`` index ranges of the runs of equal consecutive values."""
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    edges = [0, *change.tolist(), values.size] if values.size else []
    return list(pairwise(edges))


def section_spans(vehicle: pd.DataFrame, events: pd.DataFrame) -> list[SectionSpan]:
    """Rated sections with entry and exit times, from the recording.

    From the ``section`` ids of ``/vehicle/motion`` (sample-exact: a section starts at its
    first sample and ends at the first sample outside it, or the last sample of the trial)
    when the vehicle topic has samples; otherwise from the ``section_enter`` /
    ``section_exit`` events (a section entered but never left ends at the last event). Names
    come from the events' ``detail.name``.

    Parameters
    ----------
    vehicle, events : pandas.DataFrame
        ``rec["/vehicle/motion"]`` and ``rec["/trial/events"]``.
    """
    names = _event_names(events)
    if len(vehicle):
        t = sim_time_ns(vehicle["t [s]"].to_numpy())
        ids = vehicle["section"].to_numpy(dtype=np.int64)
        return [
            SectionSpan(int(ids[lo]), names.get(int(ids[lo]), ""), int(t[lo]),
                        int(t[min(stop, t.size - 1)]))
            for lo, stop in _runs(ids)
            if ids[lo] != 0
        ]
    spans: list[SectionSpan] = []
    entered: dict[int, int] = {}
    times = sim_time_ns(events["t [s]"].to_numpy()) if len(events) else np.zeros(0, np.int64)
    for t_ns, kind, detail in zip(times.tolist(), events["kind"], events["detail"], strict=True):
        section = detail.get("section") if isinstance(detail, dict) else None
        if not isinstance(section, int):
            continue
        if kind == "section_enter":
            entered[section] = t_ns
        elif kind == "section_exit" and section in entered:
            spans.append(SectionSpan(section, names.get(section, ""), entered.pop(section), t_ns))
    end = int(times.max()) if times.size else 0
    spans += [SectionSpan(s, names.get(s, ""), t_ns, end) for s, t_ns in entered.items()]
    return sorted(spans, key=lambda span: span.enter_ns)


def flag_runs(t_ns: np.ndarray, flags: np.ndarray) -> list[tuple[str, int, int, int]]:
    """Find the runs of consecutive knob samples with the same flag other than ``ok``.

    Returns
    -------
    list of (flag, first_ns, last_ns, count)
    """
    return [
        (str(flags[lo]), int(t_ns[lo]), int(t_ns[stop - 1]), stop - lo)
        for lo, stop in _runs(flags)
        if flags[lo] != "ok"
    ]


def actuator_usage(
    definition: SimulatorDefinition, vel: np.ndarray, acc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of the velocity and acceleration limits used by each actuator.

    Parameters
    ----------
    definition : SimulatorDefinition
        Gives ``velocity_max`` and ``acceleration_max`` of tripod and hexapod actuators.
    vel, acc : numpy.ndarray, shape (N, 9)
        Actuator velocities [m/s] and accelerations [m/s²], three tripod actuators then six
        hexapod legs.

    Returns
    -------
    velocity, acceleration : numpy.ndarray, shape (N, 9)
        ``|q̇| / q̇_max`` and ``|q̈| / q̈_max`` [-]; above 1 is beyond the limit.
    """
    v_max = np.repeat([definition.tripod.velocity_max, definition.hexapod.velocity_max], [3, 6])
    a_max = np.repeat(
        [definition.tripod.acceleration_max, definition.hexapod.acceleration_max], [3, 6]
    )
    return np.abs(vel) / v_max, np.abs(acc) / a_max

