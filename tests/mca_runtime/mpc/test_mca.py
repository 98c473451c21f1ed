import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError, McaRuntimeError
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.mpc.backends import DaqpBackend, QpSolution
from mca_runtime.mpc.config import mpc_config
from mca_runtime.mpc.mca import (
    ConstantPrediction,
    IdealPrediction,
    MpcMca,
    limit_reference,
)
from mca_runtime.realtime.bench import omi_rms
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.workspace import check_workspace
from tests.mca_runtime.mpc_drives import SMALL, drive, pulse_drive

DEFINITION = load_simulator("dim")
T = 0.01


class FailingAt:
    """DAQP, except that the solves at the given step indices fail (status 'infeasible')."""

    name = "failing"

    def __init__(self, steps):
        self.steps, self.calls, self.inner = set(steps), 0, DaqpBackend()

    def solve(self, problem, warm_start=None):
        solution = self.inner.solve(problem, warm_start)
        self.calls += 1
        if self.calls - 1 in self.steps:
            return QpSolution(None, False, "infeasible", 0, solution.solve_ms)
        return solution


def _mca(backend=None, **params):
    config = mpc_config("mpc", {**SMALL, **params})
    return MpcMca(DEFINITION, config, ConstantPrediction(), backend)


def _assert_continuous(motion):
    pos, vel, acc = motion.pos, motion.vel, motion.acc
    np.testing.assert_allclose(np.diff(pos, axis=0), T * vel[:-1], atol=1e-12)
    translational = [0, 1, 3, 4, 5]
    angular = [2, 6, 7, 8]
    np.testing.assert_allclose(np.diff(vel[:, translational], axis=0),
                               T * acc[:-1, translational], atol=1e-12)
    np.testing.assert_allclose(np.diff(vel[:, angular], axis=0), T * acc[1:, angular],
                               atol=1e-12)


def test_factories_are_registered_and_validate_params():
    mca = make_mca("mpc", DEFINITION, {"horizons": "30,5,10", "solver": "osqp"})
    assert mca.kind == "mpc" and mca.qp.horizons.prediction == 30
    assert mca.backend.name == "osqp"
    with pytest.raises(McaConfigError, match="parameter horizons: expected three integers"):
        make_mca("mpc", DEFINITION, {"horizons": "30,5"})
    with pytest.raises(McaConfigError, match=r"Hu <= Hp .* Hp=10, Hu=20"):
        make_mca("mpc", DEFINITION, {"horizons": "10,20,5"})
    with pytest.raises(McaConfigError, match=r"unknown parameter.*horizon\b"):
        make_mca("mpc", DEFINITION, {"horizon": "1"})
    with pytest.raises(McaConfigError, match="parameter solver: expected one of daqp, osqp"):
        make_mca("mpc", DEFINITION, {"solver": "qpoases"})
    with pytest.raises(McaConfigError, match="unknown preset 'd9'"):
        make_mca("mpc", DEFINITION, {"weights": "d9"})
    with pytest.raises(McaConfigError, match="prediction=ideal needs the pre-recorded"):
        make_mca("opt", DEFINITION, {})


def test_commands_are_consistent_and_within_limits():
    vehicle = pulse_drive(250)
    run = run_streaming(_mca(), vehicle)
    _assert_continuous(run.motion)
    check = check_workspace(DEFINITION, run.motion.pos, run.motion.vel, run.motion.acc)
    assert check.all_in_limits
    assert np.abs(run.motion.pos[:, [0, 1, 2, 6, 7]]).max() > 0.01  # it does move
    assert all(d["status"] == "solved" for d in run.diagnostics)


def test_solver_failure_falls_back_to_the_previous_plan():
    vehicle = pulse_drive(80)
    reference = _mca()
    reference.reset()
    for k in range(40):
        reference.step(vehicle.sample(k))
    plan = reference.planned_inputs
    mca = _mca(FailingAt({40, 41}))
    run = run_streaming(mca, vehicle)
    assert [e.kind for e in run.events] == ["solver_fallback", "solver_fallback"]
    assert run.events[0].detail == {"status": "infeasible"}
    assert [d["fallback"] for d in run.diagnostics[39:43]] == [False, True, True, False]
    expected = run_streaming(_mca(), vehicle).motion
    np.testing.assert_array_equal(run.motion.pos[:41], expected.pos[:41])  # pos[40] is the state
    # The fallback sends the plan of step 39: its inputs for steps 40 and 41.
    np.testing.assert_allclose(run.motion.vel[40, [6, 7, 8, 2]], plan[1, :4], atol=1e-12)
    np.testing.assert_allclose(run.motion.vel[41, [6, 7, 8, 2]], plan[2, :4], atol=1e-12)
    np.testing.assert_allclose(run.motion.acc[41, [3, 4, 5, 0, 1]], plan[2, 4:], atol=1e-12)
    _assert_continuous(run.motion)


def test_an_infeasible_demand_is_survived_with_slack():
    """30 m/s² for 3 s (no reference limitation): the strokes run out, slack keeps it solvable."""
    n = 300
    vehicle = drive(np.column_stack((np.full(n, 30.0), np.full(n, -30.0))), np.full(n, 2.0))
    mca = _mca(reference_limits="no", stroke_margin="0", velocity_margin="0",
               acceleration_margin="0", dof_margin="0")
    run = run_streaming(mca, vehicle)
    statuses = {d["status"] for d in run.diagnostics}
    assert statuses <= {"solved"}, statuses
    assert max(d["slack"] for d in run.diagnostics) > 1e-6  # the constraints had to give
    _assert_continuous(run.motion)
    usage = check_workspace(DEFINITION, run.motion.pos, run.motion.vel, run.motion.acc)
    assert usage.peak_dof_usage.max() < 1.02 and usage.peak_actuator_usage.max() < 1.02


def test_reference_limitation_clips_force_deviation_and_yaw_rate():
    inputs = np.array([[0.5, -0.5, 0.5, 3.0, -2.5, 12.5], [0.0, 0.0, -0.1, 1.0, 1.0, 9.0]])
    limited = limit_reference(inputs, (2.0, np.radians(20)), 9.81)
    np.testing.assert_allclose(limited[0], [0.5, -0.5, np.radians(20), 2.0, -2.0, 11.81])
    np.testing.assert_allclose(limited[1], inputs[1])
    assert limit_reference(inputs, None, 9.81) is inputs


def test_ideal_prediction_reads_the_future_and_holds_the_end():
    vehicle = pulse_drive(50)
    prediction = IdealPrediction(vehicle)
    rows = prediction.predict(vehicle.sample(45), 10)
    np.testing.assert_array_equal(rows[:5, 3:], vehicle.f[45:50])
    np.testing.assert_array_equal(rows[5:, 3:], np.tile(vehicle.f[49], (5, 1)))
    np.testing.assert_array_equal(rows[:5, :3], vehicle.omega[45:50])
    late = pulse_drive(60).sample(55)
    with pytest.raises(McaRuntimeError, match="not in manoeuvre"):
        prediction.predict(late, 10)


def test_opt_sees_the_future_and_cues_better_than_mpc():
    """Ideal prediction pre-positions: lower OMI than the constant prediction on a ramp."""
    t = np.arange(400) * T
    f_x = np.clip((t - 1.0) / 0.5, 0.0, 1.0)  # 0 → 1 m/s² in 0.5 s, then held
    vehicle = drive(np.column_stack((f_x, np.zeros(t.size))))
    params = {"horizons": "100,6,20", "weights": "d3-tuned"}
    errors = {
        kind: omi_rms(vehicle, DEFINITION, run_streaming(
            make_mca(kind, DEFINITION, params, vehicle), vehicle).motion)["f_x"]
        for kind in ("mpc", "opt")
    }
    assert errors["opt"] < errors["mpc"] < 0.6 * np.sqrt(np.mean(f_x**2))
