import numpy as np
import pytest
import quadprog

from mca_runtime.exceptions import McaConfigError
from mca_runtime.mpc.backends import DaqpBackend, OsqpBackend, QpProblem
from mca_runtime.mpc.config import mpc_config
from mca_runtime.mpc.model import (
    KIN,
    PredictionModel,
    dof_acceleration,
    dof_position,
    dof_velocity,
    gravity_offset,
)
from mca_runtime.mpc.qp import CondensedMpcQp, Horizons
from mca_runtime.mpc.weights import load_weights
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.vestibular.dynamics import state_space
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR
from tests.mca_runtime.mpc.test_model import _direct_input_matrices

DEFINITION = load_simulator("dim")
G = DEFINITION.gravity
HORIZONS = Horizons(24, 4, 8)
T = 0.01


def _qp(weights="d3", horizons=HORIZONS):
    config = mpc_config("mpc", {})
    model = PredictionModel.create(G)
    return CondensedMpcQp(model, DEFINITION, horizons, load_weights(weights, DEFINITION),
                          config.constraints)


def _state(rng, scale=0.2):
    """A random model state: vestibular states and a pose within the workspace."""
    x = PredictionModel.create(G).rest_state()
    x[:12] += rng.normal(0, 0.05, 12)
    x[KIN] += rng.uniform(-scale, scale, 14) * np.r_[0.5, 0.5, 0.5, 0.5, 0.3, 0.5, 0.3, 0.5,
                                                      0.3, 0.5, 1, 1, 1, 1]
    return x


def _simulate(x, u_prev, changes, hp, hu):
    """Step the linear model of eq. 5.25 (angles of x held) with u_i = u_prev + Σ Δu."""
    d = x[KIN]
    b_pred, d_pred = _direct_input_matrices(d[:4])
    model = PredictionModel.create(G)
    offset = np.zeros(26)
    offset[6:12] = state_space(MPC_OTOLITH)[1] @ gravity_offset(d[:4], G)
    c = model.c_pred
    y_offset = np.zeros(20)  # D_oto = 0: the gravity offset reaches ŷ through the states only
    states, outputs, inputs = [], [], []
    u = u_prev.copy()
    for i in range(hp):
        if i < hu:
            u = u + changes[i]
        outputs.append(c @ x + d_pred @ u + y_offset)
        states.append(x)
        inputs.append(u.copy())
        x = model.a_d @ x + T * (b_pred @ u + offset)
    return np.array(outputs), np.array(inputs)


def _vehicle_reference(x_vehicle, u_vehicle):
    """ŷ_V by stepping the Euler-discretised vestibular models (eq. 5.11, 5.32)."""
    a_s, b_s, c_s, d_s = state_space(MPC_SEMICIRCULAR)
    a_o, b_o, c_o, d_o = state_space(MPC_OTOLITH)
    xs, xo = x_vehicle[:6].copy(), x_vehicle[6:].copy()
    out = []
    for u in u_vehicle:
        out.append(np.r_[c_s @ xs + d_s @ u[:3], c_o @ xo + d_o @ u[3:]])
        xs, xo = xs + T * (a_s @ xs + b_s @ u[:3]), xo + T * (a_o @ xo + b_o @ u[3:])
    return np.array(out)


def _objective(qp, x, u_prev, x_vehicle, u_vehicle, changes):
    """Eq. 5.37 evaluated on the simulated trajectory."""
    hp, hu = qp.horizons.prediction, qp.horizons.control
    y, u = _simulate(x, u_prev, changes, hp, hu)
    y_v = _vehicle_reference(x_vehicle, u_vehicle)
    w = qp.weights
    du = np.diff(np.vstack((u_prev, u[:hu])), axis=0)
    return (np.sum(w.q * (y[:, :6] - y_v) ** 2) + np.sum(w.r * y[:, 6:] ** 2)
            + np.sum(w.s * u[:hu] ** 2) + np.sum(w.t * du**2))


def _inputs(rng, qp):
    hp = qp.horizons.prediction
    u_prev = rng.normal(0, 0.3, 9)
    x_vehicle = rng.normal(0, 0.2, 12)
    u_vehicle = np.column_stack((rng.normal(0, 0.1, (hp, 3)), rng.normal(0, 1, (hp, 2)),
                                 G + rng.normal(0, 0.3, hp)))
    return u_prev, x_vehicle, u_vehicle


def test_prediction_matrices_reproduce_a_step_by_step_simulation():
    qp = _qp()
    rng = np.random.default_rng(1)
    for _ in range(3):
        x, u_prev = _state(rng), rng.normal(0, 0.5, 9)
        changes = rng.normal(0, 0.2, (4, 9))
        y_sim, _ = _simulate(x, u_prev, changes, 24, 4)
        y = qp.predict(qp.linearise(x), x, u_prev, changes.ravel())
        np.testing.assert_allclose(y, y_sim, atol=1e-11)


def test_condensed_objective_equals_eq_5_37():
    qp = _qp()
    rng = np.random.default_rng(2)
    x = _state(rng)
    u_prev, x_vehicle, u_vehicle = _inputs(rng, qp)
    problem = qp.build(qp.linearise(x), x, u_prev, x_vehicle, u_vehicle)
    h, g = problem.h[: qp.n_u, : qp.n_u], problem.g[: qp.n_u]
    j0 = _objective(qp, x, u_prev, x_vehicle, u_vehicle, np.zeros((4, 9)))
    for _ in range(3):
        changes = rng.normal(0, 0.3, (4, 9))
        j = _objective(qp, x, u_prev, x_vehicle, u_vehicle, changes)
        du = changes.ravel()
        assert j - j0 == pytest.approx(0.5 * du @ h @ du + g @ du, rel=1e-9, abs=1e-9)


def test_virtual_input_factorisation_equals_direct_construction():
    """H and g from Nᵀ G N equal eq. 5.54-5.55 with Θ built from B_pred at the angles."""
    qp = _qp("d1")
    rng = np.random.default_rng(3)
    x = _state(rng, 0.5)
    u_prev, x_vehicle, u_vehicle = _inputs(rng, qp)
    problem = qp.build(qp.linearise(x), x, u_prev, x_vehicle, u_vehicle)
    n_u, hu = qp.n_u, 4
    free, _ = _simulate(x, u_prev, np.zeros((hu, 9)), 24, hu)
    theta = np.empty((24 * 20, n_u))
    for column in range(n_u):
        unit = np.zeros(n_u)
        unit[column] = 1.0
        y, _ = _simulate(x, u_prev, unit.reshape(hu, 9), 24, hu)
        theta[:, column] = (y - free).ravel()  # eq. 5.44, column by column
    w = qp.weights
    weights = np.tile(np.r_[w.q, w.r], 24)
    kappa = np.kron(np.tril(np.ones((hu, hu))), np.eye(9))
    s, t = np.diag(np.tile(w.s, hu)), np.diag(np.tile(w.t, hu))
    error = free.copy()
    error[:, :6] -= _vehicle_reference(x_vehicle, u_vehicle)
    h = 2 * (theta.T @ (weights[:, None] * theta) + kappa.T @ s @ kappa + t)
    g = 2 * (theta.T @ (weights * error.ravel()) + kappa.T @ s @ np.tile(u_prev, hu))
    np.testing.assert_allclose(problem.h[:n_u, :n_u], h, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(problem.g[:n_u], g, rtol=1e-9, atol=1e-6)


def test_unconstrained_solution_is_the_closed_form():
    qp = _qp()
    x = PredictionModel.create(G).rest_state()
    u_vehicle = np.tile([0, 0, 0.01, 0.05, -0.03, G], (24, 1))
    x_vehicle = PredictionModel.create(G).vehicle_rest_state(np.zeros(3), np.r_[0, 0, G])
    problem = qp.build(qp.linearise(x), x, np.zeros(9), x_vehicle, u_vehicle)
    expected = -np.linalg.solve(problem.h[: qp.n_u, : qp.n_u], problem.g[: qp.n_u])
    for backend in (DaqpBackend(shortcut=False), DaqpBackend(), OsqpBackend()):
        solution = backend.solve(problem)  # DAQP itself, then the unconstrained shortcut
        assert solution.ok
        np.testing.assert_allclose(solution.x[: qp.n_u], expected, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(solution.x[qp.n_u :], 0.0, atol=1e-12)


def _binding_problem():
    """A QP whose solution sits on constraints: the platform close to limits and moving."""
    qp = _qp()
    x = PredictionModel.create(G).rest_state()
    d = x[KIN]
    d[10], d[11] = 0.7, 1.0  # tripod x near its +0.8 m limit, moving towards it
    d[0], d[1] = 0.3, -0.3  # hexapod roll and pitch near ±20°
    d[5] = 1.5  # hexapod x velocity
    u_prev = np.r_[0.5, -0.5, 0, 0, 2.0, 0, 0, 3.0, 0]
    u_vehicle = np.tile([0, 0, 0.3, 6.0, 4.0, G], (24, 1))
    x_vehicle = np.zeros(12)
    return qp, qp.build(qp.linearise(x), x, u_prev, x_vehicle, u_vehicle).copy()


def _quadprog(problem):
    eye = np.eye(problem.n)
    constraints = np.vstack((problem.a, -problem.a, eye, -eye))
    bounds = np.concatenate((problem.lower, -problem.upper, problem.lb, -problem.ub))
    return quadprog.solve_qp(problem.h, -problem.g, constraints.T, bounds, 0)[0]


def test_qp_solution_equals_an_independent_dense_solve():
    qp, problem = _binding_problem()
    reference = _quadprog(problem)
    values = problem.a @ reference
    active = np.sum(np.isclose(values, problem.lower, atol=1e-7)
                    | np.isclose(values, problem.upper, atol=1e-7))
    active += np.sum(np.isclose(reference, problem.lb, atol=1e-9)
                     | np.isclose(reference, problem.ub, atol=1e-9))
    assert active >= 3  # the test means something only with constraints binding
    daqp = DaqpBackend().solve(problem)
    assert daqp.ok and daqp.iterations > 0  # not the unconstrained shortcut
    scale = max(1.0, np.abs(reference).max())
    np.testing.assert_allclose(daqp.x, reference, atol=1e-6 * scale)
    osqp = OsqpBackend(eps=1e-7, max_iter=200000).solve(problem)  # ADMM: first-order accurate
    assert osqp.iterations > 0
    assert osqp.ok
    np.testing.assert_allclose(osqp.x[: qp.n_u], reference[: qp.n_u], atol=1e-3 * scale)


def test_daqp_backend_reports_infeasible_without_raising():
    _, problem = _binding_problem()
    lower = problem.lower.copy()
    upper = problem.upper.copy()
    lower[0], upper[0] = 1.0, -1.0  # an empty interval
    broken = type(problem)(problem.h, problem.g, problem.a, lower, upper, problem.lb,
                           problem.ub, problem.diagonal_tail)
    solution = DaqpBackend().solve(broken)
    assert not solution.ok and solution.x is None
    assert solution.status == "infeasible"


def test_linearised_actuator_predictions_match_the_inverse_kinematics():
    """Over Hc the linear strokes/velocities/accelerations stay within the margins (Table 5.1)."""
    from mca_runtime.mca import make_mca
    from tests.mca_runtime.mpc_drives import pulse_drive

    vehicle = pulse_drive(200)
    mca = make_mca("mpc", DEFINITION, {"horizons": "30,10,30"})
    mca.reset()
    qp = mca.qp
    settings = qp.settings
    mechanisms = (DEFINITION.tripod, DEFINITION.hexapod)
    half = np.array([m.half_stroke for m in mechanisms for _ in range(m.n)])
    v_max = np.array([m.velocity_max for m in mechanisms for _ in range(m.n)])
    a_max = np.array([m.acceleration_max for m in mechanisms for _ in range(m.n)])
    a_kin, b_kin = qp.model.a_d[KIN, KIN], qp.model.b_d[KIN, 6:]
    worst = np.zeros(3)
    for k in range(vehicle.n):
        mca.step(vehicle.sample(k))
        if k % 10 or k < 50:
            continue
        x, u_prev = mca._x.copy(), mca._u_prev.copy()
        plan = mca.planned_inputs[1:]  # inputs from the next step on
        lin = qp.linearise(x)
        d = x[KIN].copy()
        pos, vel, acc = [], [], []
        for i in range(30):
            u = plan[min(i, len(plan) - 1)]
            pos.append(dof_position(d))
            vel.append(dof_velocity(d, u))
            acc.append(dof_acceleration(u, u_prev))
            d, u_prev = a_kin @ d + b_kin @ u, u
        pos, vel, acc = map(np.array, (pos, vel, acc))
        true = actuator_states(DEFINITION, pos, vel, acc)
        j = lin.jacobian
        q_lin = lin.lengths + (pos - pos[0]) @ j.T
        worst = np.maximum(worst, [
            np.max(np.abs(q_lin - true.length) / half),
            np.max(np.abs(vel @ j.T - true.vel) / v_max),
            np.max(np.abs(acc @ j.T - true.acc) / a_max),
        ])
    margins = [settings.stroke_margin, settings.velocity_margin, settings.acceleration_margin]
    assert np.all(worst < margins), (worst, margins)
    assert worst[0] > 0  # the drive moves the platform


def test_time_limits_end_the_solve_without_a_solution():
    """The time limits (DAQP, OSQP) report not-ok, so the MCA uses its previous plan.

    DAQP checks its clock every few iterations, so the QP is a large random one that needs
    hundreds of them.
    """
    rng = np.random.default_rng(0)
    n, m = 150, 2000
    factor = rng.standard_normal((n, n))
    problem = QpProblem(factor @ factor.T + n * np.eye(n), 1000 * rng.standard_normal(n),
                        rng.standard_normal((m, n)), -np.ones(m), np.ones(m),
                        np.full(n, -1e30), np.full(n, 1e30))
    reference = DaqpBackend(shortcut=False).solve(problem)
    assert reference.ok and reference.iterations > 100
    daqp = DaqpBackend(time_limit=1e-5).solve(problem)
    assert not daqp.ok and daqp.x is None and daqp.status == "time_limit"
    osqp = OsqpBackend(time_limit=1e-6).solve(problem)
    assert not osqp.ok and osqp.x is None and "time_limit" in osqp.status


def test_horizons_accept_the_ends_of_their_ranges_and_refuse_one_past():
    # 1 <= Hu <= Hp and 2 <= Hc <= Hp (Fig. 5.6): the equalities are valid horizons
    for hp, hu, hc in ((10, 10, 10), (10, 1, 2), (2, 2, 2)):
        assert Horizons(hp, hu, hc) == Horizons(prediction=hp, control=hu, constraint=hc)
    for hp, hu, hc in ((10, 0, 5), (10, 11, 5), (10, 5, 1), (10, 5, 11)):
        with pytest.raises(McaConfigError, match=rf"Hp={hp}, Hu={hu}, Hc={hc}"):
            Horizons(hp, hu, hc)
