"""``cuelab participant add | drop``: enrol a participant (plan generated and stored), drop out."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from study.cli._arguments import add_participant, add_study_folder
from study.store.participants import EXPERIENCE, GENDERS
from study.store.states import AbortReason

if TYPE_CHECKING:
    from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]


def register(commands: CommandRegistry) -> None:
    """Register ``participant add`` and ``participant drop``."""
    group = commands.group("participant")
    add = group.add_parser(
        "add",
        help="enrol a participant and store their randomized plan",
        description=(
            "Enrol participant ID (a pseudonym: letters, digits, '_' or '-') in the study in "
            "DIR. The demographics are those the thesis reports (ch. 6.4); all are optional. "
            "The trial order is generated now from the study seed and the id, and stored; it "
            "is printed by blinded code. A duplicate id is refused."
        ),
    )
    add_study_folder(add)
    add_participant(add, "pseudonymous participant id")
    add.add_argument("--age", type=int, help="age [years]")
    add.add_argument("--gender", choices=GENDERS, help="gender")
    add.add_argument("--experience", choices=EXPERIENCE,
                     help="times in a driving simulator before")
    add.add_argument("--mileage", type=int, metavar="KM", help="annual mileage [km/year]")
    add.add_argument("--licence", choices=("yes", "no"), help="holds a driving licence")
    add.add_argument("--synthetic", action="store_true",
                     help="a simulated participant for demos and tests (flagged everywhere): "
                          "its planted rating model and demographics are drawn from the study "
                          "seed and the id and stored")
    add.set_defaults(func=run_add)

    drop = group.add_parser(
        "drop",
        help="record that a participant dropped out",
        description=(
            "End participant ID's session early: a running trial is aborted with REASON, the "
            "remaining trials are cancelled (kept in the store, never run)."
        ),
    )
    add_study_folder(drop)
    add_participant(drop)
    drop.add_argument("--reason", choices=tuple(AbortReason), required=True, help="why")
    drop.add_argument("--detail", default="", help="free-text note for the journal")
    drop.set_defaults(func=run_drop)


def run_add(args: argparse.Namespace) -> int:
    """Enrol the participant and print the stored order."""
    from study.cli.study import format_order
    from study.store.folder import Study

    licence = None if args.licence is None else args.licence == "yes"
    given = {"age": args.age, "gender": args.gender, "experience": args.experience,
             "mileage_km": args.mileage, "licence": licence}
    with Study.open(args.dir) as study:
        planted = None
        if args.synthetic:
            from study.synthetic.participant import draw_demographics, draw_planted

            planted = draw_planted(study.seed, args.id, study.protocol.knob)
            drawn = draw_demographics(study.seed, args.id)
            given = {k: drawn[k] if v is None else v for k, v in given.items()}
        person = study.enrol_participant(args.id, **given, synthetic=args.synthetic,
                                         planted=None if planted is None else planted.to_json())
        kind = "synthetic participant" if person.synthetic else "participant"
        total = sum(not t.reserve for t in study.plan(person.id).trials)
        print(f"enrolled {kind} {person.id} (#{person.index + 1}), {total} trials planned:")
        print(format_order(study, person.id))
        if planted is not None:
            print(f"  planted: weights {', '.join(f'{w:.3g}' for w in planted.weights)} "
                  f"(f_x f_y f_z ω_x ω_y ω_z), N = {planted.window}, offset "
                  f"{planted.offset:.2f}, noise sd {planted.noise_sd:.2f}, "
                  f"{'consistent' if planted.consistent else 'INCONSISTENT'} rater"
                  + ("" if planted.dropout_at is None else ", drops out after the training"))
    return 0


def run_drop(args: argparse.Namespace) -> int:
    """Record the drop-out."""
    from study.store.folder import Study

    with Study.open(args.dir) as study:
        person = study.drop_out(args.id, args.reason, args.detail)
        print(f"participant {person.id}: {person.status} ({person.dropout_reason})")
    return 0
