"""Aborts (each reason), a lost simulator link, pause and resume, and a real-time session."""

from __future__ import annotations

import struct

import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.simulator.definition import load_simulator
from ratings.recording.reader import read_recording
from study.console.terminal import Console
from study.session.runner import Session, SessionOptions
from study.store.files import file_sha256
from study.store.folder import Study
from study.synthetic.leader import SyntheticInput
from study.synthetic.participant import PlantedParameters
from tests.mca_runtime.test_process_tuning import stand_in_device
from tests.study.session_helpers import (
    REALTIME,
    TRAINING,
    create_study,
    enrol_synthetic,
    quiet,
    short_manoeuvre,
)

FAST = SessionOptions(synthetic=True, fast=True, progress=False, load_manoeuvre=short_manoeuvre)


class Aborting(SyntheticInput):
    """The synthetic participant, plus a leader who aborts trial 1 (first attempt) at 1 s."""

    def __init__(self, planted, reason: str, go_on: bool = True, when=None) -> None:
        super().__init__(planted)
        self.reason, self.go_on, self.when = reason, go_on, when
        self.pressed = 0

    def key(self, t, waiting):
        if self.when is not None:
            return self.when(self, t) or super().key(t, waiting)
        if self.pressed == 0 and t >= 1.0:
            self.pressed += 1
            return "a"
        return super().key(t, waiting)

    def answer(self, prompt):
        if prompt.kind == "abort_reason":
            return self.reason[0]
        if prompt.kind == "continue":
            return "y" if self.go_on else "n"
        return super().answer(prompt)


def _session(tmp_path, reason, go_on=True, options=FAST, when=None):
    study = create_study(tmp_path, TRAINING)
    enrol_synthetic(study, "P01")
    planted = PlantedParameters.from_json(study.participant("P01").planted)
    console = Console(Aborting(planted, reason, go_on, when), quiet(), live_interval_s=0)
    return study, console


def _partial(study: Study, trial):
    """The aborted attempt's partial recording: stored, hashed, readable, with the abort."""
    assert trial.file is not None and trial.sha256 == file_sha256(study.directory / trial.file)
    recording = read_recording(study.directory / trial.file)
    assert recording.finished and 0 < len(recording["/vehicle/motion"]) < 679
    events = recording["/trial/events"]
    aborts = events[events["kind"] == "abort"]
    assert len(aborts) == 1
    return aborts["detail"].iloc[0]


def test_abort_for_sickness_drops_the_participant_and_keeps_the_partial_recording(tmp_path):
    study, console = _session(tmp_path, "sickness")
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    assert result.stopped == "dropped_out" and result.status == "dropped_out"
    first, *rest = study.trials("P01")
    assert (first.status, first.abort_reason) == ("aborted", "sickness")
    assert _partial(study, first)["reason"] == "sickness"
    assert {t.status for t in rest} == {"cancelled", "skipped"}
    assert study.participant("P01").dropout_reason == "sickness"
    study.close()


def test_technical_abort_repeats_the_trial_as_a_new_attempt(tmp_path):
    study, console = _session(tmp_path, "technical")
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    assert result.stopped == "completed"
    slot = [t for t in study.trials("P01") if t.index == 1]
    assert [(t.attempt, t.status, t.abort_reason) for t in slot] == [
        (1, "aborted", "technical"), (2, "completed", None)]
    assert _partial(study, slot[0])["reason"] == "technical"
    assert slot[0].file == "recordings/P01/01_FILT_A_r1.mcap"
    assert slot[1].file == "recordings/P01/01_FILT_A_r1_a2.mcap"
    study.close()


def test_other_abort_is_not_repeated_and_the_leader_may_pause_then_resume(tmp_path):
    study, console = _session(tmp_path, "other", go_on=False)
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    assert result.stopped == "paused" and result.status == "active"
    assert [(t.index, t.status) for t in study.trials("P01") if t.started] == [(1, "aborted")]
    with Session(study, "P01", FAST, output=quiet()) as session:
        result = session.run(resume=True)
    assert result.stopped == "completed"
    trials = study.trials("P01")
    assert [t.attempt for t in trials if t.index == 1] == [1]       # not repeated
    assert {t.index for t in trials if t.status == "completed"} >= {2, 4}
    study.close()


def test_a_simulator_lost_mid_trial_is_a_technical_failure_resumed_later(tmp_path):
    simulator = load_simulator("dim")
    config = EmulatorConfig(lockstep=True)
    emulator = Emulator(config, simulator, load_scenario=short_manoeuvre).start_background()

    unplugged = []

    def pull_the_plug(participant, t):
        if t >= 1.0 and not unplugged:
            unplugged.append(t)
            emulator.stop()
        return None

    options = SessionOptions(synthetic=True, fast=True, progress=False, sim_port=emulator.port,
                             load_manoeuvre=short_manoeuvre, lockstep_timeout_s=0.3)
    study, console = _session(tmp_path, "technical", when=pull_the_plug)
    try:
        with Session(study, "P01", options, console) as session:
            result = session.run()
    finally:
        emulator.stop()
    assert result.stopped == "simulator_lost" and result.status == "active"
    first = study.trials("P01")[0]
    assert (first.status, first.abort_reason) == ("aborted", "technical")
    assert "timed out" in _partial(study, first)["note"]
    assert "timed out" in first.detail

    emulator = Emulator(config, simulator, load_scenario=short_manoeuvre).start_background()
    try:
        options = SessionOptions(synthetic=True, fast=True, progress=False,
                                 sim_port=emulator.port, load_manoeuvre=short_manoeuvre)
        with Session(study, "P01", options, output=quiet()) as session:
            result = session.run(resume=True)
    finally:
        emulator.stop()
    assert result.stopped == "completed"
    assert [(t.attempt, t.status) for t in study.trials("P01") if t.index == 1] == [
        (1, "aborted"), (2, "completed")]
    study.close()


@pytest.mark.slow
def test_a_real_time_session_paces_the_drive_and_takes_spr_while_driving(tmp_path, monkeypatch):
    study = create_study(tmp_path, REALTIME)
    enrol_synthetic(study, "P01")
    device = stand_in_device(monkeypatch, tmp_path)
    options = SessionOptions(synthetic=True, progress=False, load_manoeuvre=short_manoeuvre,
                             live_interval_s=0.5, cpu_latency_us=0)
    output = quiet()
    with Session(study, "P01", options, output=output) as session:
        result = session.run()
    assert result.stopped == "completed"
    drive, watch = [t for t in study.trials("P01") if t.status == "completed"]
    assert result.wall_s > 2 * short_manoeuvre("dresden-2014").duration   # the wall clock
    closed = read_recording(study.directory / drive.file)
    assert closed.metadata.extra["link"] == "udp real time"
    assert closed.metadata.extra["cpu_latency_us"] == "0"
    assert device.read_bytes() == struct.pack("=i", 0)
    assert sorted(closed["/rating/section"]["section"]) == [1, 2]
    # Under load the paced loop answers fewer vehicle states (older ones are superseded, or a
    # tick finds no new one), so the count is not fixed; what must hold is that every command
    # sent is recorded or named by a vehicle_state_repeated event, every vehicle state is
    # accounted for, and the loop followed the whole drive.
    samples = short_manoeuvre("dresden-2014").n
    events = closed["/trial/events"]
    link = events.loc[events["kind"] == "bridge_statistics", "detail"].iloc[-1]
    repeated = int((events["kind"] == "vehicle_state_repeated").sum())
    assert len(closed["/sim/command"]) + repeated == link["commands_sent"] > 0.5 * samples
    assert link["vehicle"]["received"] + link["vehicle"]["lost"] == samples
    assert "knob" in output.getvalue() and "[A]" in output.getvalue()
    opened = read_recording(study.directory / watch.file)
    assert opened.metadata.extra["cpu_latency_us"] == "0"  # held in every drive
    assert len(opened["/rating/continuous"]) == short_manoeuvre("dresden-2014").n
    study.close()
