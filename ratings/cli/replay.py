"""``cuelab replay``: replay rated trials in Rerun (viewer, or an .rrd file saved headless)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

_DESCRIPTION = """\
Replay one or more trial recordings (MCAP) in the Rerun viewer, or save the replay as a
Rerun recording (.rrd) without any viewer (--save; what CI and scripts use).

Shown per trial, on the simulation-time timeline sim_time (and wall_time when the trial
metadata has the wall-clock start): vehicle vs simulator specific force and angular velocity
per axis, physical and as perceived through the vestibular models of the MPC (thesis eq.
5.10: otoliths for f, semicircular canals for omega); the continuous rating (CR) with flagged
knob samples, section boundaries, section-wise (SPR) and post-hoc (PR) ratings; actuator
lengths against their stroke, velocity and acceleration as a fraction of their limits; a 3-D
view of tripod and hexapod with the nine legs and the CRP; trial events (supervision
interventions, deadline misses, aborts), the ratings log and the trial document (participant,
blinded code — never the condition of a study trial unless --unblinded — and repetition).

Several files are shown side by side (columns, tabs for more than three), each under its own
prefix such as /trial_01_K_r1, on the same sim_time. A damaged recording is replayed as far as
it could be recovered, and the replay says so. An existing --save file is never overwritten
unless --overwrite is given."""


def register(commands: CommandRegistry) -> None:
    """Add the top-level ``replay`` command."""
    parser = commands.command(
        "replay",
        help="replay rated trials in Rerun (viewer, or --save FILE.rrd headless)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap",
                        help="trial recordings; several are shown side by side")
    parser.add_argument("--save", type=Path, metavar="FILE.rrd",
                        help="write the replay to this Rerun file instead of opening a viewer")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --save file")
    parser.add_argument("--no-spawn", dest="spawn", action="store_false",
                        help="do not start a viewer: send to one already running (see --url)")
    parser.add_argument("--url", metavar="URL",
                        help="gRPC URL of the running viewer for --no-spawn "
                             "(default rerun+http://127.0.0.1:9876/proxy)")
    parser.add_argument("--sim", metavar="NAME_OR_FILE",
                        help="simulator definition to draw with (default: the one named in "
                             "the recording, else dim)")
    parser.add_argument("--block-seconds", type=float, default=5.0, metavar="S",
                        help="simulation time sent per block [s] (default 5)")
    parser.add_argument("--pose-rate", type=float, default=25.0, metavar="HZ",
                        help="rate of the 3-D poses [Hz] (default 25)")
    parser.add_argument("--unblinded", action="store_true",
                        help="show a study trial's condition, MCA and MCA configuration too "
                             "(after the analysis; never while the study's sessions run)")
    parser.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from ratings.replay.rerun import ReplayOptions, replay

    options = ReplayOptions(block_seconds=args.block_seconds, pose_rate_hz=args.pose_rate,
                            unblinded=args.unblinded)
    result = replay(
        args.files,
        save=args.save,
        spawn=args.spawn,
        url=args.url,
        simulator=args.sim,
        overwrite=args.overwrite,
        options=options,
        progress=True,
    )
    for trial in result.trials:
        for note in trial.notes:
            print(f"cuelab: {trial.path}: {note}", file=sys.stderr)
    labels = ", ".join(f"/{t.label} ({t.path.name})" for t in result.trials)
    if args.save is not None:
        size = args.save.stat().st_size / 1e6
        print(f"saved the replay of {labels} to {args.save} ({size:.1f} MB, {result.rows} rows)")
    else:
        print(f"sent the replay of {labels} to the Rerun viewer ({result.target})")
    return 0
