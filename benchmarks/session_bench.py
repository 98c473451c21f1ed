"""Where the time of a fast synthetic session goes, and what a whole participant costs.

Measured on a thesis-ch7 study folder (created on first use; its open-loop motions are
computed once and cached in DIR/motion, as every session does):

1. **motions** — computing each condition's open-loop motion (first run only) and loading a
   cached one (every session process does this once per condition);
2. **components** of one open-loop 5-minute trial (thesis-urban, 29 949 samples), each path
   side by side with the one it replaces (the sample-by-sample paths are the baseline):
   * link: the lockstep drive through bridge + emulator, precomputed commands, nothing
     recorded — one sample per datagram (the emulator checks each command with
     ``check_sample``) vs blocks of ``--block`` samples (``check_workspace`` per block);
     emulator in a thread of this process and in a child process;
   * recording: the recorder writing the trial's five 100 Hz topics — message by message,
     messages built as the per-sample loop builds them, vs ``Recorder.write_block`` per
     second, encoded afresh, vs the same with the motion's pre-encoded messages (the
     session's fast path; the one-off encoding is timed separately);
   * synthetic rating: the participant's CR of the whole drive (planted model, knob);
3. **sessions** — whole ch7 participants (training 2 × 2 min + 9 × 5 min) with ``--fast``:
   ``--participants`` one at a time, and ``--parallel`` of them ``--processes`` at a time
   (:func:`study.session.batch.run_synthetic_sessions`); recording size per 5-minute trial.

Run the same script on a checkout of the code before a change to compare whole sessions
(the component rows of paths that no longer exist are then missing).

The MCA_BM motion file (the manufacturer's MCA in the thesis) is a stand-in computed with
MCA_FILT (Table 8.3 open-loop scalings). Wall and CPU times are printed: the machine is
shared, so CPU time is the steadier number; the load average is printed too.

Usage::

    .venv/bin/python benchmarks/session_bench.py [--folder DIR] [--participants 2]
        [--parallel 2] [--processes 2] [--block 100] [--skip-sessions] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.inputs.knob.sampler import Knob
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.recording.messages import (
    actuators_columns,
    actuators_message,
    command_columns,
    command_message,
    cues_columns,
    cues_message,
    vehicle_columns,
    vehicle_message,
)
from ratings.recording.metadata import TrialMetadata
from ratings.recording.recorder import Recorder
from ratings.recording.run_recording import record_run
from ratings.recording.topics import ACTUATORS, COMMAND, CONTINUOUS, CUES, VEHICLE
from study.session.batch import run_synthetic_sessions
from study.session.emulator_process import EmulatorProcess
from study.session.preparation import preparation_jobs, prepare_job
from study.session.runner import SessionOptions
from study.store.folder import Study
from study.synthetic.participant import (
    SyntheticTrial,
    draw_demographics,
    draw_planted,
    omi_channels,
)


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class Timer:
    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), _cpu()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall, _cpu() - self.cpu


def make_folder(folder: Path) -> None:
    """thesis-ch7 with the MCA_BM stand-in motion file in place."""
    study = Study.create("thesis-ch7", folder)
    sim, vehicle = load_simulator("dim"), load_manoeuvre("thesis-urban")
    scalings = {"k_x": "0.2", **{k: "0.3" for k in ("k_y", "k_z", "k_phi", "k_theta", "k_psi")}}
    run = run_streaming(make_mca("filt", sim, scalings), vehicle)
    motion = run.motion
    states = actuator_states(sim, motion.pos, motion.vel, motion.acc)
    check = check_workspace(sim, motion.pos, motion.vel, motion.acc, states=states)
    (folder / "motion").mkdir(exist_ok=True)
    for _, path in study.missing_motion_files():
        record_run(path, TrialMetadata(extra={"mca": "filt, stand-in for MCA_BM"}), vehicle,
                   motion, cues(sim, motion), states, check.in_limits, run.events)
    study.close()


def link(prepared, vehicle, emulator_process: bool, block: int = 1) -> Timer:
    sim = load_simulator("dim")
    config = EmulatorConfig(lockstep=True)
    emulator = (EmulatorProcess(config, sim, lambda name: vehicle) if emulator_process else
                Emulator(config, sim, load_scenario=lambda name: vehicle).start_background())
    motion = prepared.sim
    with Timer() as timer:   # the child's CPU counts once it is joined: stop inside
        with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge:
            bridge.start("thesis-urban", block=block)
            if block == 1:
                for received in bridge.vehicle_samples():
                    bridge.send_command(motion.command(received.seq), vehicle_seq=received.seq)
            while block > 1 and (received := bridge.receive_block()) is not None:
                k, stop = received.seq, received.seq + received.n
                bridge.send_commands(motion.t[k:stop], motion.pos[k:stop], motion.vel[k:stop],
                                     motion.acc[k:stop], vehicle_seq=k)
            bridge.stop()
        emulator.stop()
    return timer


def recording(prepared, vehicle, raw, calibration, writer_thread: bool) -> Timer:
    folder = Path(tempfile.mkdtemp())
    knob = Knob(SyntheticKnobSource(lambda t: raw[round(t / 0.01)]), calibration)
    states = prepared.actuators
    with Timer() as timer, Recorder(folder / "trial.mcap", TrialMetadata(synthetic=True),
                                    knob_calibration=calibration,
                                    writer_thread=writer_thread) as rec:
        for k in range(vehicle.n):
            t = float(vehicle.t[k])
            rec.write("/vehicle/motion", vehicle_message(vehicle.sample(k)))
            rec.write("/sim/command", command_message(prepared.sim.command(k)))
            rec.write("/sim/cues", cues_message(t, prepared.cue_f[k], prepared.cue_omega[k]))
            rec.write("/sim/actuators", actuators_message(t, *states.sample(k), True))
            rec.write("/rating/continuous", knob.sample(t).message())
    return timer


def recording_blocks(prepared, vehicle, raw, calibration, cached: bool) -> Timer:
    """The five topics a second at a time, as the fast open loop writes them."""
    folder = Path(tempfile.mkdtemp())
    knob = Knob(SyntheticKnobSource(None, lambda t: raw[np.rint(t / 0.01).astype(int)]),
                calibration)
    sim, a, v = prepared.sim, prepared.actuators, vehicle
    with Timer() as timer, Recorder(folder / "trial.mcap", TrialMetadata(synthetic=True),
                                    knob_calibration=calibration) as rec:
        for k in range(0, vehicle.n, 100):
            s = slice(k, k + 100)
            t = v.t[s]
            blocks = {
                VEHICLE: vehicle_columns(t, v.f[s], v.omega[s], v.p[s], v.heading[s],
                                         v.speed[s], v.s[s], v.section[s]),
                COMMAND: command_columns(sim.t[s], sim.pos[s], sim.vel[s], sim.acc[s]),
                CUES: cues_columns(t, prepared.cue_f[s], prepared.cue_omega[s]),
                ACTUATORS: actuators_columns(t, a.tripod_length[s], a.tripod_vel[s],
                                             a.tripod_acc[s], a.hexapod_length[s],
                                             a.hexapod_vel[s], a.hexapod_acc[s],
                                             prepared.in_limits[s]),
                CONTINUOUS: knob.sample_block(t),
            }
            rec.write_block(blocks, {name: (encoded, k) for name, encoded in
                                     prepared.telemetry.items()} if cached else None)
    return timer


def recording_size(folder: Path, participants: list[str]) -> float:
    """Mean size of the participants' 5-minute (thesis-urban) trial recordings [MB]."""
    sizes = [p.stat().st_size for pid in participants
             for p in (folder / "recordings" / pid).glob("*.mcap") if "MCA_" in p.name]
    return float(np.mean(sizes)) / 1e6 if sizes else float("nan")


def _prepared_motions(folder: Path, progress: bool) -> list:
    """Every open-loop motion of the study (computed on the first call, then loaded)."""
    simulator = load_simulator("dim")
    with Study.open(folder) as study:
        return [prepare_job(study.directory, study.protocol, job, load_manoeuvre(job.manoeuvre),
                            simulator, progress=progress)
                for job in preparation_jobs(study.directory, study.protocol)
                if job.kind == "motion"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--folder", type=Path,
                        default=Path(tempfile.gettempdir()) / "cuelab-bench-ch7")
    parser.add_argument("--participants", type=int, default=2,
                        help="participants run one at a time")
    parser.add_argument("--parallel", type=int, default=2,
                        help="participants run --processes at a time")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--block", type=int, default=SessionOptions.lockstep_block,
                        help="samples per lockstep datagram of the block link rows")
    parser.add_argument("--skip-sessions", action="store_true")
    parser.add_argument("--emulator-process", action="store_true",
                        help="sessions serve their emulator from a child process")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report: dict = {"load_average_start": os.getloadavg()}
    if not (args.folder / "study.db").exists():
        make_folder(args.folder)
    with Timer() as timer:
        motions = _prepared_motions(args.folder, progress=True)
    report["prepare_motions_s"] = {"wall": timer.wall, "cpu": timer.cpu}
    with Timer() as timer:
        _prepared_motions(args.folder, progress=False)
    report["load_cached_motions_s"] = {"wall": timer.wall, "cpu": timer.cpu}

    prepared = next(m for m in motions if m.manoeuvre == "thesis-urban")
    vehicle = load_manoeuvre("thesis-urban")
    n = vehicle.n
    with Study.open(args.folder) as study:
        planted = draw_planted(study.seed, "BENCH", study.protocol.knob)
        calibration = study.protocol.knob
    per_sample = {}
    with Timer() as rating:
        trial = SyntheticTrial(planted, 7, 1, 1, n)
        raw = trial.rate_in_advance(omi_channels(vehicle.f, vehicle.omega, prepared.cue_f,
                                                 prepared.cue_omega))
    per_sample["synthetic rating"] = {"wall_us": 1e6 * rating.wall / n,
                                      "cpu_us": 1e6 * rating.cpu / n}
    with Timer() as encoding:
        prepared.telemetry  # noqa: B018  (the one-off encoding of the motion's messages)
    per_sample["pre-encoding (once)"] = {"wall_us": 1e6 * encoding.wall / n,
                                         "cpu_us": 1e6 * encoding.cpu / n}
    block = args.block
    for name, run in (
        ("link, samples, thread", lambda: link(prepared, vehicle, False)),
        ("link, samples, process", lambda: link(prepared, vehicle, True)),
        (f"link, blocks {block}, thread", lambda: link(prepared, vehicle, False, block)),
        (f"link, blocks {block}, process", lambda: link(prepared, vehicle, True, block)),
        ("recording, messages", lambda: recording(prepared, vehicle, raw, calibration, False)),
        ("recording, msgs, thread", lambda: recording(prepared, vehicle, raw, calibration,
                                                      True)),
        ("recording, blocks", lambda: recording_blocks(prepared, vehicle, raw, calibration,
                                                       False)),
        ("recording, blocks cached", lambda: recording_blocks(prepared, vehicle, raw,
                                                              calibration, True)),
    ):
        timer = run()
        per_sample[name] = {"wall_us": 1e6 * timer.wall / n, "cpu_us": 1e6 * timer.cpu / n}
    report["per_sample"] = per_sample

    if not args.skip_sessions:
        options = SessionOptions(synthetic=True, fast=True, progress=False,
                                 emulator_process=args.emulator_process)
        with Study.open(args.folder) as study:
            taken = {p.id for p in study.participants()}
            fresh = [f"B{len(taken) + i:03d}" for i in range(args.participants + args.parallel)]
            for pid in fresh:
                planted = draw_planted(study.seed, pid, study.protocol.knob)
                study.enrol_participant(pid, **draw_demographics(study.seed, pid),
                                        synthetic=True, planted=planted.to_json())
        one, many = fresh[: args.participants], fresh[args.participants:]
        for key, group, processes in (("sessions_one_at_a_time", one, 1),
                                      (f"sessions_{args.processes}_processes", many,
                                       args.processes)):
            if not group:
                continue
            with Timer() as timer:
                results = run_synthetic_sessions(args.folder, group, options,
                                                 processes=processes)
            samples = sum(load_manoeuvre(t.manoeuvre).n for r in results for t in r.attempts)
            report[key] = {
                "participants": len(group), "wall_s": timer.wall, "cpu_s": timer.cpu,
                "wall_s_per_participant": timer.wall / len(group), "samples": samples,
                "cpu_us_per_sample": 1e6 * timer.cpu / samples,
                "trial_mb": recording_size(args.folder, group),
                "stopped": sorted(set(r.stopped for r in results))}
    report["load_average_end"] = os.getloadavg()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"thesis-ch7 fast synthetic sessions, folder {args.folder}")
    print(f"load average at start {report['load_average_start']}, end "
          f"{report['load_average_end']} (2 cores)")
    for key in ("prepare_motions_s", "load_cached_motions_s"):
        print(f"{key:<28} wall {report[key]['wall']:7.1f} s  cpu {report[key]['cpu']:7.1f} s")
    print(f"per sample of one open-loop trial ({n} samples):")
    for name, value in per_sample.items():
        print(f"  {name:<26} wall {value['wall_us']:7.1f} us  cpu {value['cpu_us']:7.1f} us")
    for key, value in report.items():
        if key.startswith("sessions"):
            print(f"{key:<28} {value['participants']} participants: wall {value['wall_s']:.1f} s"
                  f" ({value['wall_s_per_participant']:.1f} s each), cpu {value['cpu_s']:.1f} s"
                  f" ({value['cpu_us_per_sample']:.0f} us/sample), {value['trial_mb']:.1f} MB"
                  f" per 5-min trial, {value['stopped']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
