"""``cuelab mca run``: compute the simulator motion of one manoeuvre with an MCA and record it.

The MCA (:func:`mca_runtime.mca.make_mca`) is stepped through the manoeuvre sample by sample
(:func:`mca_runtime.mca.run_streaming`, each step timed); the cues at the CRP are computed from
the command with the full kinematics (eq. 2.10, 2.17;
:func:`mca_runtime.simulator.kinematics.cues`), the actuator states with the inverse kinematics and
every limit checked (:func:`mca_runtime.simulator.workspace.check_workspace`); everything goes into
one MCAP file (:func:`ratings.recording.run_recording.record_run`), with the MCA's resolved
configuration in the trial metadata (``mca_config``), and a summary is printed: the six-channel
scores of :mod:`mca_runtime.cue_scores` (physical OMI of Table 4.1 and perceived OMI, each beside
a simulator at rest, false- and missing-cue time shares, the eq. 5.5 terms), the MCA's events by
kind, the peak fraction of every kind of limit used, and the step time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["parse_params", "register", "summary_lines"]

MCA_KINDS = ("filt", "mpc", "opt", "off", "hyb")
"""The MCA kinds of DESIGN.md (``--mca``); a kind must also be registered to run."""

_DESCRIPTION = """\
Compute the simulator motion for one manoeuvre with a motion cueing algorithm and record it
as a trial file (MCAP): /vehicle/motion, /sim/command, /sim/cues (the cues at the CRP from
the command with the full kinematics, thesis eq. 2.10/2.17), /sim/actuators (lengths,
velocities, accelerations, in-limits flag), /trial/events (e.g. workspace supervision
stop/hold/fade) and /mca/diagnostics (step time and the MCA's own numbers).

The trial metadata carries the MCA's resolved configuration (mca_config: preset, every
weight, horizons, filter numbers, solver settings, sha256 of each parameter file); `cuelab
recording check` shows it.

Then print a summary on all six channels f_x, f_y, f_z, ω_x, ω_y, ω_z: the OMI rms (vehicle
minus simulator cues at the CRP, unscaled vehicle reference, as thesis Table 4.1) and the
perceived OMI rms (through the vestibular models of eq. 5.10), each beside that of a
simulator at rest on the same drive; the time shares of false and missing cues (perceived
cue above the 0.17 m/s² / 3 °/s threshold where the vehicle's is not, or of opposite sign);
the terms eq. 5.4 neglects (eq. 5.5); the events by kind, the peak fraction of each kind of
limit used (DoF position/velocity/acceleration, actuator stroke/velocity/acceleration) and
the step time.

MCA parameters are NAME=VALUE pairs (--param, repeatable); for filt see
protocols/mca/filter-defaults.toml, e.g. --param k_x=0.3, --param preset=ch4.4,
--param scaling=0.3, --param prepositioning.mode=speed. An existing --out file is never
overwritten."""

_LEVEL_NAMES = {"dof": ("position", "velocity", "acceleration"),
                "actuator": ("stroke", "velocity", "acceleration")}


def register(commands: CommandRegistry) -> None:
    """Add ``mca run`` to the ``mca`` group."""
    parser = commands.group("mca").add_parser(
        "run",
        help="compute the simulator motion for one manoeuvre and record it (MCAP)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--mca", required=True, choices=MCA_KINDS, help="the MCA kind")
    parser.add_argument("--manoeuvre", required=True, metavar="NAME_OR_FILE",
                        help="shipped manoeuvre (NAME, NAME@K) or a manoeuvre/drive file")
    parser.add_argument("--sim", default="dim", metavar="NAME_OR_FILE",
                        help="simulator definition (default: dim)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="an MCA parameter (repeatable)")
    parser.add_argument("--reference", metavar="FILE",
                        help="reference database of the hybrid MCA (passed as reference=FILE)")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.mcap",
                        help="the recording to create (never overwritten)")
    parser.set_defaults(func=_run)


def parse_params(pairs: Sequence[str], reference: str | None = None) -> dict[str, str]:
    """Turn ``NAME=VALUE`` strings (and ``--reference``) into the MCA's parameter mapping.

    Raises
    ------
    McaConfigError
        For a pair without ``=`` or a name, or a name given twice.
    """
    from mca_runtime.exceptions import McaConfigError

    params: dict[str, str] = {}
    items = list(pairs) + ([f"reference={reference}"] if reference is not None else [])
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise McaConfigError(f"--param {item!r}: expected NAME=VALUE")
        if name in params:
            raise McaConfigError(f"--param {name!r} is given twice ({params[name]!r}, {value!r})")
        params[name] = value.strip()
    return params


class _TimedMca:
    """Wraps a streaming MCA and records the wall time of every step [ms]."""

    def __init__(self, mca) -> None:
        self.mca, self.kind, self.step_ms = mca, mca.kind, []

    def reset(self) -> None:
        self.step_ms = []
        self.mca.reset()

    def step(self, sample):
        start = time.perf_counter()
        result = self.mca.step(sample)
        self.step_ms.append((time.perf_counter() - start) * 1e3)
        return result


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from mca_runtime.cue_scores import score_run
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.mca import make_mca, run_streaming
    from mca_runtime.simulator.actuators import actuator_states
    from mca_runtime.simulator.definition import load_simulator
    from mca_runtime.simulator.kinematics import cues
    from mca_runtime.simulator.workspace import check_workspace
    from ratings.exceptions import RecordingExistsError, RecordingWriteError
    from ratings.recording.metadata import TrialMetadata, mca_config_extra
    from ratings.recording.run_recording import record_run

    params = parse_params(args.param, args.reference)
    out: Path = args.out
    if out.exists():
        raise RecordingExistsError(
            f"{out}: exists; refusing to overwrite it (choose another --out)"
        )
    if not out.parent.is_dir():
        raise RecordingWriteError(f"{out}: the folder {out.parent} does not exist")
    definition = load_simulator(args.sim)
    vehicle = load_manoeuvre(args.manoeuvre)
    timed = _TimedMca(make_mca(args.mca, definition, params, vehicle))

    def progress(indices: Iterator[int]) -> Iterator[int]:
        return tqdm(indices, total=vehicle.n, desc=f"mca {args.mca}", unit="step",
                    file=sys.stderr, leave=False)

    run = run_streaming(timed, vehicle, progress)
    motion = run.motion
    simulated = cues(definition, motion)
    states = actuator_states(definition, motion.pos, motion.vel, motion.acc)
    check = check_workspace(definition, motion.pos, motion.vel, motion.acc, states=states)
    diagnostics = [
        {**step, "step_ms": ms} for step, ms in zip(run.diagnostics, timed.step_ms, strict=True)
    ]
    metadata = TrialMetadata(
        simulator_sha256=definition.sha256,
        extra={
            "mca": args.mca,
            "mca_params": json.dumps(params, sort_keys=True),
            "manoeuvre": args.manoeuvre,
            "simulator": definition.name,
        } | mca_config_extra(timed.mca),
    )
    record_run(out, metadata, vehicle, motion, simulated, states, check.in_limits, run.events,
               diagnostics, progress=True)
    print(f"recorded {out}: {vehicle.n} samples ({vehicle.duration:.1f} s) of {args.manoeuvre} "
          f"with MCA {args.mca} on {definition.name}")
    scores = score_run(definition, vehicle, motion)
    for line in summary_lines(scores, run.events, check, timed.step_ms):
        print(line)
    return 0


def summary_lines(scores, events, check, step_ms: Sequence[float]) -> list[str]:
    """Return the printed summary of one run (module docstring).

    Parameters
    ----------
    scores : RunScores
        Of the run (:func:`mca_runtime.cue_scores.score_run`).
    events : iterable of McaEvent
    check : WorkspaceCheck
        Of the command (:func:`mca_runtime.simulator.workspace.check_workspace`).
    step_ms : sequence of float
        Wall time of every MCA step [ms].
    """
    import numpy as np

    from mca_runtime.cue_scores import score_lines
    from mca_runtime.motion import DOF_NAMES

    lines = score_lines(scores.as_dict())
    counts = Counter(e.kind for e in events)
    listed = ", ".join(f"{kind} {n}" for kind, n in sorted(counts.items())) or "none"
    lines.append(f"events: {listed}")
    lines.append("peak fraction of the limits used:")
    for what, usage, names in (
        ("DoF", check.peak_dof_usage, DOF_NAMES),
        ("actuator", check.peak_actuator_usage, check.actuator_labels),
    ):
        parts = []
        for level, row in zip(_LEVEL_NAMES["dof" if what == "DoF" else "actuator"], usage,
                              strict=True):
            worst = int(np.argmax(row))
            parts.append(f"{level} {row[worst]:.2f} ({names[worst]})")
        lines.append(f"  {what}: " + ", ".join(parts))
    outside = int(np.count_nonzero(~check.in_limits))
    if outside:
        lines.append(f"OUT OF LIMITS: {outside} samples; first: {check.first_violation}")
    else:
        lines.append(f"in limits: all {check.in_limits.size} samples")
    p50, p99, peak = np.percentile(step_ms, [50, 99, 100])
    lines.append(f"step time: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {peak:.3f} ms")
    return lines

