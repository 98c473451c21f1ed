import contextlib
import io
from dataclasses import replace

import numpy as np
import pytest

from cuelab.cli import main
from mca_runtime.exceptions import McaConfigError, ReferenceDatabaseError
from mca_runtime.hybrid.reference_db import load_reference, reference_inputs, save_reference
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.recording.reader import read_recording

DIM = load_simulator("dim")
COURSE = "double-lane-change"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """`cuelab mca reference build` of the double lane change, drivers 0 and 1."""
    folder = tmp_path_factory.mktemp("hyb")
    path = folder / "dlc-0-1.npz"
    stdout = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(stdout):
        patch.setenv("CUELAB_CACHE_DIR", str(folder / "cache"))
        status = main(["mca", "reference", "build", COURSE, "--drivers", "0-1",
                       "--out", str(path)])
    assert status == 0
    assert "drivers [0, 1]" in stdout.getvalue() and "MCA_OFF: converged" in stdout.getvalue()
    return path


@pytest.mark.slow
def test_the_database_holds_the_average_driver_and_its_optimal_trajectory(reference):
    db = load_reference(reference)
    assert db.course == COURSE and db.drivers == (0, 1) and db.preset == "d6"
    assert db.simulator_sha256 == DIM.sha256
    # eq. 8.3: no longitudinal, vertical or pitch input; lateral and yaw from the average
    np.testing.assert_array_equal(db.reference, reference_inputs(db.vehicle, DIM.gravity))
    assert not np.any(db.reference[:, [0, 4]]) and np.all(db.reference[:, 2] == DIM.gravity)
    assert np.abs(db.reference[:, 1]).max() > 3.0  # the lane changes
    check = check_workspace(DIM, db.motion.pos, db.motion.vel, db.motion.acc)
    assert check.all_in_limits
    assert max(check.peak_usage().values()) <= 1.0 - db.reserve + 1e-9  # the reserve is kept
    f_y = cues(DIM, db.motion).f[:, 1]
    assert np.corrcoef(f_y, db.reference[:, 1])[0, 1] > 0.8  # the lateral cue is tracked


def test_a_damaged_or_existing_file_is_refused(reference, tmp_path):
    db = load_reference(reference)
    with pytest.raises(ReferenceDatabaseError, match="exists; not overwritten"):
        save_reference(db, reference)
    copy = tmp_path / "copy.npz"
    save_reference(replace(db, motion=replace(db.motion, pos=db.motion.pos + 1e-9)), copy)
    with pytest.raises(ReferenceDatabaseError, match="does not match its sha256"):
        load_reference(copy)
    with pytest.raises(ReferenceDatabaseError, match="no such reference database"):
        load_reference(tmp_path / "none.npz")


def test_fusion_with_the_reference_driver_itself_reproduces_the_reference_motion(reference):
    db = load_reference(reference)
    # the average driver with nothing the reference leaves to the filter MCA: no
    # longitudinal, vertical or pitch motion — the correction's input is zero
    online = replace(db.vehicle, name="average-driver",
                     f=np.column_stack([np.zeros(db.n), db.vehicle.f[:, 1],
                                        np.full(db.n, DIM.gravity)]),
                     omega=db.vehicle.omega * [1.0, 0.0, 1.0])
    mca = make_mca("hyb", DIM, {"reference": str(reference)}, online)
    run = run_streaming(mca, online)
    index = np.array([d["match_index"] for d in run.diagnostics])
    np.testing.assert_allclose(index, np.arange(db.n), atol=1e-6)  # matched one to one
    assert not run.events  # the supervision did not intervene
    for level in ("pos", "vel", "acc"):
        expected = getattr(db.motion, level) + getattr(db.prepositioning, level)
        np.testing.assert_allclose(getattr(run.motion, level), expected, atol=1e-9)


@pytest.mark.slow
def test_another_driver_is_cued_within_every_limit_and_better_laterally(reference):
    online = load_manoeuvre(f"{COURSE}@3")
    hybrid = run_streaming(make_mca("hyb", DIM, {"reference": str(reference)}, online), online)
    assert check_workspace(DIM, hybrid.motion.pos, hybrid.motion.vel,
                           hybrid.motion.acc).all_in_limits
    index = np.array([d["match_index"] for d in hybrid.diagnostics])
    assert np.all(np.diff(index) >= 0) and np.max(np.diff(index)) <= 4.0
    db = load_reference(reference)
    assert db.vehicle.s[int(index[-1])] > db.vehicle.s[-1] - 1.0  # matched to the end
    filt = run_streaming(make_mca("filt", DIM, {}, online), online)

    def rms_f_y(run):
        return np.sqrt(np.mean((cues(DIM, run.motion).f[:, 1] - online.f[:, 1]) ** 2))

    assert rms_f_y(hybrid) < rms_f_y(filt)


def test_bad_setups_are_refused_with_one_clear_line(reference, tmp_path, capsys):
    with pytest.raises(McaConfigError, match=r"online driver 1 .* reference drivers \[0, 1\]"):
        make_mca("hyb", DIM, {"reference": str(reference)}, load_manoeuvre(f"{COURSE}@1"))
    with pytest.raises(McaConfigError, match="another course"):
        make_mca("hyb", DIM, {"reference": str(reference)}, load_manoeuvre("roundabout@3"))
    with pytest.raises(McaConfigError, match="needs its reference database"):
        make_mca("hyb", DIM, {})
    out = tmp_path / "x.mcap"
    status = main(["mca", "run", "--mca", "hyb", "--manoeuvre", f"{COURSE}@0",
                   "--reference", str(reference), "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "online driver 0" in err
    assert not out.exists()
    status = main(["mca", "reference", "build", COURSE, "--drivers", "0,0", "--out",
                   str(tmp_path / "r.npz")])
    assert status == 2 and "distinct" in capsys.readouterr().err


def test_mca_run_records_the_hybrid_mca(reference, tmp_path, capsys):
    out = tmp_path / "hyb.mcap"
    status = main(["mca", "run", "--mca", "hyb", "--manoeuvre", f"{COURSE}@2",
                   "--reference", str(reference), "--out", str(out)])
    assert status == 0 and out.exists()
    assert "in limits: all" in capsys.readouterr().out
    # the recording holds the hybrid MCA's commands for that driver, as computed directly
    recording = read_recording(out, full_validation=True)
    assert recording.clean and recording.metadata.extra["mca"] == "hyb"
    online = load_manoeuvre(f"{COURSE}@2")
    direct = run_streaming(make_mca("hyb", DIM, {"reference": str(reference)}, online), online)
    for level in ("pos", "vel", "acc"):
        recorded = np.concatenate([recording.array("/sim/command", f"tripod.{level}"),
                                   recording.array("/sim/command", f"hexapod.{level}")], axis=1)
        np.testing.assert_array_equal(recorded, getattr(direct.motion, level))
    status = main(["mca", "reference", "show", str(reference)])
    shown = capsys.readouterr().out
    assert status == 0 and "drivers [0, 1]" in shown and "pre-positioning events" in shown
