import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import DOF_NAMES
from mca_runtime.offline.ocp import (
    BANDWIDTH,
    HEXAPOD_INPUTS,
    TRIPOD_INPUTS,
    NormalMatrix,
    free_gradient,
    linearise,
    load_offline_weights,
    offline_problem,
    trajectory,
    weight_presets,
)
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import angular_velocity, specific_force

DIM = load_simulator("dim")
DOF = {name: i for i, name in enumerate(DOF_NAMES)}


def _problem(n=7):
    return offline_problem(DIM, np.tile([0, 0, 9.81, 0, 0, 0], (n, 1)), load_offline_weights())


def test_presets_are_the_tables_of_appendix_d():
    assert set(weight_presets()) == {"d4", "d5", "d6"}
    d4, d5, d6 = (load_offline_weights(f"D.{k}") for k in (4, 5, 6))
    assert load_offline_weights("table-d5").name == "d5" and load_offline_weights().name == "d4"
    np.testing.assert_array_equal(d4.q, [0.1, 0.1, 0.1, 0.6, 0.6, 10])
    np.testing.assert_array_equal(d5.q, [0.1, 0.1, 0.7, 1, 1, 70])
    np.testing.assert_array_equal(d6.q, [0.1, 0.1, 0.1, 0.5, 0.5, 1])
    assert d4.r[:, DOF["hexapod_phi"]].tolist() == [3, 25, 0]
    assert d5.r[:, DOF["hexapod_theta"]].tolist() == [10, 25, 0]
    assert d6.r[:, DOF["tripod_psi"]].tolist() == [0.1, 0.2, 0]
    assert d6.r[:, DOF["tripod_x"]].tolist() == [0.02, 0.02, 0.02]


def test_bad_presets_and_files_name_what_is_wrong(tmp_path):
    with pytest.raises(McaConfigError, match=r"no weights preset 'D.9' \(presets: d4, d5, d6\)"):
        load_offline_weights("D.9")
    path = tmp_path / "w.toml"
    text = (
        '[p]\nq = { f_x = 0.1, f_y = 0.1, f_z = 0.1, omega_x = 1, omega_y = 1, omega_z = -1 }\n'
        "[p.r]\n"
        + "".join(f"{n} = {{ position = 1, velocity = 1, acceleration = 0 }}\n" for n in DOF_NAMES)
    )
    path.write_text(text)
    with pytest.raises(McaConfigError, match=r"w.toml: key 'p.q.omega_z': expected a number >= 0"):
        load_offline_weights("p", path)
    path.write_text(text.replace("omega_z = -1", "omega_z = 1").replace("tripod_x", "tripod_q"))
    with pytest.raises(McaConfigError, match=r"key 'p.r': expected the keys tripod_x"):
        load_offline_weights("p", path)


def test_spline_trajectory_is_consistent_and_starts_and_ends_at_rest():
    n = 40
    z = np.random.default_rng(1).normal(size=9 * (n - 2)) * 1e-3
    pos, vel, acc = trajectory(z, n, 0.01)
    np.testing.assert_allclose(np.diff(vel, axis=0), 0.01 * acc[1:], atol=1e-15)
    np.testing.assert_allclose(np.diff(pos, axis=0), 0.005 * (vel[1:] + vel[:-1]), atol=1e-15)
    assert not np.any(pos[0]) and not np.any(vel[0]) and not np.any(acc[0])
    assert not np.any(vel[-1])
    assert np.all(np.abs(acc[1:-1]).max(axis=0) > 0)  # every DoF free in between


def _basis(problem):
    """Dense map from the free variables to every sample's (p, v, a): (N, 27, n_var)."""
    n, nv = problem.n_samples, problem.n_variables
    columns = [np.concatenate(trajectory(e, n, problem.dt), axis=1) for e in np.eye(nv)]
    return np.stack(columns, axis=-1)


def test_band_assembly_equals_dense_normal_matrix_and_gradient():
    problem = _problem()
    basis = _basis(problem)
    rng = np.random.default_rng(2)
    m = rng.normal(size=(problem.n_samples, 27, 27))
    m = m + m.transpose(0, 2, 1)
    dense = np.einsum("kiv,kij,kjw->vw", basis, m, basis)
    matrix = NormalMatrix(problem)
    matrix.add(0, m[:3])  # in two chunks, as the solver assembles it
    matrix.add(3, m[3:])
    band = matrix.band()
    nv = problem.n_variables
    rebuilt = np.zeros((nv, nv))
    for d in range(BANDWIDTH + 1):
        rebuilt[np.arange(d, nv), np.arange(nv - d)] = band[d, : nv - d]
    np.testing.assert_allclose(rebuilt, np.tril(dense), rtol=1e-12, atol=1e-12 * abs(dense).max())
    assert not np.any(np.tril(dense, -BANDWIDTH - 1))
    g = rng.normal(size=(problem.n_samples, 27))
    np.testing.assert_allclose(free_gradient(problem, g), np.einsum("kiv,ki->v", basis, g),
                               rtol=1e-12)


def test_linearisation_matches_finite_differences_of_the_kinematics():
    problem = _problem(12)
    z = np.random.default_rng(3).normal(size=problem.n_variables) * 2e-4
    lin = linearise(problem, z)
    x = lin.states

    def cues(x):
        p, v, a = x[:, :9], x[:, 9:18], x[:, 18:]
        return np.column_stack([specific_force(DIM, p, v, a), angular_velocity(p, v)])

    def actuators(x):
        s = actuator_states(DIM, x[:, :9], x[:, 9:18], x[:, 18:])
        return np.column_stack([s.tripod_length, s.tripod_vel, s.tripod_acc,
                                s.hexapod_length, s.hexapod_vel, s.hexapod_acc])

    h = 1e-6
    for j in range(27):
        e = np.zeros(27)
        e[j] = h
        d_cue = (cues(x + e) - cues(x - e)) / (2 * h)
        d_act = (actuators(x + e) - actuators(x - e)) / (2 * h)
        np.testing.assert_allclose(lin.cue_jacobian[:, :, j], d_cue, atol=2e-6)
        tripod = TRIPOD_INPUTS.index(j) if j in TRIPOD_INPUTS else None
        hexapod = HEXAPOD_INPUTS.index(j) if j in HEXAPOD_INPUTS else None
        np.testing.assert_allclose(
            lin.tripod_jacobian[:, :, tripod] if tripod is not None else 0, d_act[:, :9],
            atol=2e-6)
        np.testing.assert_allclose(
            lin.hexapod_jacobian[:, :, hexapod] if hexapod is not None else 0, d_act[:, 9:],
            atol=2e-6)
    np.testing.assert_allclose(lin.residual + problem.reference, cues(x), atol=1e-12)
