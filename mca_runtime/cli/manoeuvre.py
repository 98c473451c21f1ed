"""``cuelab manoeuvre list|show|export|check``: the manoeuvre catalogue on the command line."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

NAME_HELP = ("a shipped manoeuvre (see 'cuelab manoeuvre list'), NAME@K for driver variant "
             "K >= 0 of a course, or a path to a course .toml or a recorded drive .csv")


def register(commands: CommandRegistry) -> None:
    """Add the ``manoeuvre`` sub-commands."""
    group = commands.group("manoeuvre")
    listing = group.add_parser(
        "list", help="list the shipped manoeuvres",
        description="List the shipped manoeuvres (courses generated from protocols/manoeuvres/"
                    "*.toml and recorded drives) with their kind, duration and description. "
                    "Every course NAME also has driver variants NAME@0, NAME@1, ...",
    )
    listing.set_defaults(func=_list)

    show = _named_command(
        group, "show", _show, help="duration, sections and peak accelerations of a manoeuvre",
        description="Print the duration, the rated sections with their time and road-station "
                    "spans, and the peaks of |a_x| = |dv/dt|, |a_y| = |v·dψ/dt| (kinematic, "
                    "without gravity), |ω_z| and the speed range, overall and per section.",
    )
    show.add_argument("--json", action="store_true", help="print the summary as JSON (SI units)")
    show.add_argument("--plot", metavar="FILE.png", type=Path,
                      help="also save a plot of speed, a_x, a_y and ω_z over time")

    export = _named_command(
        group, "export", _export, help="write a manoeuvre as CSV (t,f_x,...,s,section)",
        description="Write the vehicle motion at 100 Hz in the recorded-drive CSV format: "
                    "columns t,f_x,f_y,f_z,omega_x,omega_y,omega_z,x,y,z,heading,speed,s,"
                    "section in SI units (s, m/s², rad/s, m, rad, m/s); f includes gravity "
                    "(f_z = +9.81 at rest); '#' header lines name the sections and carry the "
                    "source and licence of recorded data. Read it back with any NAME argument "
                    "or with pandas.read_csv(FILE, comment='#').",
    )
    export.add_argument("--out", metavar="FILE.csv", type=Path, required=True,
                        help="output file")

    _named_command(
        group, "check", _check, help="check the physical consistency of a manoeuvre",
        description="Check from the motion's own channels that position, heading, speed, "
                    "angular velocity and specific force describe one rigid motion "
                    "(ds/dt = v, |dp/dt| = v, ω = J_ω β̇, f = R (p̈ + g), dv/dt = a_x, "
                    "a_y = v²κ, ∫a_x dt = Δv, f = g at rest). Exit status 1 if a check fails. "
                    "Recorded sensor data is not expected to pass.",
    )


def _named_command(group, name: str, func, **texts: str) -> argparse.ArgumentParser:
    """Add sub-command ``name`` (``help``, ``description`` in ``texts``) taking a NAME."""
    parser = group.add_parser(name, **texts)
    parser.add_argument("name", metavar="NAME", help=NAME_HELP)
    parser.set_defaults(func=func)
    return parser


def _list(args: argparse.Namespace) -> int:
    from mca_runtime.manoeuvres.catalogue import list_manoeuvres, load_manoeuvre, manoeuvre_info

    rows = []
    for name in list_manoeuvres():
        info = manoeuvre_info(name)
        rows.append((name, info.kind, f"{load_manoeuvre(name).duration:.1f} s", info.description))
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=False))
              + "  " + row[3])
    print("driver variants: NAME@K (K = 0, 1, 2, ...) for every course")
    return 0


def _span(low: float, high: float, scale: float = 1.0, digits: int = 1) -> str:
    return f"{low * scale:.{digits}f}–{high * scale:.{digits}f}"


def _show(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from mca_runtime.manoeuvres.catalogue import load_manoeuvre, manoeuvre_info, summarize

    motion = load_manoeuvre(args.name)
    info = manoeuvre_info(args.name)
    summary = summarize(motion)
    if args.plot:
        _plot(motion, args.plot)
    if args.json:
        print(json.dumps({**asdict(summary), "description": info.description,
                          "notes": list(info.notes)}, indent=2))
        return 0
    whole = summary.whole
    print(f"{summary.name}: {info.description}")
    print(f"duration {summary.duration:.2f} s, road {whole.s_start:.0f}–{whole.s_end:.0f} m, "
          f"speed {_span(whole.speed_min, whole.speed_max, 3.6)} km/h")
    print(f"peak |a_x| {whole.peak_ax:.2f} m/s², |a_y| {whole.peak_ay:.2f} m/s², "
          f"|ω_z| {math.degrees(whole.peak_wz):.1f} °/s   (a_x = dv/dt, a_y = v·dψ/dt)")
    for note in info.notes:
        print(f"note: {note}")
    if not summary.sections:
        print("no rated sections")
        return 0
    width = max(len(s.name) for s in summary.sections)
    print(f"{'id':>3}  {'section':<{width}}  {'t [s]':>13}  {'s [m]':>11}  {'|a_x|':>5}  "
          f"{'|a_y|':>5}  {'|ω_z| °/s':>9}  {'v [km/h]':>9}")
    for s in summary.sections:
        print(f"{s.id:>3}  {s.name:<{width}}  {_span(s.t_start, s.t_end):>13}  "
              f"{_span(s.s_start, s.s_end, digits=0):>11}  {s.peak_ax:5.2f}  {s.peak_ay:5.2f}  "
              f"{math.degrees(s.peak_wz):9.1f}  {_span(s.speed_min, s.speed_max, 3.6, 0):>9}")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def _plot(motion, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ax = np.gradient(motion.speed, motion.dt)
    ay = motion.speed * np.gradient(motion.heading, motion.dt)
    channels = (("speed [km/h]", motion.speed * 3.6), ("a_x = dv/dt [m/s²]", ax),
                ("a_y = v·dψ/dt [m/s²]", ay), ("ω_z [°/s]", np.degrees(motion.omega[:, 2])))
    figure, axes = plt.subplots(len(channels), 1, sharex=True, figsize=(11, 8))
    for axis, (label, values) in zip(axes, channels, strict=True):
        axis.plot(motion.t, values, linewidth=0.8)
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        for identifier in range(1, len(motion.section_names) + 1):
            inside = np.flatnonzero(motion.section == identifier)
            if inside.size and identifier % 2:
                axis.axvspan(motion.t[inside[0]], motion.t[inside[-1]], alpha=0.08, color="k")
    for identifier in range(1, len(motion.section_names) + 1):
        inside = np.flatnonzero(motion.section == identifier)
        if inside.size:
            axes[0].annotate(str(identifier), (motion.t[inside].mean(), 1.02),
                             xycoords=("data", "axes fraction"), ha="center", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    figure.suptitle(motion.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


def _export(args: argparse.Namespace) -> int:
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre, manoeuvre_info
    from mca_runtime.manoeuvres.drive_csv import export_csv

    motion = load_manoeuvre(args.name)
    path = export_csv(motion, args.out, notes=manoeuvre_info(args.name).notes)
    print(f"wrote {path}: {motion.name}, {motion.n} samples at {1 / motion.dt:.0f} Hz, "
          f"{motion.duration:.2f} s, {len(motion.section_names)} rated sections")
    return 0


def _check(args: argparse.Namespace) -> int:
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.manoeuvres.consistency import check_consistency

    motion = load_manoeuvre(args.name)
    checks = check_consistency(motion)
    width = max(len(c.name) for c in checks)
    for c in checks:
        verdict = "ok  " if c.passed else "FAIL"
        print(f"{verdict} {c.name:<{width}}  residual {c.residual:.3g} {c.unit} "
              f"(tolerance {c.tolerance:g})")
    failed = sum(not c.passed for c in checks)
    print(f"{motion.name}: {len(checks) - failed} of {len(checks)} checks passed")
    return 1 if failed else 0
