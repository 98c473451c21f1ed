import numpy as np
import pytest

from mca_runtime.offline.ipm import IpmSettings, solve_ipm
from mca_runtime.offline.ocp import load_offline_weights, offline_problem, quantities
from mca_runtime.simulator.workspace import check_workspace
from tests.mca_runtime.offline.offline_problems import (
    reference_solve,
    step_reference,
    tight_definition,
)

WEIGHTS = load_offline_weights("D.5")
N = 12


def _active(problem, result, tolerance=1e-4):
    values = quantities(problem, result.pos, result.vel, result.acc)
    margin = np.minimum(values - problem.lower, problem.upper - values) / problem.scale
    return {problem.names[j] for j in np.flatnonzero((margin < tolerance).any(axis=0))}


@pytest.mark.slow
def test_equals_an_independent_slsqp_solve_with_active_nonlinear_constraints(tmp_path):
    definition = tight_definition(tmp_path)
    reference = step_reference(N)
    problem = offline_problem(definition, reference, WEIGHTS)
    ours = solve_ipm(problem, IpmSettings(tolerance=1e-10))
    assert ours.status == "converged"
    active = _active(problem, ours)
    assert "tripod_y.acceleration" in active
    assert any(name.startswith("hexapod.legs") for name in active)  # nonlinear constraints
    objective, pos, vel, acc = reference_solve(definition, reference, WEIGHTS.q, WEIGHTS.r)
    assert ours.objective == pytest.approx(objective, rel=1e-9)
    np.testing.assert_allclose(ours.acc, acc, atol=1e-4)
    np.testing.assert_allclose(ours.vel, vel, atol=1e-6)
    np.testing.assert_allclose(ours.pos, pos, atol=1e-8)


def test_tightening_a_limit_changes_the_solution_and_is_respected(tmp_path):
    reference = step_reference(N)
    results = {}
    for limit in (1.0, 0.6):
        definition = tight_definition(tmp_path, tripod_y_acc=limit, name=f"y{limit}")
        problem = offline_problem(definition, reference, WEIGHTS)
        result = solve_ipm(problem, IpmSettings(tolerance=1e-9))
        check = check_workspace(definition, result.pos, result.vel, result.acc)
        assert check.all_in_limits
        assert np.abs(result.acc[:, 1]).max() <= 0.999 * limit + 1e-12
        assert all(record.violation == 0.0 for record in result.history)
        results[limit] = result
    assert np.abs(results[1.0].acc[:, 1]).max() > 0.7  # the looser limit allowed more
    assert results[0.6].objective > results[1.0].objective * 1.01
    assert np.abs(results[0.6].acc - results[1.0].acc).max() > 0.1


def test_history_shows_convergence_to_the_tolerance(tmp_path):
    problem = offline_problem(tight_definition(tmp_path), step_reference(N), WEIGHTS)
    seen = []
    result = solve_ipm(problem, IpmSettings(tolerance=1e-8), progress=seen.append)
    assert list(result.history) == seen and result.iterations == len(seen) - 1
    assert result.history[0].objective > 2 * result.objective  # from the neutral pose
    last = result.history[-1]
    assert last.gap <= 1e-8 and last.stationarity <= 1e-4
    assert result.objective == pytest.approx(last.objective)
    capped = solve_ipm(problem, IpmSettings(tolerance=1e-8, max_iterations=2))
    assert capped.status == "max_iterations" and capped.iterations == 2
