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
    """The synthetic participant, plus a leader who aborts trial 1 (first attempt) at 1 s.

    ``choices``: the leader's answers to "what next?" after an abort, in order (then Enter:
    the default).
    """

    def __init__(self, planted, reason: str, choices=(), when=None) -> None:
        super().__init__(planted)
        self.reason, self.choices, self.when = reason, list(choices), when
        self.pressed = 0
        self.asked = []

    def key(self, t, waiting):
        if self.when is not None:
            return self.when(self, t) or super().key(t, waiting)
        if self.pressed == 0 and t >= 1.0:
            self.pressed += 1
            return "a"
        return super().key(t, waiting)

    def answer(self, prompt):
        self.asked.append(prompt)
        if prompt.kind == "abort_reason":
            return self.reason[0]
        if prompt.kind in ("after_abort", "missing_reason") and self.choices:
            return self.choices.pop(0)
        return super().answer(prompt)


def _session(tmp_path, reason, choices=(), when=None, protocol=TRAINING):
    study = create_study(tmp_path, protocol)
    enrol_synthetic(study, "P01")
    planted = PlantedParameters.from_json(study.participant("P01").planted)
    console = Console(Aborting(planted, reason, choices, when), quiet(), live_interval_s=0)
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
    assert slot[0].file == "recordings/P01/01_A_r1.mcap"  # blinded code, not the condition
    assert slot[1].file == "recordings/P01/01_A_r1_a2.mcap"
    decisions = [e for e in study.events("P01") if e["kind"] == "abort_decision"]
    assert [(e["index"], e["choice"]) for e in decisions] == [(1, "now")]  # journalled
    study.close()


def test_after_an_abort_the_leader_may_pause_and_on_resume_mark_the_trial_missing(tmp_path):
    study, console = _session(tmp_path, "other", choices=["p"])
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    assert result.stopped == "paused" and result.status == "active"
    assert [(t.index, t.status) for t in study.trials("P01") if t.started] == [(1, "aborted")]
    assert [t.index for t in study.undecided_trials("P01")] == [1]  # nothing dropped
    planted = PlantedParameters.from_json(study.participant("P01").planted)
    leader = Aborting(planted, "other", choices=["m", "the participant had to leave early"])
    leader.pressed = 1  # no further abort
    with Session(study, "P01", FAST, Console(leader, quiet(), live_interval_s=0)) as session:
        result = session.run(resume=True)
    assert result.stopped == "completed" and study.participant("P01").status == "completed"
    trials = study.trials("P01")
    assert [t.attempt for t in trials if t.index == 1] == [1]       # not repeated
    assert {t.index for t in trials if t.status == "completed"} >= {2, 4}
    (missing,) = [e for e in study.events("P01") if e["kind"] == "trial_missing"]
    assert (missing["index"], missing["reason"]) == (1, "the participant had to leave early")
    assert study.undecided_trials("P01") == []
    study.close()


def test_when_the_attempts_are_used_up_the_leader_still_decides(tmp_path):
    protocol = TRAINING.replace("[exclusion]", "[policy]\nmax_attempts = 1\n\n[exclusion]")

    def abort_every_first_drive(leader, t):
        if t >= 1.0 and leader.pressed < 2:
            leader.pressed += 1
            return "a"
        return None

    study, console = _session(tmp_path, "technical", choices=["r", "l"],
                              when=abort_every_first_drive, protocol=protocol)
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    asked = [p for p in console.input.asked if p.kind == "after_abort"]
    assert asked[0].detail == {"attempt": 1, "max_attempts": 1, "default": "missing"}
    assert result.stopped == "completed"
    slot = [(t.attempt, t.status) for t in study.trials("P01") if t.index == 1]
    assert slot == [(1, "aborted"), (2, "aborted"), (3, "completed")]
    kinds = [e["kind"] for e in study.events("P01")]
    assert kinds.count("attempt_limit_override") == 2 and "trial_deferred" in kinds
    order = [t.index for t in sorted((t for t in study.trials("P01") if t.started),
                                     key=lambda t: t.started)]
    assert order[-1] == 1  # "later": after every other trial of the session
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
                             load_manoeuvre=short_manoeuvre)
    short_timeout = TRAINING.replace("[exclusion]", "[link]\nlockstep_timeout_s = 0.3\n"
                                     "ack_timeout_ms = 300\n\n[exclusion]")
    study, console = _session(tmp_path, "technical", when=pull_the_plug, protocol=short_timeout)
    try:
        with Session(study, "P01", options, console) as session:
            result = session.run()
    finally:
        emulator.stop()
    assert result.stopped == "simulator_lost" and result.status == "active"
    first, second = study.trials("P01")[:2]
    assert (first.status, first.abort_reason) == ("aborted", "technical")
    assert "timed out" in _partial(study, first)["note"]
    assert "timed out" in first.detail
    assert (second.attempt, second.status) == (2, "planned")  # repeat now: START refused
    refused = [e for e in study.events("P01") if e["kind"] == "simulator_refused"]
    assert len(refused) == 1 and "no acknowledgement" in refused[0]["error"]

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
    assert closed.metadata.extra["link"] == "udp real time (drive process)"
    assert closed.metadata.extra["cpu_latency_us"] == "0"
    assert device.read_bytes() == struct.pack("=i", 0)
    assert sorted(closed["/rating/section"]["section"]) == [1, 2]
    # The loop answers every vehicle state the simulator sent, once, in order: every 100 Hz
    # topic has one message per state (a late step is answered by the fallback, counted).
    samples = short_manoeuvre("dresden-2014").n
    events = closed["/trial/events"]
    link = events.loc[events["kind"] == "bridge_statistics", "detail"].iloc[-1]
    assert link["vehicle"]["received"] + link["vehicle"]["lost"] == samples
    received = link["vehicle"]["received"]
    for topic in ("/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators",
                  "/mca/diagnostics"):
        assert len(closed[topic]) == received, topic
    assert link["commands_sent"] == received
    (quality,) = events.loc[events["kind"] == "drive_quality", "detail"]
    assert quality["samples"] == received and quality["missing"] == link["vehicle"]["lost"]
    assert "knob" in output.getvalue() and "[A]" in output.getvalue()
    opened = read_recording(study.directory / watch.file)
    assert opened.metadata.extra["cpu_latency_us"] == "0"  # held in every drive
    assert len(opened["/rating/continuous"]) == short_manoeuvre("dresden-2014").n
    study.close()
