"""``cuelab demo``: argument and folder checks (the whole demo takes minutes: `make demo`)."""

from cuelab.cli import main


def test_demo_refuses_bad_counts(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--participants", "0"]) == 2
    assert "--participants: expected 1-99, found 0" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "d"), "--processes", "0"]) == 2
    assert "--processes: expected at least 1" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_demo_never_takes_over_another_folder(tmp_path, capsys):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    assert main(["demo", "--out", str(other)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "expected a new or empty folder" in error[-1]
    assert (other / "mine.txt").read_text() == "keep"


def test_demo_continues_only_its_own_study(tmp_path, capsys):
    from study.store.folder import Study

    folder = tmp_path / "ch6"
    Study.create("thesis-ch6", folder).close()
    assert main(["demo", "--out", str(folder)]) == 2
    assert "expected a thesis-ch7 study with seed 7 to continue, found thesis-ch6" in (
        capsys.readouterr().err)
