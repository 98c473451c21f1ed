import re

import protocols
from cuelab.cli import main
from study.store.folder import Study


def test_init_plan_status_participant_add(tmp_path, capsys):
    folder = tmp_path / "ch7"
    assert main(["study", "init", "thesis-ch7", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "created" in out and "study seed 7" in out
    assert "missing: " in out and "MCA_BM_thesis-urban.mcap" in out
    assert sorted(p.name for p in folder.iterdir()) == ["protocol.toml", "recordings",
                                                       "study.db"]

    for k in range(1, 7):
        args = ["participant", "add", str(folder), f"P{k:02d}", "--age", "30",
                "--gender", "male", "--experience", "1-3", "--mileage", "15000",
                "--licence", "yes"]
        assert main(args) == 0
    assert main(["participant", "add", str(folder), "S01", "--synthetic"]) == 0
    out = capsys.readouterr().out
    assert "enrolled synthetic participant S01 (#7), 11 trials planned" in out

    assert main(["study", "plan", str(folder)]) == 0
    out = capsys.readouterr().out
    with Study.open(folder) as study:
        people = study.participants()
        for person in people:
            codes = " ".join(study.plan(person.id).block_codes("main"))
            assert re.search(rf"^{person.id} .*main: {codes}$", out, re.M)
    table = out[out.index("block 'main'"):].splitlines()
    assert "full, 7 participants" in table[0]
    rows = {line.split()[0]: [int(n) for n in line.split()[1:]] for line in table[2:5]}
    assert set(rows) == {"K", "R", "T"}
    assert [sum(col) for col in zip(*rows.values(), strict=True)] == [7] * 9  # one per position
    assert all(sum(row) == 7 * 3 for row in rows.values())  # 3 repetitions each

    assert main(["participant", "drop", str(folder), "P02", "--reason", "sickness"]) == 0
    capsys.readouterr()
    assert main(["study", "status", str(folder)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"P02\s+real\s+dropped out\s+0/11\s+0\s+0\s+0\s+11", out)
    assert re.search(r"S01\s+synthetic\s+not started\s+0/11", out)
    assert "to run: 11 trial(s): 1 " in out  # every trial not done is listed


def test_user_errors_exit_2_with_one_clear_line(tmp_path, capsys):
    folder = tmp_path / "ch8"
    assert main(["study", "init", "thesis-ch8", str(folder)]) == 0
    assert main(["participant", "add", str(folder), "P01"]) == 0
    capsys.readouterr()
    assert main(["participant", "add", str(folder), "P01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cuelab: error: ") and "'P01': expected a new id" in err
    assert main(["study", "init", "thesis-ch8", str(folder)]) == 2
    assert "expected a new or empty folder" in capsys.readouterr().err
    assert main(["study", "init", "no-such-study", str(tmp_path / "x")]) == 2
    assert "expected an existing .toml file or a shipped study" in capsys.readouterr().err
    assert main(["study", "status", str(tmp_path / "missing")]) == 2
    assert "expected protocol.toml" in capsys.readouterr().err


def test_init_refuses_unknown_manoeuvres(tmp_path, capsys):
    text = protocols.data_path("studies", "thesis-ch6.toml").read_text(encoding="utf-8")
    assert 'manoeuvre = "training"' in text
    source = tmp_path / "unshipped.toml"
    source.write_text(text.replace('manoeuvre = "training"', 'manoeuvre = "no-such-drive"', 1),
                      encoding="utf-8")
    assert main(["study", "init", str(source), str(tmp_path / "ch6")]) == 2
    err = capsys.readouterr().err
    assert "phases[0].manoeuvre: expected a shipped manoeuvre" in err
    assert '"no-such-drive"' in err
    assert not (tmp_path / "ch6").exists()
