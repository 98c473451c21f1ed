"""``cuelab study init | plan | status``: create a study folder, show plans and progress."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from study.cli._arguments import add_study_folder

if TYPE_CHECKING:
    from mca_runtime.cli.registry import CommandRegistry
    from study.store.folder import Study

__all__ = ["format_balance", "format_order", "register"]


def register(commands: CommandRegistry) -> None:
    """Register ``study init``, ``study plan`` and ``study status``."""
    group = commands.group("study")
    init = group.add_parser(
        "init",
        help="create a study folder from a protocol",
        description=(
            "Create DIR with a frozen copy of the protocol (protocol.toml; its sha256 is stored "
            "in study.db), the study database and recordings/. PROTOCOL is a shipped study "
            "(thesis-ch6, thesis-ch7, thesis-ch8) or a path to a .toml file; it is validated "
            "completely first. DIR must be new or empty. External motion files named by the "
            "protocol are reported if missing: place them in DIR before running those trials."
        ),
    )
    init.add_argument("protocol", metavar="PROTOCOL", help="shipped study name or .toml path")
    add_study_folder(init, "new study folder")
    init.add_argument("--seed", type=int, default=None,
                      help="study seed (overrides the protocol's seed policy)")
    init.set_defaults(func=run_init)

    plan = group.add_parser(
        "plan",
        help="show each participant's trial order and the balance of positions",
        description=(
            "Print every participant's stored trial order by blinded code (as generated at "
            "enrolment, never regenerated), then per block how often each condition code sits "
            "at each position. Plans made by another randomization algorithm version are "
            "flagged, not changed."
        ),
    )
    add_study_folder(plan)
    plan.add_argument("--participant", metavar="ID", default=None, help="only this participant")
    plan.set_defaults(func=run_plan)

    status = group.add_parser(
        "status",
        help="show progress per participant, and every trial not done",
        description=(
            "Per participant: the session (running, interrupted: its process ended before the "
            "session did, not started, completed, dropped out), trials done/total, aborted and "
            "repeated attempts, extra training drives, cancelled trials; synthetic "
            "participants are flagged. Below each participant every trial that is not done: "
            "aborted attempts with their reasons, trials marked missing (with the leader's "
            "reason), trials waiting for the leader's decision after an abort, trials still to "
            "run. Missing external motion files are listed."
        ),
    )
    add_study_folder(status)
    status.set_defaults(func=run_status)

    prepare = group.add_parser(
        "prepare",
        help="compute every condition's motion before the first participant",
        description=(
            "Compute what the sessions of the study need before anyone sits in the simulator: "
            "every open-loop condition's motion on its manoeuvre (cached in DIR/motion/, named "
            "by blinded code; MCA_OFF solves an optimal control problem for minutes) and every "
            "closed-loop MCA_HYB condition's reference database. Says what it computes and "
            "about how long it takes, with a progress bar per item; what is prepared already "
            "is not computed again."
        ),
    )
    add_study_folder(prepare)
    prepare.add_argument("--processes", type=int, default=2, metavar="N",
                         help="items computed at a time (default 2: the two cores)")
    prepare.add_argument("--sim", default="dim", metavar="NAME_OR_FILE",
                         help="simulator definition (default: dim)")
    prepare.set_defaults(func=run_prepare)


def format_order(study: Study, participant: str) -> str:
    """One line: the participant's plan by phase, blinded codes, reserve drives in brackets."""
    parts = []
    trials = study.plan(participant).trials
    for phase in study.protocol.phases:
        codes = [f"[{t.code}]" if t.reserve else t.code for t in trials if t.phase == phase.name]
        parts.append(f"{phase.name}: {' '.join(codes)}")
    return f"{participant:<12} " + " | ".join(parts)


def format_balance(study: Study) -> list[str]:
    """Lines of the per-block position balance tables (counts over enrolled participants)."""
    from study.protocol.randomize import balance

    people = study.participants()
    lines = []
    for block in study.protocol.blocks:
        codes = [study.protocol.condition(c).code for c in block.conditions]
        orders = [study.plan(p.id).block_codes(block.name) for p in people]
        counts = balance(orders, codes)
        positions = counts.shape[1]
        lines.append(f"block {block.name!r} ({block.randomization}, {len(people)} participants):"
                     " participants per position")
        lines.append("  code   " + " ".join(f"{j + 1:>3}" for j in range(positions)))
        for code, row in zip(codes, counts, strict=True):
            lines.append(f"  {code:<6} " + " ".join(f"{n:>3}" for n in row))
    return lines


def run_init(args: argparse.Namespace) -> int:
    """Create the study folder and summarise it."""
    from study.store.folder import Study

    with Study.create(args.protocol, args.dir, seed=args.seed) as study:
        protocol = study.protocol
        print(f"created {study.directory}: {protocol.study_id} — {protocol.title}")
        print(f"  protocol sha256 {protocol.sha256}, study seed {study.seed}")
        for condition in protocol.conditions:
            print(f"  condition {condition.code:<4} {condition.name} (mca {condition.mca})")
        for phase in protocol.phases:
            print(f"  phase {phase.name}: {phase.kind}, {phase.loop} loop, {phase.manoeuvre}, "
                  f"ratings {'+'.join(phase.ratings)}")
        for name, path in study.missing_motion_files():
            print(f"  missing: {path} (motion of external condition {name}); trials of "
                  f"{name} will not start until it exists")
    return 0


def run_plan(args: argparse.Namespace) -> int:
    """Print the stored orders and the balance tables."""
    from study.store.folder import Study

    with Study.open(args.dir) as study:
        people = ([study.participant(args.participant)] if args.participant
                  else study.participants())
        if not people:
            print(f"{study.directory}: no participants enrolled yet "
                  "(cuelab participant add DIR ID)")
            return 0
        for person in people:
            print(format_order(study, person.id))
            note = study.verify_plan(person.id)
            if note:
                print(f"  note: {note}")
        if args.participant is None:
            print()
            print("\n".join(format_balance(study)))
    return 0


def run_status(args: argparse.Namespace) -> int:
    """Print progress per participant and every trial that is not done."""
    from study.session.lock import session_running
    from study.store.folder import Study

    with Study.open(args.dir) as study:
        rows = study.progress()
        print(f"{study.protocol.study_id}: {len(rows)} participant(s)")
        if rows:
            print(f"  {'participant':<12} {'type':<9} {'session':<12} {'done':>9} {'aborted':>7} "
                  f"{'repeated':>8} {'extra tr.':>9} {'cancelled':>9}")
        for p in rows:
            kind = "synthetic" if p.synthetic else "real"
            session = _session_state(p.status, session_running(study.directory, p.participant),
                                     any(t.started for t in study.trials(p.participant)))
            print(f"  {p.participant:<12} {kind:<9} {session:<12} {p.done:>4}/{p.total:<4} "
                  f"{p.aborted:>7} {p.repeated:>8} {p.extra_training:>9} {p.cancelled:>9}")
            for line in trial_notes(study, p.participant):
                print(f"      {line}")
        for name, path in study.missing_motion_files():
            print(f"missing: {path} (motion of external condition {name})")
    return 0


def _session_state(status: str, running: bool, started: bool) -> str:
    """Name the session's state in a word: running, interrupted (active, no process) ..."""
    if running:
        return "running"
    return {"enrolled": "not started", "completed": "completed",
            "dropped_out": "dropped out"}.get(status, "interrupted" if started else "not started")


def trial_notes(study: Study, participant: str) -> list[str]:
    """One line per aborted attempt and per trial not done (never a silent gap)."""
    events = study.events(participant)
    missing = {e["trial"]: e for e in events if e["kind"] == "trial_missing"}
    deferred = {e["trial"] for e in events if e["kind"] == "trial_deferred"}
    trials = study.trials(participant)
    latest = {t.index: t.id for t in trials}
    lines, to_run = [], []
    for trial in trials:
        name = f"trial {trial.index} (code {trial.code}, attempt {trial.attempt})"
        last = latest[trial.index] == trial.id
        if trial.status == "aborted":
            why = f"{trial.abort_reason}: {trial.detail}" if trial.detail else trial.abort_reason
            if trial.id in missing:
                note = missing[trial.id]
                lines.append(f"{name}: aborted ({why}) — MISSING: {note['reason']} (decided by "
                             f"{note['by']})")
            elif last and trial.abort_reason != "sickness":
                lines.append(f"{name}: aborted ({why}) — UNDECIDED: session resume asks what "
                             "follows")
            else:
                lines.append(f"{name}: aborted ({why})")
        elif trial.status == "repeated":
            lines.append(f"{name}: interrupted, repeated as a new attempt")
        elif trial.status == "running" and last:
            lines.append(f"{name}: running")
        elif trial.status == "planned" and last:
            later = " (deferred to the end)" if trial.id in deferred else ""
            to_run.append(f"{trial.index} {trial.code}{later}")
    if to_run:
        lines.append(f"to run: {len(to_run)} trial(s): {', '.join(to_run)}")
    return lines


def run_prepare(args: argparse.Namespace) -> int:
    """Compute every motion and reference database the study needs."""
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.simulator.definition import load_simulator
    from study.session.preparation import prepare_study
    from study.store.folder import Study

    with Study.open(args.dir) as study:
        prepare_study(study.directory, study.protocol, load_simulator(args.sim), load_manoeuvre,
                      processes=max(1, args.processes))
    return 0
