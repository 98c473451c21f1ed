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
the stored randomized plan. Only one process runs a participant's session: a second one is
refused with the first one's PID.

You start every drive (Enter when the participant is ready, or the protocol's countdown; p
pauses the session). During a drive the console shows the blinded code, the elapsed and
remaining time, the live knob value and every open section prompt; type 'a' + Enter to
abort (then s/t/o: sickness, technical, other). After an abort — and whenever a trial's
attempts are used up — you choose what follows: repeat now, repeat later in the session,
mark the trial missing (with a reason), or pause. In closed loop, type the section rating
(SPR) when the car leaves a rated section: VALUE goes to the oldest open section (the prompt
names it), S=VALUE to section S, 'c S VALUE' corrects one. After each drive the console shows
its data quality (missing samples, deadline misses, supervision stops, knob gaps) and
proposes to repeat it when a value is past the protocol's [quality] thresholds; then it asks
the post-hoc rating (PR). Breaks are held with a countdown ('s' skips it, '+N' adds N s).

The continuous rating (CR) comes from --knob: 'keyboard' (↑/↓ half a point, PgUp/PgDn two,
Home/End the end stops, in this terminal), 'udp:PORT' (a knob device on 127.0.0.1,
docs/knob-udp.md) or 'evdev:/dev/input/eventN[:AXIS]' (a gamepad or USB knob axis); without
--knob, the value the driving simulation forwards with each vehicle state.

Everything is written as it happens (recordings in DIR/recordings/ID/, named by blinded code;
state in DIR/study.db); after any interruption continue with 'cuelab session resume'.
The simulator is reached over UDP on 127.0.0.1 (docs/bridge-udp.md): --sim-port names it
(default 47300, or `cuelab sim emulate`). Each real-time drive runs in a process of its own,
so nothing this console does can delay the 100 Hz loop. A synthetic participant (enrolled
with 'participant add --synthetic') needs --synthetic; its session starts its own emulator
unless --sim-port is given, and --fast runs it faster than real time (lockstep, breaks not
waited). Open-loop motions are computed once per study ('cuelab study prepare DIR' does it
before the first participant; otherwise the session computes them first and says how long
that takes). See docs/first-real-study.md.

Exit status: 0 when the session is complete or the participant dropped out, 1 when it
stopped early (paused, simulator refused a drive), 2 on an error."""

_RESUME = """\
Continue participant ID's session after any interruption (Ctrl-C, crash, kill -9, power cut,
a paused session, a refused drive) from the first unfinished trial. A trial that was
running is repeated as a new attempt per the protocol's policy (when its attempts are used up
you decide what follows); its partial recording is kept under its attempt's name (journalled
with its sha256). An owed break (with the time that was left) or training judgement comes
first. No trial is run twice and none is left out. Options as for 'session run'."""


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
    parser.add_argument("--knob", default=None, metavar="INPUT",
                        help="the CR knob: keyboard, udp:PORT or evdev:/dev/input/eventN[:AXIS]"
                             " (default: the value the driving simulation forwards)")
    parser.add_argument("--vehicle-timeout-ms", type=float, default=None, metavar="MS",
                        help="real time: no vehicle state for this long ends the drive as a "
                             "technical failure (default: the protocol's [link] "
                             "vehicle_timeout_ms, 200 ms if it sets none)")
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
                             sim_port=args.sim_port, knob=args.knob,
                             vehicle_timeout_ms=args.vehicle_timeout_ms, leader=args.leader,
                             cpu_latency_us=args.cpu_latency_us)
    result = run_session(args.dir, args.id, options, resume=args.resume)
    return 0 if result.stopped in (SessionEnd.COMPLETED, SessionEnd.DROPPED_OUT) else EXIT_STOPPED
