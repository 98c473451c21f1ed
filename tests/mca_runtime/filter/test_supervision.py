import math

import numpy as np
import pytest

from mca_runtime.filter.supervision import SupervisionConfig, WorkspaceSupervisor, _Mechanism
from mca_runtime.motion import N_DOF, SAMPLE_TIME
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.workspace import check_workspace

T = SAMPLE_TIME
CONFIG = SupervisionConfig(
    hold_time=2.0, fade_time=1.0, position_margin=0.01, velocity_margin=0.01,
    acceleration_margin=0.01, tracking_frequency=10.0,
)


@pytest.fixture(scope="module")
def dim():
    return load_simulator("dim")


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _supervise(definition, desired, config=CONFIG):
    """Run the supervisor over desired (p, v, a) arrays of shape (N, 9)."""
    supervisor = WorkspaceSupervisor(definition, config, T)
    out, events = [], []
    for k in range(desired[0].shape[0]):
        p, v, a, ev = supervisor.step(
            k * T, desired[0][k].tolist(), desired[1][k].tolist(), desired[2][k].tolist()
        )
        out.append((p, v, a))
        events.extend(ev)
    pos, vel, acc = (np.array([o[i] for o in out]) for i in range(3))
    return pos, vel, acc, events


def _desired_from_position(p):
    """Desired trajectory with vel/acc as finite differences (not exactly consistent)."""
    v = np.gradient(p, T, axis=0)
    return p, v, np.gradient(v, T, axis=0)


def test_curvature_bound_holds_at_random_poses_and_velocities(dim):
    # The velocity-product term of the actuator acceleration (the IK with zero DoF
    # acceleration) is v^T ∇²q v, which the stop planning bounds by c(v).
    rng = np.random.default_rng(1)
    limits = dim.dof_limits
    mechanisms = [_Mechanism(dim, "tripod", 0, 3, CONFIG), _Mechanism(dim, "hexapod", 3, 9, CONFIG)]
    ratios = []
    for _ in range(3000):
        p = rng.uniform(-0.6, 0.6, N_DOF) * limits.position
        v = rng.uniform(-1, 1, N_DOF) * limits.velocity
        states = actuator_sample(dim, p, v, np.zeros(N_DOF))
        for mechanism, acc in zip(mechanisms, (states.tripod_acc, states.hexapod_acc),
                                  strict=True):
            bound = mechanism.curvature_bounds(v[mechanism.start:mechanism.stop].tolist())
            ratios.extend(abs(x) / b for x, b in zip(acc, bound, strict=True))
    assert max(ratios) <= 1.0
    assert max(ratios) > 0.3  # the bound is not vacuous


def test_stop_hold_fade_sequence_on_constructed_overshoot(dim):
    # Desired tripod x: up to 1.2 m (beyond the 0.8 m limit) in 2 s, back to 0.3 m in 1 s.
    n = 800
    t = np.arange(n) * T
    p = np.zeros((n, N_DOF))
    p[:, 0] = 1.2 * _smooth(t / 2.0) - 0.9 * _smooth(t - 2.0)
    desired = _desired_from_position(p)
    pos, vel, acc, events = _supervise(dim, desired)

    assert [e.kind for e in events] == ["supervision_stop", "supervision_hold", "supervision_fade"]
    stop, hold, fade = events
    assert stop.detail["subsystem"] == "tripod" and stop.detail["subject"] == "tripod_x"
    assert stop.detail["level"] == "position" and stop.detail["predicted"]
    assert stop.detail["limit"] == pytest.approx(0.8)
    # the stop begins before the limit and ends at rest below it
    assert pos[round(stop.t / T), 0] < 0.8 and np.abs(pos[:, 0]).max() < 0.8
    # the deceleration acts from the previous sample on (the last verified command)
    assert hold.t - (stop.t - T) == pytest.approx(stop.detail["stop_time"])
    assert fade.t - hold.t == pytest.approx(CONFIG.hold_time)
    for event in (hold, fade):
        assert {k: event.detail[k] for k in ("subsystem", "subject", "level", "limit")} == {
            k: stop.detail[k] for k in ("subsystem", "subject", "level", "limit")}
    assert hold.detail["hold_time"] == pytest.approx(CONFIG.hold_time)
    held = slice(round(hold.t / T), round(fade.t / T) + 1)
    assert np.all(vel[held] == 0.0)
    assert np.all(acc[held][1:] == 0.0)
    assert np.ptp(pos[held, 0]) == 0.0
    # during the stop: constant deceleration, within the DoF limit
    stopping = slice(round(stop.t / T), round(hold.t / T) + 1)
    assert np.ptp(acc[stopping, 0]) < 1e-12
    assert abs(acc[stopping, 0][0]) <= dim.dof_limits.acceleration[0]
    # after the fade the command is the desired trajectory again
    # after the fade the command converges on the desired trajectory (tracking loop)
    end = round((fade.t + CONFIG.fade_time) / T)
    assert np.abs(pos[end:, 0] - p[end:, 0]).max() < 1e-4
    np.testing.assert_allclose(pos[end + 150:], p[end + 150:], atol=1e-9)
    np.testing.assert_allclose(vel[end + 150:, 0], 0.0, atol=1e-8)
    assert check_workspace(dim, pos, vel, acc).all_in_limits
    # the tripod stopped alone: the hexapod DoFs never moved
    assert np.all(pos[:, 3:] == 0.0)


def test_command_equals_desired_without_intervention(dim):
    n = 1000
    t = np.arange(n) * T
    omega = 2 * np.pi * np.linspace(0.1, 0.5, N_DOF)
    amplitude = 0.1 * dim.dof_limits.position
    # an exactly consistent desired trajectory from rest: A (1 - cos ωt), its acceleration
    # integrated with the command scheme
    a = amplitude * omega**2 * np.cos(omega * t[:, None])
    p, v = np.zeros((n, N_DOF)), np.zeros((n, N_DOF))
    for k in range(1, n):
        v[k] = v[k - 1] + T * a[k]
        p[k] = p[k - 1] + T * v[k - 1] + 0.5 * T * T * a[k]
    a[0] = 0.0
    assert np.abs(p).max(axis=0) == pytest.approx(2 * amplitude, rel=0.05)
    pos, vel, acc, events = _supervise(dim, (p, v, a))
    assert events == []
    np.testing.assert_allclose(pos, p, atol=1e-12)
    np.testing.assert_allclose(vel, v, atol=1e-12)
    np.testing.assert_allclose(acc[1:], a[1:], atol=1e-9)


def test_an_infeasible_demand_at_rest_stops_at_once_and_holds(dim):
    n = 50
    desired = [np.zeros((n, N_DOF)) for _ in range(3)]
    desired[2][:, 7] = 2.0 * dim.dof_limits.acceleration[7]  # pitch acceleration too large
    pos, vel, acc, events = _supervise(dim, desired)
    assert [e.kind for e in events[:2]] == ["supervision_stop", "supervision_hold"]
    assert events[0].t == events[1].t == 0.0
    assert events[0].detail == {
        "subsystem": "hexapod", "subject": "hexapod_theta", "level": "acceleration",
        "value": pytest.approx(desired[2][0, 7]),
        "limit": pytest.approx(dim.dof_limits.acceleration[7]),
        "predicted": False, "interrupted": "normal", "stop_time": 0.0,
    }
    assert np.all(pos == 0.0) and np.all(vel == 0.0) and np.all(acc == 0.0)


def _random_desired(rng, n, definition, aggressive):
    """Random desired trajectories of all nine DoFs (coupled in actuator space).

    ``aggressive``: sines up to twice the position limits up to 3 Hz, jumps and noise (the
    supervisor spends most of the time stopping); otherwise slow sines of 0.5-1.3 times the
    limits, which approach and cross the limits at speed, mostly in ``normal`` mode.
    """
    limits = definition.dof_limits
    t = np.arange(n) * T
    if aggressive:
        freq = rng.uniform(0.05, 3.0, N_DOF)
        amp = rng.uniform(0.2, 2.0, N_DOF) * limits.position
    else:
        freq = rng.uniform(0.05, 0.6, N_DOF)
        amp = rng.uniform(0.5, 1.3, N_DOF) * limits.position
    p = amp * np.sin(2 * np.pi * freq * t[:, None] + rng.uniform(0, 2 * np.pi, N_DOF))
    p -= p[0]
    if aggressive:
        for k in rng.integers(0, n, 20):
            p[k:] += rng.normal(0, 0.5, N_DOF) * limits.position
        p += rng.normal(0, 0.02, (n, N_DOF)) * limits.position
    v = np.gradient(p, T, axis=0)
    return p, v, np.gradient(v, T, axis=0)


@pytest.mark.parametrize("aggressive", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_desired_motion_never_leaves_the_limits(dim, seed, aggressive):
    rng = np.random.default_rng(seed)
    desired = _random_desired(rng, 8000, dim, aggressive)
    config = SupervisionConfig(
        hold_time=0.3, fade_time=1.0, position_margin=0.01, velocity_margin=0.01,
        acceleration_margin=0.01, tracking_frequency=10.0,
    )
    pos, vel, acc, events = _supervise(dim, desired, config)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))
    check = check_workspace(dim, pos, vel, acc)
    assert check.all_in_limits, str(check.first_violation)
    kinds = {e.kind for e in events}
    assert kinds == {"supervision_stop", "supervision_hold", "supervision_fade"}
    # the command uses the workspace: some limit above 90 %
    assert max(check.peak_usage().values()) > 0.9
    # vel/acc stay the discrete derivatives of pos through every intervention
    np.testing.assert_allclose(np.diff(pos, axis=0), 0.5 * T * (vel[1:] + vel[:-1]), atol=1e-12)
    np.testing.assert_allclose(np.diff(vel, axis=0), T * acc[1:], atol=1e-12)


def test_config_margins_shrink_the_planning_limits(dim):
    mechanism = _Mechanism(dim, "tripod", 0, 3, CONFIG)
    assert mechanism.p_plan[0] == pytest.approx(0.99 * 0.8)
    assert mechanism.q_half_plan == pytest.approx(0.99 * dim.tripod.half_stroke)
    assert math.isclose(mechanism.qdd_plan, 0.99 * dim.tripod.acceleration_max)
