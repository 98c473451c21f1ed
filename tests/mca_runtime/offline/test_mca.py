import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.offline.mca import (
    OfflineMca,
    OfflineMcaConfig,
    parse_offline_params,
    solve_offline,
)
from mca_runtime.offline.ocp import load_offline_weights
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from tests.mca_runtime.offline.offline_problems import excerpt

DIM = load_simulator("dim")
# 3 s of the roundabout: strong braking into a 30 °/s turn
DRIVE = excerpt(load_manoeuvre("thesis-urban"), 76.0, 79.0, name="roundabout-excerpt")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("mca-off-cache")


def _mca(cache, **extra):
    return make_mca("off", DIM, {"cache_dir": str(cache), **extra}, DRIVE)


def test_playback_is_the_solved_trajectory_within_every_limit(cache):
    mca = _mca(cache)
    run = run_streaming(mca, DRIVE)
    solution = mca.solution
    np.testing.assert_array_equal(run.motion.pos, solution.motion.pos)
    np.testing.assert_array_equal(run.motion.acc, solution.motion.acc)
    assert check_workspace(DIM, run.motion.pos, run.motion.vel, run.motion.acc).all_in_limits
    first = run.diagnostics[0]
    assert first["status"] == "converged" and first["weights"] == "d4"
    assert all(isinstance(v, bool | int | float | str) for v in first.values())  # scalars
    iterations = first["iterations"]
    history = [d["iteration_objective"] for d in run.diagnostics[: iterations + 1]]
    assert [d["iteration"] for d in run.diagnostics[: iterations + 1]] == list(
        range(iterations + 1))
    assert history[-1] == pytest.approx(first["objective"]) and history[0] > history[-1]
    assert all(d["iteration_violation"] == 0.0 for d in run.diagnostics[: iterations + 1])
    assert run.diagnostics[iterations + 1] == {"index": iterations + 1}
    # the braking is cued: the longitudinal error is well below standing still's
    f_x = cues(DIM, run.motion).f[:, 0]
    assert np.sqrt(np.mean((f_x - DRIVE.f[:, 0]) ** 2)) < 0.8 * np.sqrt(np.mean(DRIVE.f[:, 0] ** 2))


def test_a_second_solve_of_the_same_problem_comes_from_the_cache(cache):
    first = _mca(cache).solution
    again = _mca(cache).solution
    assert again.cached and again.key == first.key
    np.testing.assert_array_equal(again.motion.vel, first.motion.vel)
    other = _mca(cache, preset="D.6").solution
    assert other.key != first.key and not other.cached
    assert not np.allclose(other.motion.pos, first.motion.pos)


def test_parameters_are_checked_by_name():
    config = parse_offline_params({"preset": "D.6", "tolerance": "1e-7", "cache": "false"})
    assert config == OfflineMcaConfig(preset="D.6", tolerance=1e-7, cache=False)
    with pytest.raises(McaConfigError, match="unknown parameter 'grid'"):
        parse_offline_params({"grid": "0.05"})
    with pytest.raises(McaConfigError, match="'max_iterations': expected an integer, got 'x'"):
        parse_offline_params({"max_iterations": "x"})
    with pytest.raises(McaConfigError, match=r"'margin': expected 0 <= margin < 0\.5"):
        parse_offline_params({"margin": "0.7"})
    with pytest.raises(McaConfigError, match="needs the pre-recorded manoeuvre"):
        make_mca("off", DIM, {})


def test_after_the_end_the_final_pose_is_held_at_rest():
    reference = np.column_stack([DRIVE.f, DRIVE.omega])[:80]
    config = OfflineMcaConfig(cache=False)
    solution = solve_offline(DIM, reference, DRIVE.t[:80], config, progress=False)
    assert not np.any(solution.motion.vel[-1])
    mca = OfflineMca(solution, config, load_offline_weights(config.preset))
    late = mca.step(DRIVE.sample(100))
    np.testing.assert_array_equal(late.command.pos, solution.motion.pos[-1])
    assert not np.any(late.command.vel) and not np.any(late.command.acc)
