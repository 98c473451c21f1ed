"""study.db deleted during a session: the session stops, `study repair` rebuilds it, and the
resumed study is the one an undisturbed run gives (issue 22, item 3)."""

from __future__ import annotations

import subprocess
import sys
import time

import pandas as pd
import pytest

from analysis.data.load import load_study
from cuelab.cli import main
from tests import REPO
from tests.study.cli.test_session import PROTOCOL

FOUR_DRIVES = PROTOCOL.replace("repetitions = 1", "repetitions = 4")


def _study(tmp_path, name):
    source = tmp_path / "four.toml"
    source.write_text(FOUR_DRIVES, encoding="utf-8")
    folder = tmp_path / name
    assert main(["study", "init", str(source), str(folder), "--seed", "5"]) == 0
    assert main(["participant", "add", str(folder), "S01", "--synthetic"]) == 0
    return folder


def _comparable(folder):
    data = load_study(folder, cache=False, processes=1)
    frames = {}
    for name in ("cr", "pr", "omi", "trials"):
        frame = getattr(data, name)
        frames[name] = frame.drop(columns=[c for c in frame.columns
                                           if "time" in c or c in ("started", "ended", "file",
                                                                   "sha256")])
    return frames


@pytest.mark.slow
def test_a_deleted_store_stops_the_session_and_is_rebuilt_from_the_journal(tmp_path, capsys):
    undisturbed = _study(tmp_path, "undisturbed")
    assert main(["session", "run", str(undisturbed), "S01", "--synthetic", "--fast"]) == 0
    folder = _study(tmp_path, "disturbed")
    capsys.readouterr()

    session = subprocess.Popen(
        [sys.executable, "-m", "cuelab", "session", "run", str(folder), "S01", "--synthetic",
         "--fast"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    recordings = folder / "recordings" / "S01"
    deadline = time.monotonic() + 240
    while len(list(recordings.glob("*.mcap"))) < 2 and session.poll() is None:
        assert time.monotonic() < deadline, "the session never reached its second drive"
        time.sleep(0.05)
    (folder / "study.db").unlink()            # trial 2 is driving
    out, err = session.communicate(timeout=240)
    assert session.returncode == 1, err
    assert "SESSION STOPPED" in out and "study.db" in out and "has disappeared" in out
    assert "cuelab study repair" in out
    assert not (folder / "study.db").exists()
    assert sorted(p.name for p in recordings.glob("*.mcap")) == ["01_Z_r1.mcap", "02_Z_r2.mcap"]

    assert main(["study", "status", str(folder)]) == 2
    assert "cuelab study repair" in capsys.readouterr().err
    assert main(["study", "repair", str(folder)]) == 0
    repaired = capsys.readouterr().out
    assert "study.db is missing; rebuilt study.db" in repaired
    assert "S01: 2/4 trials done" in repaired
    assert main(["study", "repair", str(folder)]) == 0
    assert "nothing to repair" in capsys.readouterr().out

    assert main(["session", "resume", str(folder), "S01", "--synthetic", "--fast"]) == 0
    expected, found = _comparable(undisturbed), _comparable(folder)
    for name, frame in expected.items():
        pd.testing.assert_frame_equal(found[name], frame, obj=name)
