"""``cuelab sim emulate``: the emulated simulator and driving simulation on 127.0.0.1."""

from __future__ import annotations

import argparse
import contextlib

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

_DESCRIPTION = """\
Emulate the motion simulator and the driving simulation on 127.0.0.1 so that sessions run
without hardware (protocol: docs/bridge-udp.md). The emulator waits for CONTROL START from
cuelab, then plays the manoeuvre named by START (or --manoeuvre) as the online driver:

  real time   a vehicle state every 10 ms / SPEED, whatever cuelab does;
  --lockstep  sample k is sent, then the emulator waits for the command answering it before
              sending k+1 - as fast as cuelab computes (faster than real time).

Every command is checked against the DoF and actuator limits of the simulator (--sim). A
command beyond a limit is not executed: a FAULT names the DoF or actuator, level, value and
limit, and the simulator holds its pose (HOLD) until cuelab sends RESET or a new START.
Progress and faults are logged on stderr; Ctrl-C (or SIGTERM) stops the emulator and prints
a summary: drives, vehicle states sent, commands received/accepted/ignored, lost and
duplicated commands, faults, bad datagrams. Only 127.0.0.1 is used."""


def register(commands: CommandRegistry) -> None:
    """Add ``sim emulate`` to the ``sim`` group."""
    parser = commands.group("sim").add_parser(
        "emulate",
        help="emulate the simulator and driving simulation on 127.0.0.1 (UDP)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--port",
        type=int,
        default=None,
        help="UDP port on 127.0.0.1 to listen on; 0 picks a free one (default: the standard "
        "simulator port of docs/bridge-udp.md, DEFAULT_PORT in mca_runtime.link.protocol)",
    )
    parser.add_argument(
        "--manoeuvre",
        default="thesis-urban",
        metavar="NAME[@K]",
        help="drive played when START names none: a manoeuvre, NAME@K for driver variant K, "
        "or a .toml/.csv file (default: thesis-urban)",
    )
    parser.add_argument(
        "--sim",
        default="dim",
        metavar="NAME_OR_FILE",
        help="simulator definition whose limits are enforced (default: dim)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="send sample k+1 only after the command for sample k (faster than real time)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="real-time mode: play X times faster than the wall clock (default: 1)",
    )
    parser.add_argument(
        "--command-timeout",
        type=int,
        default=10,
        metavar="CYCLES",
        help="real-time mode: report a fault after this many 10 ms cycles without a command "
        "(default: 10)",
    )
    parser.add_argument(
        "--lockstep-timeout",
        type=float,
        default=2.0,
        metavar="SECONDS",
        help="lockstep mode: report a fault when the command answering a sample has not come "
        "after this long (default: 2)",
    )
    parser.add_argument(
        "--knob-profile",
        default=None,
        metavar="NAME_OR_FILE",
        help="forward a scripted knob with every vehicle state, for dry runs without a knob: a "
        "CSV of t,raw points (the shipped 'dry-run', or a file); default: none (NaN)",
    )
    parser.set_defaults(func=_emulate)


def _emulate(args: argparse.Namespace) -> int:
    import logging
    import signal
    import sys

    from mca_runtime.emulator.config import EmulatorConfig
    from mca_runtime.emulator.server import Emulator
    from mca_runtime.link.protocol import DEFAULT_PORT
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    from mca_runtime.simulator.definition import load_simulator

    config = EmulatorConfig(
        port=DEFAULT_PORT if args.port is None else args.port,
        lockstep=args.lockstep,
        speed=args.speed,
        command_timeout_cycles=args.command_timeout,
        lockstep_timeout_s=args.lockstep_timeout,
    )
    from mca_runtime.emulator.knob_profile import load_knob_profile

    simulator = load_simulator(args.sim)
    manoeuvre = load_manoeuvre(args.manoeuvre)
    knob = None if args.knob_profile is None else load_knob_profile(args.knob_profile)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    logger = logging.getLogger("mca_runtime.emulator.server")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    previous_sigterm = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with Emulator(config, simulator, manoeuvre, knob=knob) as emulator:
            mode = "lockstep" if args.lockstep else f"real time ×{args.speed:g}"
            print(
                f"emulating on 127.0.0.1:{emulator.port} ({mode}); simulator {simulator.name!r}; "
                f"default drive {manoeuvre.name!r} ({manoeuvre.n} samples, "
                f"{manoeuvre.duration:.1f} s); knob "
                f"{'profile ' + args.knob_profile if knob else 'none'}; waiting for START - "
                "Ctrl-C stops",
                flush=True,
            )
            with contextlib.suppress(KeyboardInterrupt):
                emulator.serve()
            summary = emulator.summary()
    finally:
        signal.signal(signal.SIGTERM, previous_sigterm)
        logger.removeHandler(handler)
    print("emulator stopped")
    for line in summary.lines():
        print(line)
    return 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
