import json
import struct

import numpy as np

from cuelab.cli import main
from mca_runtime.manoeuvres.drive_csv import export_csv
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.realtime.bench import bench_mca
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from tests.mca_runtime.mpc_drives import SMALL, pulse_drive
from tests.mca_runtime.test_process_tuning import stand_in_device

DEFINITION = load_simulator("dim")


def test_bench_reports_timing_omi_and_limits_of_the_run():
    vehicle = pulse_drive(150)
    result = bench_mca(DEFINITION, vehicle, "mpc", SMALL)
    json.dumps(result)  # JSON-serialisable
    assert result["steps"] == vehicle.n
    assert result["solver_status"] == {"solved": vehicle.n}
    for key in ("step_ms", "step_cpu_ms", "model_update_ms", "qp_build_ms", "solve_ms"):
        stats = result[key]
        assert 0 < stats["p50"] <= stats["p99"] <= stats["max"]
    assert result["qp"]["horizons"] == [24, 4, 8] and result["qp"]["solver"] == "daqp"
    motion = run_streaming(make_mca("mpc", DEFINITION, SMALL), vehicle).motion  # same commands
    simulated = cues(DEFINITION, motion)
    expected = np.sqrt(np.mean((vehicle.f - simulated.f) ** 2, axis=0))
    np.testing.assert_allclose([result["omi_rms"][k] for k in ("f_x", "f_y", "f_z")], expected)
    assert result["limits"]["in_limits"]
    assert 0 < result["limits"]["max_actuator_usage"]["position"] < 1


def test_cli_bench_prints_json(tmp_path, capsys):
    path = export_csv(pulse_drive(60), tmp_path / "pulse.csv")
    status = main(["mca", "bench", "--manoeuvre", str(path), "--horizons", "24,4,8",
                   "--solver", "osqp", "--json"])
    assert status == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] == 60 and result["qp"]["solver"] == "osqp"
    assert result["params"] == {"horizons": "24,4,8", "solver": "osqp"}
    assert result["qp"]["horizons"] == [24, 4, 8]  # the parameters reached the MCA
    assert result["solver_status"] == {"solved": 60} and result["limits"]["in_limits"]


def test_cli_bench_rejects_a_malformed_param(tmp_path, capsys):
    path = export_csv(pulse_drive(20), tmp_path / "pulse.csv")
    assert main(["mca", "bench", "--manoeuvre", str(path), "--param", "horizons"]) == 2
    assert "--param: expected KEY=VALUE, got 'horizons'" in capsys.readouterr().err


def test_cli_bench_takes_the_cpu_latency_request_only_for_a_paced_run(tmp_path, capsys,
                                                                     monkeypatch):
    path = export_csv(pulse_drive(20), tmp_path / "pulse.csv")
    assert main(["mca", "bench", "--manoeuvre", str(path), "--cpu-latency-us", "0"]) == 2
    assert "--cpu-latency-us: only with --realtime" in capsys.readouterr().err
    device = stand_in_device(monkeypatch, tmp_path)
    assert main(["mca", "bench", "--manoeuvre", str(path), "--mca", "filt", "--realtime",
                 "--cpu-latency-us", "25", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["mode"] == "realtime" and result["cpu_latency_us"] == 25
    assert result["steps"] == 20 and result["machine"]["steal_s"] >= 0
    assert device.read_bytes() == struct.pack("=i", 25)
