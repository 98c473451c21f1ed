"""Real-time sessions with a real (not synthetic) participant: a scripted leader, knobs over UDP,
the keyboard and evdev, a link that fails until the attempts are used up, a flood of bad
datagrams, a knob whose counter jumps, and one process per participant's session."""

from __future__ import annotations

import os
import pty
import re
import select
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.simulator.definition import load_simulator
from ratings.inputs.knob.udp import UdpKnobDevice, encode_sample
from ratings.recording.reader import read_recording
from study.cli.study import trial_notes
from study.console.terminal import Console
from study.session.emulator_process import EmulatorProcess
from study.session.runner import Session, SessionOptions
from study.store.folder import Study
from tests import REPO
from tests.study.protocol_text import PEARSON_EXCLUSION, study_head
from tests.study.session.leader import ScriptedLeader
from tests.study.session_helpers import REALTIME, create_study, quiet, short_manoeuvre

pytestmark = pytest.mark.slow

DIM = load_simulator("dim")
TOPICS = ("/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators")
ONE_DRIVE = study_head("one", "one real-time drive", 5) + """\
[[conditions]]
name = "FILT_A"
code = "K"
mca = "filt"
params = { k_x = 0.2, k_y = 0.3 }

[[phases]]
kind = "block"
name = "watch"
conditions = ["FILT_A"]
repetitions = 1
loop = "open"
manoeuvre = "MANOEUVRE"
ratings = ["CR", "PR"]
randomization = "full"

""" + PEARSON_EXCLUSION


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _real(tmp_path, protocol: str = REALTIME) -> Study:
    study = create_study(tmp_path, protocol)
    study.enrol_participant("R01")
    return study


def _options(port: int, **more) -> SessionOptions:
    # a generous vehicle time-out: these tests are about what is recorded, not about stalls
    return SessionOptions(sim_port=port, load_manoeuvre=short_manoeuvre, progress=False,
                          live_interval_s=0.2, **{"vehicle_timeout_ms": 2000, **more})


def _complete(recording) -> int:
    """Every 100 Hz topic has one message per vehicle state the simulator sent; return it."""
    events = recording["/trial/events"]
    link = events.loc[events["kind"] == "bridge_statistics", "detail"].iloc[-1]
    sent = link["vehicle"]["received"] + link["vehicle"]["lost"]
    assert link["vehicle"]["lost"] == 0
    for topic in TOPICS:
        assert len(recording[topic]) == sent, topic
    (quality,) = events.loc[events["kind"] == "drive_quality", "detail"]
    assert quality["missing"] == 0 and quality["samples"] == sent
    return sent


class _Device(threading.Thread):
    """A knob device on UDP sending ``raw(t)`` at 100 Hz until stopped."""

    def __init__(self, port: int, raw) -> None:
        super().__init__(daemon=True)
        self.device = UdpKnobDevice(port, raw)
        self.done = threading.Event()

    def run(self) -> None:
        self.device.run(100.0, until=self.done.is_set)

    def stop(self) -> None:
        self.done.set()
        self.join(5)
        self.device.close()


@pytest.fixture
def emulator():
    process = EmulatorProcess(EmulatorConfig(), DIM, short_manoeuvre)
    yield process
    process.stop()


def test_a_real_participant_drives_with_a_udp_knob_and_a_scripted_leader(tmp_path, emulator):
    study = _real(tmp_path)
    knob_port = _free_port()
    device = _Device(knob_port, lambda t: 200.0 + 20.0 * t)  # the knob turns up steadily
    device.start()
    leader, output = ScriptedLeader(), quiet()
    try:
        options = _options(emulator.port, knob=f"udp:{knob_port}")
        with Session(study, "R01", options, Console(leader, output, live_interval_s=0.2)) as s:
            result = s.run()
    finally:
        device.stop()
    assert result.stopped == "completed" and study.participant("R01").status == "completed"
    assert leader.kinds().count("start") == 2  # the leader started each drive
    closed, watched = [t for t in study.trials("R01") if t.status == "completed"]
    drive = read_recording(study.directory / closed.file)
    _complete(drive)
    assert drive.metadata.extra["link"] == "udp real time (drive process)"
    assert drive.metadata.extra["drive_process_priority"].startswith(("nice", "unchanged"))
    assert sorted(drive["/rating/section"]["section"]) == [1, 2]
    assert len(drive["/mca/diagnostics"]) == len(drive["/vehicle/motion"])
    cr = read_recording(study.directory / watched.file)
    _complete(cr)
    values = cr["/rating/continuous"]["value"].to_numpy(dtype=float)
    raw = cr["/rating/continuous"]["raw"].to_numpy(dtype=float)
    assert np.isfinite(values).all()  # the device was connected before the drive started
    np.testing.assert_allclose(values, 10 * raw / 1023)  # the protocol's calibration
    assert (np.diff(raw) >= 0).all() and raw[-1] - raw[0] > 20 * 2.0  # it followed the device
    assert "knob: connected, reads" in output.getvalue()
    ratings = {(r.index, r.kind) for r in study.ratings("R01")}
    assert ratings >= {(closed.index, "PR"), (watched.index, "PR"), (closed.index, "SPR")}
    study.close()


class _SilentAfter(Emulator):
    """An emulator whose first ``drives`` drives fall silent after 50 vehicle states."""

    def __init__(self, *args, drives: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.silent_drives = drives

    def _realtime_tick(self, now_ns: int) -> None:
        if self._counts["runs"] <= self.silent_drives and self._next_k >= 50:
            return
        super()._realtime_tick(now_ns)


def test_a_link_lost_until_the_attempts_are_used_up_is_decided_by_the_leader(tmp_path):
    protocol = REALTIME.replace("[exclusion]", "[policy]\nmax_attempts = 2\n\n[exclusion]")
    study = _real(tmp_path, protocol)
    emulator = _SilentAfter(EmulatorConfig(), DIM, load_scenario=short_manoeuvre,
                            drives=2).start_background()
    leader, output = ScriptedLeader(after_abort=("", "m")), quiet()
    try:
        options = _options(emulator.port, vehicle_timeout_ms=None)  # the protocol's 200 ms
        with Session(study, "R01", options, Console(leader, output, live_interval_s=0)) as s:
            result = s.run()
    finally:
        emulator.stop()
    asked = [p.detail for p in leader.asked if p.kind == "after_abort"]
    assert asked == [{"attempt": 1, "max_attempts": 2, "default": "now"},
                     {"attempt": 2, "max_attempts": 2, "default": "missing"}]
    first = [t for t in study.trials("R01") if t.index == 1]
    assert [(t.attempt, t.status, t.abort_reason) for t in first] == [
        (1, "aborted", "technical"), (2, "aborted", "technical")]
    assert all("timed out" in t.detail and "limit 200 ms" in t.detail for t in first)
    for attempt in first:  # the partial recordings are kept, complete up to the loss
        partial = read_recording(study.directory / attempt.file)
        assert 45 <= len(partial["/vehicle/motion"]) <= 50
    assert result.stopped == "completed" and study.participant("R01").status == "completed"
    (missing,) = [e for e in study.events("R01") if e["kind"] == "trial_missing"]
    assert missing["reason"] == "the link failed every time" and missing["index"] == 1
    notes = trial_notes(study, "R01")
    assert any("MISSING: the link failed every time" in line for line in notes)
    text = output.getvalue()
    assert "attempt 1 of 2; 1 left" in text and "attempt 2 of 2; all attempts used" in text
    study.close()


def test_a_flood_of_bad_datagrams_leaves_the_drive_running_and_complete(tmp_path):
    study = _real(tmp_path, ONE_DRIVE.replace("MANOEUVRE", "thesis-urban-7"))  # 12.5 s
    emulator = Emulator(EmulatorConfig(), DIM, load_scenario=short_manoeuvre).start_background()
    knob_port = _free_port()
    device = _Device(knob_port, lambda t: 500.0)
    device.start()
    sent = {"bridge": 0, "knob": 0}
    stop = threading.Event()

    def flood() -> None:  # 10,000 malformed datagrams per second at the bridge, for 10 s
        while not emulator._peer_port and not stop.is_set():
            time.sleep(0.005)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as spoofer:
            start = time.monotonic()
            while not stop.is_set() and sent["bridge"] < 100_000:
                for _ in range(100):
                    spoofer.sendto(b"CUEL\x03junk", ("127.0.0.1", emulator._peer_port))
                    spoofer.sendto(encode_sample(0, 7, 9.0), ("127.0.0.1", knob_port))
                sent["bridge"] += 100
                sent["knob"] += 100
                time.sleep(max(0.0, start + sent["bridge"] / 10_000 - time.monotonic()))

    flooding = threading.Thread(target=flood, daemon=True)
    flooding.start()
    try:
        options = _options(emulator.port, knob=f"udp:{knob_port}")
        with Session(study, "R01", options, Console(ScriptedLeader(), quiet(),
                                                    live_interval_s=0)) as s:
            result = s.run()
    finally:
        stop.set()
        flooding.join(5)
        device.stop()
        emulator.stop()
    assert result.stopped == "completed"
    (trial,) = [t for t in study.trials("R01") if t.status == "completed"]
    recording = read_recording(study.directory / trial.file)
    _complete(recording)
    assert np.isfinite(recording["/rating/continuous"]["value"]).all()  # never taken over
    events = recording["/trial/events"]
    refused = events[events["kind"].isin(["datagrams_refused", "knob_datagrams_refused"])]
    assert sent["bridge"] >= 50_000  # the flood ran through the drive
    assert 0 < len(refused) <= 2 * (recording.duration + 3)  # one summary per second, each
    counted = sum(d["total"] for d in refused["detail"])
    assert counted > 0.5 * (sent["bridge"] + sent["knob"])  # counted, never obeyed
    study.close()


class _JumpingDevice(UdpKnobDevice):
    """A knob device whose counter jumps by 10^6 at 2 s and restarts at 0 at 4 s."""

    def send(self, t: float) -> None:
        if t >= 2.0 and not getattr(self, "jumped", False):
            self.jumped, self.seq = True, self.seq + 10**6
        if t >= 4.0 and not getattr(self, "restarted", False):
            self.restarted, self.seq = True, 0
        super().send(t)


def test_a_knob_counter_that_jumps_or_restarts_resynchronises_within_one_datagram(tmp_path,
                                                                                  emulator):
    study = _real(tmp_path, ONE_DRIVE.replace("MANOEUVRE", "training"))  # 6.8 s
    knob_port = _free_port()
    device = _Device(knob_port, lambda t: 100.0 + 50.0 * t)
    device.device = _JumpingDevice(knob_port, lambda t: 100.0 + 50.0 * t)
    device.start()
    try:
        with Session(study, "R01", _options(emulator.port, knob=f"udp:{knob_port}"),
                     Console(ScriptedLeader(), quiet(), live_interval_s=0)) as s:
            assert s.run().stopped == "completed"
    finally:
        device.stop()
    (trial,) = [t for t in study.trials("R01") if t.status == "completed"]
    recording = read_recording(study.directory / trial.file)
    raw = recording["/rating/continuous"]["raw"].to_numpy(dtype=float)
    assert (np.diff(raw) >= 0).all() and raw[-1] - raw[0] > 50.0 * 5  # never frozen
    events = recording["/trial/events"]
    resyncs = events[events["kind"] == "knob_seq_resync"]
    if len(resyncs) < 2:  # the jumps fell between drives: they are in the journal
        journal = [e for e in study.events("R01") if e["kind"] == "knob_between_drives"]
        kinds = [x["kind"] for e in journal for x in e["events"]] + list(resyncs["kind"])
        assert kinds.count("knob_seq_resync") >= 2
    study.close()


def _pty_session(directory, port: int, answer) -> tuple[int, str]:
    """Run ``cuelab session run`` under a terminal; ``answer(text, write)`` reacts to output."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: the session on the terminal
        os.chdir(REPO)
        os.execv(sys.executable, [sys.executable, "-m", "cuelab", "session", "run",
                                  str(directory), "R01", "--knob", "keyboard", "--sim-port",
                                  str(port), "--vehicle-timeout-ms", "2000"])
    text, deadline = "", time.monotonic() + 120
    while time.monotonic() < deadline:
        readable, _, _ = select.select([fd], [], [], 0.1)
        if readable:
            try:
                chunk = os.read(fd, 4096).decode("utf-8", "replace")
            except OSError:
                break
            if not chunk:
                break
            text += chunk
        answer(text, lambda data: os.write(fd, data.encode()))
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    return os.waitstatus_to_exitcode(status), text


def test_the_keyboard_knob_turns_in_half_points_in_a_terminal(tmp_path, emulator):
    study = _real(tmp_path, ONE_DRIVE.replace("MANOEUVRE", "training"))
    directory = study.directory
    study.close()
    done: set[str] = set()

    def answer(text: str, write) -> None:
        if "Enter: start the drive" in text and "start" not in done:
            done.add("start")
            write("\r")
        elif "--- trial" in text and "keys" not in done:
            done.add("keys")
            for _ in range(6):  # six presses of ↑ during the drive: 0 → 3.0 in 0.5 steps
                time.sleep(0.3)
                write("\x1b[A")
        elif "post-hoc rating PR" in text and "pr" not in done:
            done.add("pr")
            write("5\r")
        elif "Enter to confirm" in text and "confirm" not in done:
            done.add("confirm")
            write("\r")
        elif "Repeat this trial?" in text and "quality" not in done:
            done.add("quality")
            write("n\r")

    code, text = _pty_session(directory, emulator.port, answer)
    assert code == 0, text[-2000:]
    with Study.open(directory) as study:
        (trial,) = [t for t in study.trials("R01") if t.status == "completed"]
        recording = read_recording(study.directory / trial.file)
    values = recording["/rating/continuous"]["value"].to_numpy(dtype=float)
    assert values[0] == 0.0 and values[-1] == pytest.approx(3.0)
    assert set(np.round(values * 2, 9)) == {0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0}  # half points
    assert (np.diff(values) >= 0).all()


def _uinput_refusal() -> str | None:
    try:
        import evdev
    except ImportError:
        return "the evdev package is not installed"
    try:
        device = evdev.UInput({evdev.ecodes.EV_ABS: [(evdev.ecodes.ABS_X, evdev.AbsInfo(
            0, 0, 1023, 0, 0, 0))]}, name="cuelab-probe")
    except (OSError, evdev.UInputError) as error:
        return f"/dev/uinput cannot be opened here ({error})"
    device.close()
    return None


UINPUT_REFUSAL = _uinput_refusal()


@pytest.mark.skipif(UINPUT_REFUSAL is not None,
                    reason=f"a virtual uinput device is needed: {UINPUT_REFUSAL}")
def test_an_evdev_knob_axis_is_the_cr_input(tmp_path, emulator):
    import evdev

    axis = evdev.AbsInfo(value=0, min=0, max=1023, fuzz=0, flat=0, resolution=0)
    knob = evdev.UInput({evdev.ecodes.EV_ABS: [(evdev.ecodes.ABS_X, axis)]},
                        name="cuelab-test-knob")
    time.sleep(0.5)  # udev creates the device node
    path = knob.device.path
    stop = threading.Event()

    def turn() -> None:
        value = 0
        while not stop.is_set():
            value = min(1023, value + 5)
            knob.write(evdev.ecodes.EV_ABS, evdev.ecodes.ABS_X, value)
            knob.syn()
            time.sleep(0.01)

    turning = threading.Thread(target=turn, daemon=True)
    turning.start()
    study = _real(tmp_path, ONE_DRIVE.replace("MANOEUVRE", "training"))
    try:
        with Session(study, "R01", _options(emulator.port, knob=f"evdev:{path}"),
                     Console(ScriptedLeader(), quiet(), live_interval_s=0)) as s:
            assert s.run().stopped == "completed"
    finally:
        stop.set()
        turning.join(2)
        knob.close()
    (trial,) = [t for t in study.trials("R01") if t.status == "completed"]
    raw = read_recording(study.directory / trial.file)["/rating/continuous"]["raw"]
    assert (np.diff(raw.to_numpy(dtype=float)) >= 0).all() and raw.iloc[-1] > raw.iloc[0]
    study.close()


def test_a_second_process_for_the_same_participants_session_is_refused_with_its_pid(tmp_path):
    protocol = REALTIME.replace('repetitions = 1\nloop = "open"', 'repetitions = 3\nloop = "open"')
    study = create_study(tmp_path, protocol)
    from tests.study.session_helpers import enrol_synthetic

    enrol_synthetic(study, "P01")
    directory = study.directory
    study.close()
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    runner = "\n".join([
        "import sys",
        "from study.session.runner import SessionOptions, run_session",
        "from tests.study.session_helpers import short_manoeuvre",
        "options = SessionOptions(synthetic=True, progress=False, live_interval_s=0,",
        "                         load_manoeuvre=short_manoeuvre)",
        "result = run_session(sys.argv[1], 'P01', options, resume=sys.argv[2] == 'resume')",
        "print('ended', result.stopped, flush=True)",
    ])
    first = subprocess.Popen([sys.executable, "-c", runner, str(directory), "run"], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env=environment)
    seen = ""
    while "--- trial 2/" not in seen:  # the first process is driving its second trial
        line = first.stdout.readline()
        assert line, seen
        seen += line
    second = subprocess.run([sys.executable, "-c", runner, str(directory), "resume"],
                            cwd=REPO, capture_output=True, text=True, env=environment,
                            timeout=60)
    rest, _ = first.communicate(timeout=120)
    assert second.returncode != 0
    assert re.search(rf"a session is already running for this participant \(process "
                     rf"{first.pid}, started ", second.stderr)
    assert first.returncode == 0 and "ended completed" in rest
    with Study.open(directory) as study:
        trials = [t for t in study.trials("P01") if t.file]
        files = [t.file for t in trials]
        assert len(files) == len(set(files)) and all(t.status == "completed" for t in trials)
        on_disk = {f"recordings/P01/{p.name}" for p in (directory / "recordings" / "P01").iterdir()}
        assert on_disk == set(files)  # every recording is referenced by exactly one trial
        for trial in trials:
            recording = read_recording(study.directory / trial.file)
            metadata = recording.metadata
            assert (metadata.trial_index, metadata.blinded_code) == (trial.index, trial.code)
            if "CR" in trial.ratings:  # the synthetic knob turns in real time too
                assert recording["/rating/continuous"]["value"].notna().all()
