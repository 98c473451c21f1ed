import math

import numpy as np
import pytest
from scipy.signal import lsim

from mca_runtime.exceptions import McaConfigError
from mca_runtime.filter.config import load_filter_config
from mca_runtime.filter.mca import FilterMca, make_filter_mca
from mca_runtime.filter.tilt import tilt_angles
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion, VehicleSample
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.rotations import cardan_matrix
from mca_runtime.simulator.workspace import check_workspace

T = SAMPLE_TIME
G = 9.81


@pytest.fixture(scope="module")
def dim():
    return load_simulator("dim")


def _vehicle(f, omega, speed=None):
    n = len(f)
    speed = np.full(n, 15.0) if speed is None else speed
    return VehicleMotion(
        t=np.arange(n) * T, f=f, omega=omega, p=np.zeros((n, 3)), heading=np.zeros(n),
        speed=speed, s=np.cumsum(speed) * T, section=np.zeros(n, dtype=int),
    )


def _rest(n):
    f = np.zeros((n, 3))
    f[:, 2] = G
    return f, np.zeros((n, 3))


# --- configuration -----------------------------------------------------------------------


def test_default_scaling_is_table_8_3_open_loop_filt_with_the_heave_off():
    s = load_filter_config().scaling
    assert (s.k_x, s.k_y, s.k_z, s.k_phi, s.k_theta, s.k_psi) == (0.2, 0.3, 0.0, 0.3, 0.3, 0.3)
    s = load_filter_config({"preset": "table-8.3-open-loop"}).scaling
    assert s.k_z == 0.3  # Table 8.3 as printed


def test_presets_and_scaling_shortcut():
    s = load_filter_config({"preset": "ch3.7.2"}).scaling
    assert (s.k_x, s.k_y, s.k_z) == (0.3, 0.6, 0.0)
    s = load_filter_config({"preset": "table-8.3-closed-loop", "scaling": "0.3", "k_y": "0.5"})
    assert (s.scaling.k_x, s.scaling.k_y, s.scaling.k_psi) == (0.3, 0.5, 0.3)
    tilt = load_filter_config({"tilt.rate_max_deg_s": "2"}).tilt
    assert tilt.rate_max == pytest.approx(math.radians(2.0))


def test_parameter_ranges_include_their_closed_ends():
    # scalings in [0, 1] (0 switches a channel off, 1 is unscaled), margins in [0, 0.5)
    ends = load_filter_config({"k_x": "0", "k_y": "1", "supervision.position_margin": "0"})
    assert (ends.scaling.k_x, ends.scaling.k_y) == (0.0, 1.0)
    assert ends.supervision.position_margin == 0.0
    with pytest.raises(McaConfigError, match=r"'supervision.position_margin': expected a number "
                                             r"in \[0, 0.5\), got 0.5"):
        load_filter_config({"supervision.position_margin": "0.5"})


@pytest.mark.parametrize(
    "params, message",
    [
        ({"nope": "1"}, r"unknown MCA filt parameter 'nope'; known: preset, scaling, "),
        ({"k_x": "abc"}, r"parameter 'k_x': expected a number in \[0, 1\], got 'abc'"),
        ({"k_x": "1.5"}, r"parameter 'k_x': expected a number in \[0, 1\], got 1.5"),
        ({"scaling": "-1"}, r"parameter 'scaling': expected a number in \[0, 1\], got -1.0"),
        ({"preset": "x"}, r"unknown preset 'x'; presets: ch3.7.2, ch4.4, "),
        ({"prepositioning.mode": "fast"}, r"expected one of off, speed, acceleration, got 'fast'"),
        ({"divider.tilt_x": "5"}, r"divider.tilt_x \(5.0 rad/s\) must be below divider.hexapod_x"),
        ({"prepositioning.acceleration_max": "0.2"}, r"below the translational perception"),
        ({"washout.roll_frequency": "0"}, r"'washout.roll_frequency': expected a positive"),
        ({"prepositioning.a_pos_max": "1,2"}, r"expected one value per entry"),
    ],
)
def test_bad_parameters_give_one_clear_line(params, message):
    with pytest.raises(McaConfigError, match=message) as info:
        load_filter_config(params)
    assert "\n" not in str(info.value)


def test_prepositioning_must_fit_the_tripod(dim):
    with pytest.raises(McaConfigError, match=r"'prepositioning.rear_m': expected less than half"):
        make_filter_mca(dim, {"prepositioning.rear_m": "0.5"})


def test_registered_as_filt(dim):
    registered = make_mca("filt", dim, {"k_x": "0.3"})
    assert isinstance(registered, FilterMca)
    # the registry forwards the parameters: the same configuration as the direct factory
    assert registered.config == make_filter_mca(dim, {"k_x": "0.3"}).config
    assert registered.config.scaling.k_x == 0.3
    assert registered.config != make_filter_mca(dim, {}).config


# --- frequency divider (eq. 3.1-3.2) -----------------------------------------------------


def test_divider_parts_sum_to_the_scaled_input_and_are_the_cascaded_filters(dim):
    mca = make_filter_mca(dim, {})
    rng = np.random.default_rng(0)
    n = 3000
    a = np.repeat(rng.normal(0, 3, (n // 50, 2)), 50, axis=0) + rng.normal(0, 0.5, (n, 2))
    parts = np.array([mca.divide(x, y) for x, y in a])  # (n, axis, low/band/high)
    np.testing.assert_allclose(parts.sum(axis=2), a, atol=1e-12)
    # the parts are LP(ω_t), LP(ω_h)·HP(ω_t), HP(ω_h)·HP(ω_t) (independent: continuous lsim)
    d = mca.config.divider
    t = np.arange(n) * T
    smooth = np.sin(0.4 * t) + 0.5 * np.sin(3.1 * t)
    mca.reset()
    parts = np.array([mca.divide(x, 0.0) for x in smooth])[:, 0]
    wt, wh = d.tilt_x, d.hexapod_x
    systems = (([wt], [1, wt]), ([wh, 0], np.polymul([1, wt], [1, wh])),
               ([1, 0, 0], np.polymul([1, wt], [1, wh])))
    for k, system in enumerate(systems):
        _, y, _ = lsim(system, smooth, t)
        np.testing.assert_allclose(parts[:, k], y, atol=2e-3)


# --- washout (eq. 3.11-3.15) -------------------------------------------------------------


def test_the_heave_is_off_by_default(dim):
    f, omega = _rest(600)
    f[100:, 2] += 1.5
    run = run_streaming(make_filter_mca(dim, {}), _vehicle(f, omega))
    assert not run.motion.pos[:, 5].any() and not run.motion.acc[:, 5].any()


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_acceleration_step_returns_translations_to_neutral(dim, axis):
    n = 18000
    f, omega = _rest(n)
    f[100:, axis] += 1.5
    run = run_streaming(make_filter_mca(dim, {"k_z": "0.3"}), _vehicle(f, omega))  # heave on
    assert run.events == []
    pos, vel = run.motion.pos, run.motion.vel
    translations = [0, 1, 3, 4, 5]
    assert np.abs(pos[:, translations]).max() > 0.05  # the step was cued by translation
    np.testing.assert_allclose(pos[-1, translations], 0.0, atol=1e-4)
    np.testing.assert_allclose(vel[-1], 0.0, atol=1e-4)
    # the sustained part is held by tilt coordination (eq. 3.9-3.10), nothing else rotates
    k = load_filter_config().scaling
    tilt = {0: -math.atan(k.k_x * 1.5 / G), 1: math.atan(k.k_y * 1.5 / G), 2: 0.0}[axis]
    index = {0: 7, 1: 6, 2: 7}[axis]
    assert pos[-1, index] == pytest.approx(tilt, abs=1e-6)
    np.testing.assert_allclose(np.delete(pos[-1], [0, 1, 3, 4, 5, index]), 0.0, atol=1e-6)
    # and the cue at the CRP is gravity turned towards the scaled acceleration (eq. 3.5-3.8)
    final_cue = cues(dim, run.motion).f[-1]
    direction = np.array([0.0, 0.0, G])
    direction[axis] += (k.k_x, k.k_y, 0.0)[axis] * 1.5
    expected = G * direction / np.linalg.norm(direction) if axis < 2 else [0.0, 0.0, G]
    np.testing.assert_allclose(final_cue, expected, atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rate_step_returns_rotations_to_neutral(dim, axis):
    n = {0: 40000, 1: 15000, 2: 15000}[axis]  # the default roll washout is slow (0.06 rad/s)
    f, omega = _rest(n)
    omega[100:, axis] = 0.08
    run = run_streaming(make_filter_mca(dim, {}), _vehicle(f, omega))
    assert run.events == []
    angles = {0: [6], 1: [7], 2: [2, 8]}[axis]
    assert np.abs(run.motion.pos[:, angles]).max() > 0.002
    np.testing.assert_allclose(run.motion.pos[-1], 0.0, atol=1e-5)
    np.testing.assert_allclose(run.motion.vel[-1], 0.0, atol=1e-6)


def test_tripod_channel_is_the_designed_continuous_filter(dim):
    # tripod x of an acceleration input = k HP(ω_t) LP(ω_h) / (s² + 2Dωs + ω²), eq. 3.1, 3.12
    n = 4000
    t = np.arange(n) * T
    f, omega = _rest(n)
    a = 0.8 * np.sin(0.6 * t) ** 2 * (t < 20)
    f[:, 0] = a
    mca = make_filter_mca(dim, {})
    run = run_streaming(mca, _vehicle(f, omega))
    c = mca.config
    wt, wh = c.divider.tilt_x, c.divider.hexapod_x
    den = np.polymul(np.polymul([1, wt], [1, wh]), c.washout.channels[0].denominator())
    _, y, _ = lsim(([c.scaling.k_x * wh, 0.0], den), a, t)
    assert np.abs(y).max() > 0.02
    np.testing.assert_allclose(run.motion.pos[:, 0], y, atol=1e-3 * np.abs(y).max())


# --- tilt coordination (eq. 3.9-3.10) ----------------------------------------------------


def test_tilt_angles_turn_gravity_along_the_combined_acceleration():
    # eq. 3.9-3.10 with both axes at once: gravity seen in the tilted frame (eq. 3.5-3.8,
    # computed with the Cardan matrix) points along (a_x, a_y, g), the coupling cos φ included
    rng = np.random.default_rng(7)
    for a_x, a_y in rng.uniform(-4.0, 4.0, (20, 2)):
        phi, theta = tilt_angles(a_x, a_y, G, angle_max=1.0)
        felt = cardan_matrix(phi, theta, 0.0) @ [0.0, 0.0, G]
        np.testing.assert_allclose(G * felt / felt[2], [a_x, a_y, G], rtol=1e-12)
        assert np.sign(theta) == -np.sign(a_x) and np.sign(phi) == np.sign(a_y)
    # each angle is limited to ±angle_max, θ computed with the limited φ
    limit = math.radians(5.0)
    phi, theta = tilt_angles(-3.0, 4.0, G, angle_max=limit)
    assert phi == limit and theta == limit  # atan(4/g) and atan(3 cos φ/g) exceed 5°
    phi, theta = tilt_angles(0.2, -4.0, G, angle_max=limit)
    assert phi == -limit and theta == pytest.approx(-math.atan(0.2 * math.cos(limit) / G))


@pytest.mark.parametrize("params", [{}, {"tilt.rate_max_deg_s": "1.5", "k_y": "0.8"}])
def test_tilt_rate_never_exceeds_its_limit(dim, params):
    rng = np.random.default_rng(4)
    n = 20000
    f, omega = _rest(n)
    f[:, :2] = np.repeat(rng.uniform(-8, 8, (n // 400, 2)), 400, axis=0)
    f[:, :2] += rng.normal(0, 1.0, (n, 2))
    omega[:] = rng.normal(0, 0.05, (n, 3))
    mca = make_filter_mca(dim, params)
    run = run_streaming(mca, _vehicle(f, omega))
    tilt = np.array([(d["tilt_phi"], d["tilt_theta"]) for d in run.diagnostics])
    rate = np.array([(d["tilt_rate_phi"], d["tilt_rate_theta"]) for d in run.diagnostics])
    limits = mca.config.tilt
    assert np.abs(rate).max() <= limits.rate_max * (1 + 1e-12)
    assert np.abs(rate).max() >= 0.99 * limits.rate_max
    assert np.abs(np.diff(rate, axis=0)).max() <= limits.acc_max * T * (1 + 1e-9)
    assert np.abs(tilt).max() <= limits.angle_max
    np.testing.assert_allclose(np.diff(tilt, axis=0), 0.5 * T * (rate[1:] + rate[:-1]),
                               atol=1e-14)


# --- consistency, streaming = batch --------------------------------------------------------


def _rough_drive(rng, n):
    """A drive that forces interventions: large low-frequency accelerations, bumps, noise."""
    f, omega = _rest(n)
    f[:, :3] += np.repeat(rng.normal(0, 6, (n // 300 + 1, 3)), 300, axis=0)[:n]
    f += rng.normal(0, 1.0, (n, 3))
    omega += np.repeat(rng.normal(0, 0.5, (n // 200 + 1, 3)), 200, axis=0)[:n]
    return _vehicle(f, omega, speed=np.abs(rng.normal(15, 5, n)))


def test_command_vel_and_acc_are_discrete_derivatives_of_pos(dim):
    vehicle = _rough_drive(np.random.default_rng(5), 6000)
    run = run_streaming(make_filter_mca(dim, {"prepositioning.mode": "speed"}), vehicle)
    assert any(e.kind == "supervision_stop" for e in run.events)
    m = run.motion
    np.testing.assert_allclose(np.diff(m.pos, axis=0), 0.5 * T * (m.vel[1:] + m.vel[:-1]),
                               atol=1e-12)
    np.testing.assert_allclose(np.diff(m.vel, axis=0), T * m.acc[1:], atol=1e-11)


def test_batch_and_streaming_runs_are_identical(dim):
    vehicle = _rough_drive(np.random.default_rng(6), 3000)
    mca = make_filter_mca(dim, {"prepositioning.mode": "acceleration"})
    batch = run_streaming(mca, vehicle)
    streaming = make_filter_mca(dim, {"prepositioning.mode": "acceleration"})
    steps = [streaming.step(vehicle.sample(k)) for k in range(vehicle.n)]
    for name in ("pos", "vel", "acc"):
        np.testing.assert_array_equal(
            getattr(batch.motion, name), np.array([getattr(s.command, name) for s in steps])
        )
    assert batch.events == [e for s in steps for e in s.events]
    assert batch.diagnostics == [s.diagnostics for s in steps]
    again = run_streaming(mca, vehicle)  # reset() restores the initial state
    np.testing.assert_array_equal(again.motion.pos, batch.motion.pos)


def test_nonfinite_input_is_reported_and_the_previous_sample_used(dim):
    mca = make_filter_mca(dim, {})
    good = VehicleSample(0.0, np.array([1.0, 0.0, G]), np.zeros(3), np.zeros(3), 0.0, 10.0, 0.0, 0)
    bad = VehicleSample(0.01, np.array([np.nan, 0.0, G]), np.zeros(3), np.zeros(3), 0.0, 10.0,
                        0.1, 0)
    mca.step(good)
    result = mca.step(bad)
    assert [e.kind for e in result.events] == ["input_nonfinite"]
    assert np.all(np.isfinite(result.command.pos))
    reference = make_filter_mca(dim, {})
    reference.step(good)
    np.testing.assert_array_equal(reference.step(
        VehicleSample(0.01, good.f, good.omega, good.p, 0.0, 10.0, 0.1, 0)).command.pos,
        result.command.pos)


# --- the guarantee --------------------------------------------------------------------------


def _aggressive_input(rng, n, style):
    f, omega = _rest(n)
    if style == "steps":  # large accelerations and rates, held for random durations
        holds = rng.integers(5, 400, n)
        idx = np.cumsum(holds)
        levels_f = rng.uniform(-20, 20, (idx.size, 3))
        levels_w = rng.uniform(-2, 2, (idx.size, 3))
        which = np.searchsorted(idx, np.arange(n), side="right")
        f += levels_f[which]
        omega += levels_w[which]
    elif style == "noise":  # white noise, as from a raw IMU
        f += rng.normal(0, 6, (n, 3))
        omega += rng.normal(0, 0.8, (n, 3))
    elif style == "sweep":  # chirps through the filter bands
        t = np.arange(n) * T
        phase = 2 * np.pi * (0.02 * t + 0.5 * (3.0 - 0.02) * t**2 / t[-1])
        f[:, 0] += 8 * np.sin(phase)
        f[:, 1] += 8 * np.cos(1.3 * phase)
        f[:, 2] += 4 * np.sin(0.7 * phase)
        omega += 0.8 * np.sin(np.outer(phase, [0.9, 1.1, 0.5]))
    else:  # a noisy recorded drive: manoeuvres plus road noise and spikes
        f[:, :2] += np.repeat(rng.normal(0, 2.5, (n // 500 + 1, 2)), 500, axis=0)[:n]
        f += rng.normal(0, 0.8, (n, 3))
        spikes = rng.integers(0, n, n // 200)
        f[spikes] += rng.normal(0, 15, (spikes.size, 3))
        omega[:, 2] += np.repeat(rng.normal(0, 0.3, n // 500 + 1), 500)[:n]
        omega += rng.normal(0, 0.05, (n, 3))
    speed = np.clip(np.cumsum(rng.normal(0, 0.05, n)) + 15, 0, 60)
    return _vehicle(f, omega, speed)


@pytest.mark.slow
@pytest.mark.parametrize("style", ["steps", "noise", "sweep", "recorded"])
def test_aggressive_random_input_never_exceeds_a_limit(dim, style):
    # 4 × 25 000 samples; checked independently of the supervisor with check_workspace
    rng = np.random.default_rng(["steps", "noise", "sweep", "recorded"].index(style))
    vehicle = _aggressive_input(rng, 25000, style)
    params = {"scaling": "1", "prepositioning.mode": "speed"} if style != "recorded" else {}
    run = run_streaming(make_filter_mca(dim, params), vehicle)
    m = run.motion
    assert np.all(np.isfinite(m.pos)) and np.all(np.isfinite(m.vel)) and np.all(np.isfinite(m.acc))
    check = check_workspace(dim, m.pos, m.vel, m.acc)
    assert check.all_in_limits, str(check.first_violation)
    assert any(e.kind == "supervision_stop" for e in run.events)
    assert max(check.peak_usage().values()) > 0.9


@pytest.mark.slow
def test_thesis_urban_uses_the_workspace_without_intervention_at_the_default_scaling(dim):
    # the tuning criterion of protocols/mca/filter-defaults.toml
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre

    run = run_streaming(make_filter_mca(dim, {}), load_manoeuvre("thesis-urban"))
    assert [e for e in run.events if e.kind.startswith("supervision")] == []
    m = run.motion
    check = check_workspace(dim, m.pos, m.vel, m.acc)
    assert check.all_in_limits
    assert 0.6 < max(check.peak_usage().values()) < 0.9
