"""``cuelab participant add --synthetic`` and ``cuelab session run | resume`` end to end."""

from __future__ import annotations

import pytest

from cuelab.cli import main
from study.store.folder import Study
from study.synthetic.participant import PlantedParameters, draw_planted
from tests.study.protocol_text import PEARSON_EXCLUSION, study_head

PROTOCOL = study_head("cli", "session command test", 9) + """\
[[conditions]]
name = "FILT"
code = "Z"
mca = "filt"
params = { k_x = 0.2, k_y = 0.3, k_z = 0.3, k_phi = 0.3, k_theta = 0.3, k_psi = 0.3 }

[[phases]]
kind = "block"
name = "main"
conditions = ["FILT"]
repetitions = 1
loop = "open"
manoeuvre = "double-lane-change"
ratings = ["CR", "PR"]
randomization = "full"

""" + PEARSON_EXCLUSION


@pytest.mark.slow
def test_a_synthetic_participant_is_enrolled_and_run_from_the_command_line(tmp_path, capsys):
    source = tmp_path / "cli.toml"
    source.write_text(PROTOCOL, encoding="utf-8")
    folder = tmp_path / "study"
    assert main(["study", "init", str(source), str(folder)]) == 0
    assert main(["participant", "add", str(folder), "S01", "--synthetic"]) == 0
    assert main(["participant", "add", str(folder), "R01", "--age", "30"]) == 0
    out = capsys.readouterr().out
    assert "enrolled synthetic participant S01" in out and "planted: weights" in out

    assert main(["session", "run", str(folder), "S01"]) == 2
    assert "participant S01 is synthetic: run it with --synthetic" in capsys.readouterr().err
    assert main(["session", "run", str(folder), "R01", "--fast"]) == 2
    assert "only synthetic sessions run faster" in capsys.readouterr().err
    assert main(["session", "run", str(folder), "R01", "--synthetic"]) == 2
    assert "participant R01 is real: drop --synthetic" in capsys.readouterr().err

    assert main(["session", "run", str(folder), "S01", "--synthetic", "--fast"]) == 0
    captured = capsys.readouterr()
    assert "code Z" in captured.out and "FILT" not in captured.out
    assert "completed" in captured.out
    assert main(["session", "resume", str(folder), "S01", "--synthetic", "--fast"]) == 2
    assert "nothing to run, status completed" in capsys.readouterr().err
    with Study.open(folder) as study:
        person = study.participant("S01")
        assert person.synthetic and person.status == "completed"
        assert PlantedParameters.from_json(person.planted) == draw_planted(
            study.seed, "S01", study.protocol.knob)
        (trial,) = study.trials("S01")
        assert trial.status == "completed" and trial.file.endswith("01_Z_r1.mcap")
    assert main(["study", "status", str(folder)]) == 0
    assert "S01          synthetic completed" in capsys.readouterr().out
