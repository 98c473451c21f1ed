"""``cuelab mca reference build|show``: the hybrid MCA's reference database (thesis ch. 8.4.1)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

_DESCRIPTION = """\
The reference database of the hybrid MCA (MCA_HYB, thesis ch. 8.4): built once, offline,
and loaded by 'cuelab mca run --mca hyb --reference FILE'."""

_BUILD_DESCRIPTION = """\
Build the reference database of a course: the drives COURSE@K of the given drivers are
averaged by road position (the average driver, ch. 8.4.1); MCA_OFF computes the optimal
simulator trajectory for the average driver's lateral specific force, roll and yaw rate
(eq. 8.3; weights Table D.6 by default), keeping a reserve of every DoF and actuator limit
free for the correcting filter MCA; the drives' grouped acceleration and braking events give
the event-based pre-positioning (ch. 8.4.5). Everything is written to FILE (.npz with a
JSON description and the SHA-256 of its content); an existing FILE is never overwritten.
The online driver of a later run must not be among the drivers."""


def register(commands: CommandRegistry) -> None:
    """Add ``mca reference build`` and ``mca reference show`` to the ``mca`` group."""
    parser = commands.group("mca").add_parser(
        "reference",
        help="build or inspect the hybrid MCA's reference database",
        description=_DESCRIPTION,
    )
    actions = parser.add_subparsers(title="reference commands", metavar="COMMAND",
                                    required=True)
    build = actions.add_parser(
        "build", help="average reference drives and solve MCA_OFF for them",
        description=_BUILD_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    build.add_argument("course", metavar="COURSE", help="shipped course (or course file)")
    build.add_argument("--drivers", required=True, metavar="K",
                       help="reference drivers: a range 0-4 or a list 0,1,3")
    build.add_argument("--out", required=True, type=Path, metavar="FILE",
                       help="the database to create (.npz; never overwritten)")
    build.add_argument("--sim", default="dim", metavar="NAME_OR_FILE",
                       help="simulator definition (default: dim)")
    build.add_argument("--preset", default=None, metavar="D.x",
                       help="MCA_OFF weights preset (default: D.6, ch. 8.5.3)")
    build.add_argument("--reserve", type=float, default=None, metavar="FRACTION",
                       help="fraction of every DoF and actuator limit the reference keeps "
                            "free for the correcting filter MCA (default: 0.3)")
    build.set_defaults(func=_build)
    show = actions.add_parser(
        "show", help="describe a reference database",
        description="Print what a reference database holds: course, drivers, weights, "
                    "simulator, MCA_OFF's solve, the pre-positioning events.",
    )
    show.add_argument("file", type=Path, metavar="FILE")
    show.set_defaults(func=_show)


def _build(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from mca_runtime.exceptions import ReferenceDatabaseError
    from mca_runtime.hybrid.mca import parse_drivers
    from mca_runtime.hybrid.reference_db import (
        DEFAULT_PRESET,
        DEFAULT_RESERVE,
        build_reference,
        save_reference,
    )
    from mca_runtime.simulator.definition import load_simulator

    if args.out.exists():
        raise ReferenceDatabaseError(f"{args.out}: exists; not overwritten (choose another --out)")
    drivers = parse_drivers(args.drivers)
    definition = load_simulator(args.sim)
    reserve = DEFAULT_RESERVE if args.reserve is None else args.reserve
    database = build_reference(
        args.course, drivers, definition, args.preset or DEFAULT_PRESET, reserve=reserve,
        progress=lambda names: tqdm(names, desc="drives", unit="drive", file=sys.stderr),
    )
    save_reference(database, args.out)
    print(f"wrote {args.out}: {args.course}, drivers {list(drivers)}, "
          f"{database.n} samples ({database.vehicle.duration:.1f} s)")
    for line in _describe(database)[1:]:
        print(line)
    return 0


def _describe(database) -> list[str]:
    solver = database.solver
    lines = [
        f"{database.course}: drivers {list(database.drivers)}, {database.n} samples "
        f"({database.vehicle.duration:.1f} s), road 0-{database.vehicle.s[-1]:.0f} m",
        f"simulator {database.simulator} (sha256 {database.simulator_sha256[:12]}…), "
        f"weights {database.preset}, reserve {100 * database.reserve:.0f} % of every limit",
        f"created {database.created}, sha256 {database.sha256[:12]}…",
        f"MCA_OFF: {solver['status']} after {solver['iterations']} iterations, "
        f"J = {solver['objective']:.6g}, {solver['solve_time_s']:.1f} s",
        f"pre-positioning events: {len(database.events)}",
    ]
    for event in database.events:
        kind = "acceleration" if event.sign > 0 else "braking"
        lines.append(f"  {event.station:7.0f} m  {kind:12s} peak {event.peak:.2f} m/s², "
                     f"{event.duration:.1f} s, in {event.drives} drives")
    peak = max(abs(database.prepositioning.pos[:, 0]).max(), 0.0)
    tilt = math.degrees(abs(database.prepositioning.pos[:, 7]).max())
    lines.append(f"  tripod x up to {peak:.3f} m, pitch up to {tilt:.2f}°")
    return lines


def _show(args: argparse.Namespace) -> int:
    from mca_runtime.hybrid.reference_db import load_reference

    for line in _describe(load_reference(args.file)):
        print(line)
    return 0
