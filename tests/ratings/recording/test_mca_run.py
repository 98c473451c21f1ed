import contextlib
import hashlib
import io
import json
import re

import numpy as np
import pytest

import protocols
from cuelab.cli import main
from mca_runtime.filter.supervision import MODES
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import MCA_FACTORIES, make_mca
from mca_runtime.motion import SimMotion
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.recording.reader import read_recording

MANOEUVRE = "double-lane-change"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One `cuelab mca run` of the double lane change at the ch. 3.7.2 scaling."""
    out = tmp_path_factory.mktemp("run") / "dlc.mcap"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        status = main(["mca", "run", "--mca", "filt", "--manoeuvre", MANOEUVRE,
                       "--param", "preset=ch3.7.2", "--out", str(out)])
    assert status == 0
    return out, read_recording(out), stdout.getvalue()


def _command(rec):
    t = rec.array("/sim/command", "t")
    pos, vel, acc = (
        np.concatenate((rec.array("/sim/command", f"tripod.{level}"),
                        rec.array("/sim/command", f"hexapod.{level}")), axis=1)
        for level in ("pos", "vel", "acc")
    )
    return SimMotion(t=t, pos=pos, vel=vel, acc=acc)


def test_recorded_cues_are_the_kinematics_of_the_recorded_command(recorded):
    _, rec, _ = recorded
    assert rec.clean and rec.finished
    dim = load_simulator("dim")
    command = _command(rec)
    expected = cues(dim, command)
    np.testing.assert_allclose(rec.array("/sim/cues", "f"), expected.f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.array("/sim/cues", "omega"), expected.omega, rtol=0,
                               atol=1e-12)
    states = actuator_states(dim, command.pos, command.vel, command.acc)
    for mechanism in ("tripod", "hexapod"):
        for level, name in (("length", "length"), ("vel", "vel"), ("acc", "acc")):
            np.testing.assert_allclose(rec.array("/sim/actuators", f"{mechanism}.{level}"),
                                       getattr(states, f"{mechanism}_{name}"), atol=1e-12)
    check = check_workspace(dim, command.pos, command.vel, command.acc)
    assert check.all_in_limits
    assert np.all(rec.array("/sim/actuators", "in_limits"))


def test_recording_holds_the_vehicle_metadata_events_and_diagnostics(recorded):
    _, rec, _ = recorded
    vehicle = load_manoeuvre(MANOEUVRE)
    np.testing.assert_allclose(rec.array("/vehicle/motion", "f"), vehicle.f, atol=1e-12)
    np.testing.assert_allclose(rec.array("/vehicle/motion", "t"), vehicle.t, atol=1e-12)
    meta = rec.metadata
    assert meta.simulator_sha256 == load_simulator("dim").sha256
    assert meta.study == "" and meta.participant == ""
    assert meta.extra["mca"] == "filt" and meta.extra["manoeuvre"] == MANOEUVRE
    assert meta.extra["mca_params"] == '{"preset": "ch3.7.2"}'
    assert meta.software_version.startswith("cuelab ")
    step_ms = rec.array("/mca/diagnostics", "step_ms")
    assert step_ms.size == vehicle.n and np.all(step_ms > 0)
    assert set(rec["/mca/diagnostics"]["tripod_mode"]) <= set(MODES)


def test_summary_reports_the_omi_of_the_recording(recorded):
    _, rec, printed = recorded
    omi = np.concatenate((rec.array("/vehicle/motion", "f") - rec.array("/sim/cues", "f"),
                          rec.array("/vehicle/motion", "omega") - rec.array("/sim/cues", "omega")),
                         axis=1)
    rms = np.sqrt(np.mean(omi**2, axis=0))
    row = re.search(r"OMI rms \(rest\)(.*)", printed).group(1)
    shown = [float(x) for x in re.findall(r"([0-9.]+) \([0-9.]+\)", row)]
    np.testing.assert_allclose(shown, rms, atol=5e-5)
    rest = [float(x) for x in re.findall(r"[0-9.]+ \(([0-9.]+)\)", row)]
    gravity = load_simulator("dim").gravity
    at_rest = np.concatenate((rec.array("/vehicle/motion", "f") - [0.0, 0.0, gravity],
                              rec.array("/vehicle/motion", "omega")), axis=1)
    np.testing.assert_allclose(rest, np.sqrt(np.mean(at_rest**2, axis=0)), atol=5e-5)
    assert "perceived OMI rms (rest)" in printed and "false cues [% of time]" in printed
    assert "eq. 5.5 terms" in printed
    events = len(rec["/trial/events"])
    assert ("events: none" in printed) == (events == 0)
    assert "in limits: all 2996 samples" in printed
    assert re.search(r"DoF: position [0-9.]+ \(\w+\), velocity", printed)
    assert re.search(r"actuator: stroke [0-9.]+ \([\w.\[\]]+\)", printed)


def test_recording_carries_the_resolved_mca_configuration(recorded):
    """Provenance round trip: what the file says is what the same MCA resolves to now."""
    out, rec, _ = recorded
    stored = rec.metadata.mca_config
    made = make_mca("filt", load_simulator("dim"), {"preset": "ch3.7.2"})
    assert stored == json.loads(json.dumps(made.resolved_config()))
    assert stored["preset"] == "ch3.7.2" and stored["config"]["scaling"]["k_y"] == 0.6
    defaults = protocols.data_path("mca", "filter-defaults.toml").read_bytes()
    assert stored["files"] == {"filter-defaults.toml": hashlib.sha256(defaults).hexdigest()}
    checked = io.StringIO()
    with contextlib.redirect_stdout(checked):
        main(["recording", "check", str(out)])
    assert "MCA configuration:" in checked.getvalue()
    assert '"preset": "ch3.7.2"' in checked.getvalue()


def test_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"keep")
    status = main(["mca", "run", "--mca", "filt", "--manoeuvre", MANOEUVRE, "--out", str(out)])
    assert status == 2
    assert "exists; refusing to overwrite" in capsys.readouterr().err
    assert out.read_bytes() == b"keep"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--param", "k_q=1"], r"unknown MCA filt parameter 'k_q'; known: preset, scaling"),
        (["--param", "k_x=abc"], r"MCA filt parameter 'k_x': expected a number in \[0, 1\]"),
        (["--param", "k_x"], r"--param 'k_x': expected NAME=VALUE"),
        (["--param", "k_x=0.1", "--param", "k_x=0.2"], r"--param 'k_x' is given twice"),
        (["--reference", "ref.npz"], r"unknown MCA filt parameter 'reference'"),
        (["--sim", "nope"], r"nope: no shipped simulator definition"),
    ],
)
def test_bad_input_gives_one_clear_line(tmp_path, capsys, args, message):
    out = tmp_path / "x.mcap"
    status = main(["mca", "run", "--mca", "filt", "--manoeuvre", MANOEUVRE, *args,
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert re.search(message, err)
    assert err.count("\n") == 1 and err.startswith("cuelab: error: ")
    assert not out.exists()


def test_an_unregistered_kind_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.delitem(MCA_FACTORIES, "hyb", raising=False)
    out = tmp_path / "x.mcap"
    status = main(["mca", "run", "--mca", "hyb", "--manoeuvre", MANOEUVRE, "--out", str(out)])
    assert status == 2
    assert "unknown MCA kind 'hyb'; known kinds: " in capsys.readouterr().err
    assert not out.exists()
