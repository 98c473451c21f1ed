"""``cuelab session run | resume``: run or continue a participant's session at the simulator."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from study.cli._arguments import add_participant, add_study_folder
from study.store.states import SessionEnd

if TYPE_CHECKING:
    from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

EXIT_STOPPED = 1
"""Exit status when the session stopped before its end (paused, simulator lost)."""

_RUN = """\
Run participant ID's session in the study folder DIR: the training (driven again when you
answer that its ratings were inconsistent, up to the protocol's maximum), then every trial of
the stored randomized plan. The console shows each trial by its blinded code, the elapsed
time and the live knob value; it asks for the post-hoc rating (PR) after each drive and, in
closed loop, for the section rating (SPR) when the car leaves a rated section; type 'a' +
Enter during a drive to abort it (then s/t/o: sickness, technical, other). Breaks are held
with a countdown. Everything is written as it happens (recordings in DIR/recordings/ID/,
state in DIR/study.db); after any interruption continue with 'cuelab session resume'.

The simulator is reached over UDP on 127.0.0.1 (docs/bridge-udp.md): --sim-port names it
(default 47300, or `cuelab sim emulate`). A synthetic participant (enrolled with
'participant add --synthetic') needs --synthetic; its session starts its own emulator unless
--sim-port is given, and --fast runs it faster than real time (lockstep, breaks not
waited). Open-loop motions are computed once per study into DIR/motion/.

Exit status: 0 when the session is complete or the participant dropped out, 1 when it
stopped early (paused after an abort, simulator link lost), 2 on an error."""

_RESUME = """\
Continue participant ID's session after any interruption (Ctrl-C, crash, kill -9, power cut,
a paused session, a lost simulator link) from the first unfinished trial. A trial that was
running is repeated as a new attempt per the protocol's policy; its partial recording is kept
under its attempt's name (journalled with its sha256). An owed break or training judgement
comes first. No trial is run twice and none is left out. Options as for 'session run'."""


def _arguments(parser: argparse.ArgumentParser) -> None:
    add_study_folder(parser)
    add_participant(parser)
    parser.add_argument("--synthetic", action="store_true",
                        help="the participant is synthetic (required for them, refused for "
                             "real participants)")
    parser.add_argument("--fast", action="store_true",
                        help="synthetic only: lockstep simulator, no wall-clock waits")
    parser.add_argument("--sim", default="dim", metavar="NAME_OR_FILE",
                        help="simulator definition (default: dim)")
    parser.add_argument("--sim-port", type=int, default=None, metavar="PORT",
                        help="UDP port of the simulator or emulator on 127.0.0.1 (default "
                             "47300; a synthetic session starts its own emulator)")
    parser.add_argument("--knob-port", type=int, default=None, metavar="PORT",
                        help="UDP port of the CR knob (docs/knob-udp.md; default: the value "
                             "the driving simulation forwards)")
    parser.add_argument("--cpu-latency-us", type=int, default=None, metavar="N",
                        help="real time: hold a CPU wake-up latency request of N µs "
                             "(/dev/cpu_dma_latency) during every drive; 0 keeps idle CPUs "
                             "polling instead of halting, so that the 100 Hz loop wakes on time "
                             "(fewer deadline misses, most of all in a virtual machine); needs "
                             "root")
    parser.add_argument("--leader", default="", metavar="NAME",
                        help="who types the ratings (stored as leader:NAME)")


def register(commands: CommandRegistry) -> None:
    """Register ``session run`` and ``session resume``."""
    group = commands.group("session")
    for name, help_, description, resume in (
        ("run", "run a participant's session (training, randomized trials, ratings)", _RUN,
         False),
        ("resume", "continue a participant's session after any interruption", _RESUME, True),
    ):
        parser = group.add_parser(name, help=help_, description=description,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        _arguments(parser)
        parser.set_defaults(func=_run, resume=resume)


def _run(args: argparse.Namespace) -> int:
    from study.session.runner import SessionOptions, run_session

    options = SessionOptions(synthetic=args.synthetic, fast=args.fast, simulator=args.sim,
                             sim_port=args.sim_port, knob_port=args.knob_port,
                             leader=args.leader, cpu_latency_us=args.cpu_latency_us)
    result = run_session(args.dir, args.id, options, resume=args.resume)
    return 0 if result.stopped in (SessionEnd.COMPLETED, SessionEnd.DROPPED_OUT) else EXIT_STOPPED
