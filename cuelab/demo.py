"""``cuelab demo``: the thesis ch. 7 study end to end with synthetic participants (DESIGN.md).

What it does, in the study folder ``--out`` (default ``./cuelab-demo``):

1. ``study init thesis-ch7`` (3 MCAs × 3 repetitions, CR + PR, training 2 (+1), with the
   study seed ``--seed``);
2. the motion file of the external condition MCA_BM: the manufacturer's MCA of the thesis
   cannot be shipped, so a stand-in is computed with MCA_FILT and the open-loop scalings of
   Table 8.3 (k_x 0.2, k_y,z,φ,θ,ψ 0.3) and recorded as the protocol's ``motion_file`` — as
   ``benchmarks/session_bench.py`` does;
3. the open-loop motions of MCA_MPC and MCA_OFF on the course of Table 6.1, computed once
   (in parallel, one process each) into ``DIR/motion/``;
4. ``--participants`` synthetic participants (``D01`` …) enrolled with planted rating models
   (:mod:`study.synthetic.participant`), their sessions run against the emulated simulator faster
   than real time (``session run --synthetic --fast``; two at a time,
   :func:`study.session.batch.run_synthetic_sessions`), every trial recorded;
5. ``cuelab analyze``: the report in ``DIR/report/``;
6. the report's conclusions checked against the planted truth
   (:mod:`analysis.planted`): the condition with the smallest planted PMI ranks best, the
   inconsistent raters are the ones excluded, the fitted rating-model weights are near the
   planted ones — printed at the end; the exit status is 1 if a check fails.

Running it again on the same folder continues where it stopped (a killed demo resumes its
sessions; finished steps are not redone) and analyses again.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from study.store.states import ParticipantStatus, SessionEnd

if TYPE_CHECKING:
    from mca_runtime.cli.registry import CommandRegistry

__all__ = ["PROTOCOL", "register", "run"]

PROTOCOL = "thesis-ch7"
"""The study the demo runs (protocols/studies/thesis-ch7.toml)."""
_STAND_IN_SCALINGS = {"k_x": "0.2", **{k: "0.3" for k in ("k_y", "k_z", "k_phi", "k_theta",
                                                          "k_psi")}}
"""MCA_FILT open-loop scalings of Table 8.3: the stand-in for the manufacturer's MCA_BM."""


def register(commands: CommandRegistry) -> None:
    """Register ``cuelab demo``."""
    parser = commands.command(
        "demo",
        help="run the thesis ch. 7 study end to end with synthetic participants",
        description=(
            "Run the main job on embedded defaults: the thesis ch. 7 study (MCA_BM, MCA_MPC, "
            "MCA_OFF x 3 repetitions, CR + PR) with N synthetic participants against the "
            "emulated simulator, faster than real time; record, analyse and report it, and "
            "check the report's conclusions against the planted truth. MCA_BM is a stand-in "
            "(MCA_FILT with the Table 8.3 scalings). Running it again on the same folder "
            "continues where it stopped."),
    )
    parser.add_argument("--out", type=Path, default=Path("cuelab-demo"),
                        help="study folder (created; default ./cuelab-demo)")
    parser.add_argument("--participants", type=int, default=12,
                        help="synthetic participants (default 12)")
    parser.add_argument("--seed", type=int, default=7,
                        help="study seed: randomization and planted models (default 7)")
    parser.add_argument("--processes", type=int, default=2,
                        help="sessions and motion computations run at once (default 2)")
    parser.set_defaults(func=run)


def _say(text: str) -> None:
    print(text, flush=True)


def _open_study(out: Path, seed: int):
    from study.exceptions import StudyFolderError
    from study.store.folder import Study

    if (out / "study.db").is_file():
        study = Study.open(out)
        if study.protocol.study_id != PROTOCOL or study.seed != seed:
            found = f"{study.protocol.study_id}, seed {study.seed}"
            study.close()
            raise StudyFolderError(f"{out}: demo folder: expected a {PROTOCOL} study with seed "
                                   f"{seed} to continue, found {found}; choose another --out")
        _say(f"continuing the demo in {out}")
        return study
    return Study.create(PROTOCOL, out, seed=seed)


def _stand_in_motion(study) -> None:
    """Record the MCA_BM stand-in motion file (module docstring, step 2) if it is missing."""
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.mca import make_mca, run_streaming
    from mca_runtime.simulator.actuators import actuator_states
    from mca_runtime.simulator.definition import load_simulator
    from mca_runtime.simulator.kinematics import cues
    from mca_runtime.simulator.workspace import check_workspace
    from ratings.recording.metadata import TrialMetadata
    from ratings.recording.run_recording import record_run

    for condition, path in study.missing_motion_files():
        manoeuvre = next(b.manoeuvre for b in study.protocol.blocks if condition in b.conditions)
        sim, vehicle = load_simulator("dim"), load_manoeuvre(manoeuvre)
        run = run_streaming(make_mca("filt", sim, _STAND_IN_SCALINGS), vehicle)
        motion = run.motion
        states = actuator_states(sim, motion.pos, motion.vel, motion.acc)
        check = check_workspace(sim, motion.pos, motion.vel, motion.acc, states=states)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.partial")
        partial.unlink(missing_ok=True)
        record_run(partial, TrialMetadata(study=study.protocol.study_id, extra={
            "mca": "filt (stand-in for the manufacturer's MCA_BM, Table 8.3 scalings)",
            "manoeuvre": manoeuvre}), vehicle, motion, cues(sim, motion), states,
            check.in_limits, run.events)
        partial.rename(path)
        _say(f"  {condition}: stand-in motion recorded in {path}")


def _prepare_motions(study, processes: int) -> None:
    """Compute every open-loop motion of the protocol once, ``processes`` at a time."""
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.simulator.definition import load_simulator
    from study.session.preparation import prepare_study

    prepare_study(study.directory, study.protocol, load_simulator("dim"), load_manoeuvre,
                  processes=processes, say=lambda line: _say(f"  {line}"))


def _enrol(study, count: int) -> list[str]:
    from study.synthetic.participant import draw_demographics, draw_planted

    known = {p.id for p in study.participants()}
    ids = [f"D{k + 1:02d}" for k in range(count)]
    for pid in ids:
        if pid not in known:
            planted = draw_planted(study.seed, pid, study.protocol.knob)
            study.enrol_participant(pid, **draw_demographics(study.seed, pid), synthetic=True,
                                    planted=planted.to_json())
    return ids


def _run_sessions(study, ids: list[str], processes: int) -> list:
    from tqdm import tqdm

    from study.session.batch import run_synthetic_sessions
    from study.session.runner import SessionOptions

    ended = (ParticipantStatus.COMPLETED, ParticipantStatus.DROPPED_OUT)
    todo = [p for p in ids if study.participant(p).status not in ended]
    options = SessionOptions(synthetic=True, fast=True, progress=False)
    results = []
    with tqdm(total=len(ids), initial=len(ids) - len(todo), desc="sessions", unit="participant",
              file=sys.stderr) as bar:
        for k in range(0, len(todo), processes):
            batch = todo[k:k + processes]
            results += run_synthetic_sessions(study.directory, batch, options,
                                              processes=min(processes, len(batch)), resume=True)
            bar.update(len(batch))
    return results


def _checks_text(checks) -> list[str]:
    lines = []
    for row in checks.itertuples():
        mark = "ok  " if row.passed else "FAIL"
        where = f" [{row.block}]" if row.block else ""
        lines.append(f"  {mark} {row.check}{where}: expected {row.expected}, found {row.found}")
        lines.append(f"       {row.detail}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Run the demo (see the module docstring); 0 if the planted truth is recovered."""
    from analysis.data.load import load_study
    from analysis.report.html import write_report
    from analysis.study_analysis import analyze_study
    from study.exceptions import StudyFolderError

    if not 1 <= args.participants <= 99:
        raise StudyFolderError(f"--participants: expected 1-99, found {args.participants}")
    if args.processes < 1:
        raise StudyFolderError(f"--processes: expected at least 1, found {args.processes}")
    out = args.out.absolute()
    times: dict[str, float] = {}
    start = time.perf_counter()
    _say(f"cuelab demo: {PROTOCOL} with {args.participants} synthetic participants, seed "
         f"{args.seed}, in {out}")
    with _open_study(out, args.seed) as study:
        _say("1/4 motions")
        _stand_in_motion(study)
        _prepare_motions(study, args.processes)
        times["motions"] = time.perf_counter() - start
        _say(f"2/4 sessions ({args.processes} at a time, faster than real time)")
        ids = _enrol(study, args.participants)
        results = _run_sessions(study, ids, args.processes)
        times["sessions"] = time.perf_counter() - start - sum(times.values())
    for result in results:
        if result.stopped not in (SessionEnd.COMPLETED, SessionEnd.DROPPED_OUT):
            _say(f"  {result.participant}: stopped ({result.stopped}); run the demo again to "
                 "continue")
    _say("3/4 analysis")
    data = load_study(out, participants="synthetic", progress=True)
    analysis = analyze_study(data, progress=True)
    index = write_report(analysis, out / "report")
    times["analysis"] = time.perf_counter() - start - sum(times.values())
    people = data.participants
    _say("4/4 conclusions against the planted truth")
    for line in _checks_text(analysis.checks):
        _say(line)
    dropped = list(people.loc[people["status"] == ParticipantStatus.DROPPED_OUT, "participant"])
    _say(f"\nparticipants: {int(people['analysed'].sum())} analysed, "
         f"{len(analysis.included)} included after reliability"
         + (f", dropped out: {' '.join(dropped)}" if dropped else ""))
    _say(f"study folder: {out}\n  recordings:  {out / 'recordings'}\n  study.db:    "
         f"{out / 'study.db'}\n  motions:     {out / 'motion'}\nreport:       {index}\n  tables:"
         f"      {out / 'report'}/*.csv")
    _say("time: " + ", ".join(f"{k} {v:.0f} s" for k, v in times.items())
         + f", total {time.perf_counter() - start:.0f} s")
    return 0 if bool(analysis.checks["passed"].all()) else 1
