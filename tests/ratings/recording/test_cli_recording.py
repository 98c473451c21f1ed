import json
import subprocess
import sys

import pytest

from cuelab.cli import main
from ratings.recording.metadata import MCA_CONFIG, TrialMetadata
from ratings.recording.recorder import Recorder
from tests import REPO
from tests.ratings.recording.golden.make_golden import GOLDEN, GOLDEN_FORMAT_1
from tests.ratings.trial_data import CALIBRATION, record_trial, trial_messages


@pytest.fixture
def recording(tmp_path):
    return record_trial(tmp_path / "trial.mcap", 3.0, participant="P3", synthetic=True)


def test_clean_recording_exits_0_and_lists_topics(recording, capsys):
    assert main(["recording", "check", str(recording)]) == 0
    out = capsys.readouterr().out
    assert f"{recording}: clean, finished, 3.00 s" in out
    assert "participant P3" in out and "SYNTHETIC" in out
    assert "/sim/actuators" in out and "100.00" in out


def test_json_report(recording, capsys):
    assert main(["recording", "check", str(recording), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    cues = report["topics"]["/sim/cues"]
    assert cues["messages"] == 300 and cues["gaps"] == 0 and cues["invalid"] == 0
    assert cues["rate_hz"] == pytest.approx(100.0) and cues["nominal_rate_hz"] == 100.0
    assert report["topics"]["/rating/section"]["messages"] == 3
    assert report["clean"] and report["lost"] is None and report["problems"] == []


def test_truncated_recording_exits_1_and_says_what_was_lost(recording, tmp_path, capsys):
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["recording", "check", str(cut), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert not report["clean"] and not report["finished"]
    assert report["lost"]["summary"].startswith("trial stopped at t = ")
    assert report["problems"][0]["kind"] == "unfinished"
    assert main(["recording", "check", str(cut)]) == 1
    assert "lost: trial stopped at t = " in capsys.readouterr().out


def test_unreadable_file_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_text("not mcap")
    assert main(["recording", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cuelab: error: {bad}: not an MCAP recording") and err.count("\n") == 1


def test_a_reader_that_closes_the_pipe_ends_the_output_without_a_traceback(recording):
    """``cuelab recording check FILE | head`` (issue 22, item 6): no BrokenPipeError."""
    child = subprocess.Popen(
        [sys.executable, "-m", "cuelab", "recording", "check", str(recording), "--json"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.close()  # as `head` does once it has its lines, before the report is written
    errors = child.stderr.read().decode()
    assert child.wait(timeout=120) == 0 and errors == ""


@pytest.mark.parametrize(("golden", "version"), [(GOLDEN_FORMAT_1, "1"), (GOLDEN, "2")])
def test_both_formats_are_checked(golden, version, capsys):
    assert main(["recording", "check", str(golden), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format_version"] == version and report["clean"]
    assert report["topics"]["/sim/command"]["messages"] == 120


def test_a_study_trial_is_checked_blinded_unless_asked(tmp_path, capsys):
    path = tmp_path / "study-trial.mcap"
    metadata = TrialMetadata(study="s", participant="P1", trial_index=3, condition="MCA_HYB",
                             blinded_code="W", extra={"mca": "hyb", "manoeuvre": "training",
                                                      MCA_CONFIG: json.dumps({"preset": "D.6"})})
    with Recorder(path, metadata, knob_calibration=CALIBRATION) as rec:
        for topic, message in trial_messages(3.0):
            rec.write(topic, message)
    assert main(["recording", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "condition (blinded) (code W)" in out and "hidden in a study trial" in out
    assert "HYB" not in out and "hyb" not in out and "D.6" not in out
    assert main(["recording", "check", str(path), "--json"]) == 0
    blinded = json.loads(capsys.readouterr().out)
    assert blinded["metadata"]["condition"] == "(blinded)" and "mca" not in blinded["metadata"]
    assert blinded["metadata"]["manoeuvre"] == "training" and blinded["mca_config"] is None
    assert main(["recording", "check", str(path), "--unblinded"]) == 0
    out = capsys.readouterr().out
    assert "condition MCA_HYB (code W)" in out and '"preset": "D.6"' in out
