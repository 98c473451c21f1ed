import re

from cuelab.cli import main
from tests.mca_runtime.simulator.test_definition import SECOND_SIMULATOR


def test_sim_check_reports_the_dim_workspace(capsys):
    assert main(["sim", "check"]) == 0
    out = capsys.readouterr().out
    assert "simulator 'dim'" in out and "sha256 " in out
    assert re.search(r"tripod_psi +±25 °", out)
    assert re.search(r"hexapod_theta +92\.0 % +77\.5 %", out)  # single-DoF stroke usage
    assert "EXCEEDS" not in out  # every single-DoF excursion fits
    assert re.search(r"hexapod position [+-]{6}: hexapod\.legs\[\d\] length .* above the max", out)
    assert re.search(r"hexapod: 1\.\d\d-3\.\d\d within the strokes", out)
    assert out.rstrip().endswith("OK: dim.toml is a valid simulator definition")


def test_sim_check_accepts_a_file_and_rejects_a_bad_one_in_one_line(tmp_path, capsys):
    good = tmp_path / "mini.toml"
    good.write_text(SECOND_SIMULATOR)
    assert main(["sim", "check", str(good)]) == 0
    assert "simulator 'mini'" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(SECOND_SIMULATOR.replace("gravity = 9.80665", "gravity = -1"))
    assert main(["sim", "check", str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"cuelab: error: {bad}: gravity: expected a positive number, got -1\n"


def test_sim_check_rejects_a_singular_hexapod(tmp_path, capsys):
    # All upper joints at the platform origin: the legs meet in one point and cannot resist
    # rotations about it (an internal singularity, eq. 2.40).
    tripod, hexapod = SECOND_SIMULATOR.split("[hexapod]")
    hexapod = re.sub(r"upper = \[[^\]]*\]", "upper = [0.0, 0.0, 0.0]", hexapod)
    path = tmp_path / "singular.toml"
    path.write_text(tripod + "[hexapod]" + hexapod)
    assert main(["sim", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "singular.toml: hexapod: the Jacobian is singular" in err
