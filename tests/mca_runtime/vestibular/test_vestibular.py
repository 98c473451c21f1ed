import math

import numpy as np
import pytest
from scipy import linalg, signal

from mca_runtime.exceptions import VestibularModelError
from mca_runtime.vestibular.dynamics import (
    VestibularFilter,
    axis_state_space,
    discretize,
    euler_max_sample_time,
    frequency_response,
    perceive,
    state_space,
)
from mca_runtime.vestibular.models import (
    MODELS,
    MPC_OTOLITH,
    MPC_SEMICIRCULAR,
    OTO_2,
    SEMI_1,
    SEMI_2,
    PerceptionThresholds,
    VestibularModel,
    dead_zone,
    otolith_model,
    semicircular_model,
)


def lag(tau):
    return [tau, 1.0]


# Transfer functions written directly from the thesis equations (independent of the module).
THESIS_TF = {
    # eq. 2.46 with Table 2.5 per axis: x = roll, y = pitch, z = yaw
    "semi1": [
        ([tl * 30.0, 0, 0], np.polymul(np.polymul(lag(30.0), lag(tl)), lag(0.1)))
        for tl in (6.1, 5.3, 10.2)
    ],
    "semi2": [([5.73 * 80, 0, 0], np.polymul(lag(5.73), lag(80.0)))] * 3,  # eq. 2.48
    "semi3": [([18.0 * 30, 0, 0], np.polymul(lag(18.0), lag(30.0)))] * 3,  # eq. 2.49
    "oto1": [(np.multiply(0.4, lag(13.16)), np.polymul(lag(5.26), lag(0.67)))] * 3,  # 2.51
    "oto2": [(np.multiply(0.4, lag(10.0)), np.polymul(lag(5.0), lag(0.016)))] * 3,  # 2.52
    "oto3": [(np.multiply(0.4, lag(20.0)), lag(7.5))] * 3,  # eq. 2.53
}

DT = 0.01
N = 1500
RNG = np.random.default_rng(7)
RANDOM_INPUT = RNG.normal(size=(N, 3))


def reference_response(name, u, dt):
    """Exact response to the zero-order-held input, from scipy's continuous lsim."""
    t = np.arange(u.shape[0]) * dt
    out = np.empty_like(u)
    for k, (num, den) in enumerate(THESIS_TF[name]):
        _, out[:, k], _ = signal.lsim(signal.TransferFunction(num, den), u[:, k], t,
                                      interp=False)
    return out


@pytest.mark.parametrize("name", sorted(THESIS_TF))
@pytest.mark.parametrize("kind", ["step", "impulse", "random"])
def test_perceive_equals_scipy_response_of_thesis_transfer_function(name, kind):
    u = {"step": np.ones((N, 3)),
         "impulse": np.vstack([np.full((1, 3), 1.0 / DT), np.zeros((N - 1, 3))]),
         "random": RANDOM_INPUT}[kind]
    expected = reference_response(name, u, DT)
    got = perceive(MODELS[name], u, DT)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(got, expected, atol=1e-9 * scale, rtol=1e-7)


def test_perceive_handles_complex_poles_and_repeated_poles():
    t = np.arange(N) * DT
    cases = [((1.0, 0.5), (1.0, 2.0, 5.0)),  # poles −1 ± 2j
             ((3.0, 0.0, 0.0), (9.0, 6.0, 1.0))]  # double pole −1/3 (τ_L = τ_A = 3 s)
    for num, den in cases:
        model = VestibularModel("case", "otolith", (num,) * 3, (den,) * 3, "test")
        expected = signal.lsim(signal.TransferFunction(num, den), RANDOM_INPUT[:, 0], t,
                               interp=False)[1]
        np.testing.assert_allclose(perceive(model, RANDOM_INPUT, DT)[:, 0], expected,
                                   atol=1e-10)


def test_perceive_approaches_continuous_response_at_fine_sampling():
    dt = 0.001
    t = np.arange(20000) * dt
    smooth = np.column_stack([np.sin(1.3 * t), np.sin(0.4 * t) ** 2, 1 - np.cos(2.1 * t)])
    for name in ("semi2", "oto2"):
        expected = np.column_stack([
            signal.lsim(signal.TransferFunction(*THESIS_TF[name][k]), smooth[:, k], t)[1]
            for k in range(3)])
        # ZOH of a smooth input lags the interpolated one by dt/2: error O(dt)
        np.testing.assert_allclose(perceive(MODELS[name], smooth, dt), expected, atol=2e-3)


def test_step_responses_match_closed_forms():
    t = np.arange(N) * DT
    semi = perceive(SEMI_2, np.ones((N, 3)), DT)[:, 0]
    tl, ta = 5.73, 80.0
    np.testing.assert_allclose(semi, (ta * np.exp(-t / tl) - tl * np.exp(-t / ta)) / (ta - tl),
                               atol=1e-12)
    oto = perceive(OTO_2, np.ones((N, 3)), DT)[:, 1]
    k, ta, tl, ts = 0.4, 10.0, 5.0, 0.016
    closed = k * (1 - (tl - ta) / (tl - ts) * np.exp(-t / tl) - (ts - ta) / (ts - tl)
                  * np.exp(-t / ts))
    np.testing.assert_allclose(oto, closed, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("start", ["zero", "steady"])
def test_stepping_equals_batch(name, start):
    model = MODELS[name]
    u = RANDOM_INPUT[:400] + np.array([0.0, 0.0, 9.81])
    filt = VestibularFilter(model, DT)
    filt.reset(u[0] if start == "steady" else None)
    stepped = np.array([filt.step(sample) for sample in u])
    np.testing.assert_allclose(stepped, perceive(model, u, DT, start=start), atol=1e-10)


def test_steady_start_holds_the_static_perception():
    u = np.tile([0.5, -1.0, 9.81], (300, 1))
    np.testing.assert_allclose(perceive(OTO_2, u, DT, start="steady"), 0.4 * u, rtol=1e-9)
    np.testing.assert_allclose(perceive(SEMI_2, u, DT, start="steady"), 0.0, atol=1e-9)
    filt = VestibularFilter(OTO_2, DT)
    filt.reset(u[0])
    np.testing.assert_allclose(filt.step(u[0]), 0.4 * u[0], rtol=1e-9)
    filt.reset()
    np.testing.assert_array_equal(filt.state, 0.0)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_state_space_reproduces_transfer_function(name):
    model = MODELS[name]
    A, B, C, D = state_space(model)
    n = model.order
    assert A.shape == (3 * n, 3 * n) and B.shape == (3 * n, 3)
    assert C.shape == (3, 3 * n) and D.shape == (3, 3)
    w = np.logspace(-3, 3, 40)
    for k, (num, den) in enumerate(THESIS_TF[name]):
        num_ss, den_ss = signal.ss2tf(*axis_state_space(model, k))
        _, h_ref = signal.freqs(num, den, worN=w)
        _, h_ss = signal.freqs(num_ss[0], den_ss, worN=w)
        np.testing.assert_allclose(h_ss, h_ref, rtol=1e-10)
        # the stacked model is diagonal: input k drives output k only
        for j, s in enumerate(1j * w[::8]):
            h = C @ np.linalg.solve(s * np.eye(3 * n) - A, B) + D
            np.testing.assert_allclose(h[k, k], h_ref[::8][j], rtol=1e-9)
            np.testing.assert_allclose(np.delete(h[k], k), 0.0, atol=1e-12)
    np.testing.assert_allclose(frequency_response(model, w)[:, 0],
                               signal.freqs(*THESIS_TF[name][0], worN=w)[1], rtol=1e-10)


def test_thesis_structure_of_eq_5_12_to_5_19():
    t1, t2 = 5.73, 80.0
    A, B, C, D = axis_state_space(MPC_SEMICIRCULAR, 0)
    a0, a1 = 1 / (t1 * t2), (t1 + t2) / (t1 * t2)
    np.testing.assert_allclose(A, [[0, 1], [-a0, -a1]], rtol=1e-14)
    np.testing.assert_array_equal(B, [[0], [1]])
    np.testing.assert_allclose(C, [[-a0, -a1]], rtol=1e-14)
    np.testing.assert_array_equal(D, [[1]])
    k, ta, tl, ts = 0.4, 10.0, 5.0, 0.016
    A, B, C, D = axis_state_space(MPC_OTOLITH, 2)
    np.testing.assert_allclose(A, [[0, 1], [-1 / (tl * ts), -(tl + ts) / (tl * ts)]], rtol=1e-14)
    np.testing.assert_array_equal(B, [[0], [1]])
    np.testing.assert_allclose(C, [[k / (tl * ts), k * ta / (tl * ts)]], rtol=1e-14)
    np.testing.assert_array_equal(D, [[0]])
    A3, B3, _, D3 = state_space(MPC_OTOLITH)
    np.testing.assert_array_equal(A3, linalg.block_diag(A, A, A))
    np.testing.assert_array_equal(B3, linalg.block_diag(B, B, B))
    np.testing.assert_array_equal(D3, np.zeros((3, 3)))
    np.testing.assert_array_equal(state_space(MPC_SEMICIRCULAR)[3], np.eye(3))


def test_eq_5_10a_swapped_labels_are_the_same_model():
    swapped = semicircular_model("semi2-eq5.10a", tau_L=80.0, tau_A=5.73)
    for k in range(3):
        for got, want in zip(swapped.transfer_function(k), SEMI_2.transfer_function(k),
                             strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-15)


def test_semi1_uses_table_2_5_per_axis():
    for k, tau_l in enumerate((6.1, 5.3, 10.2)):  # roll, pitch, yaw
        poles = np.sort(np.roots(SEMI_1.transfer_function(k)[1]).real)
        np.testing.assert_allclose(poles, np.sort([-1 / 0.1, -1 / tau_l, -1 / 30.0]), rtol=1e-12)


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.05, 0.2])
def test_discretize_is_the_matrix_exponential(dt):
    A, B, C, D = state_space(OTO_2)
    n, m = B.shape
    block = linalg.expm(dt * np.block([[A, B], [np.zeros((m, n + m))]]))
    Ad, Bd, Cd, Dd = discretize(OTO_2, dt)
    np.testing.assert_allclose(Ad, block[:n, :n], atol=1e-13)
    np.testing.assert_allclose(Bd, block[:n, n:], atol=1e-13)
    np.testing.assert_array_equal(Cd, C)
    np.testing.assert_array_equal(Dd, D)


def test_static_limits():
    for model in (m for m in MODELS.values() if m.organ == "semicircular"):
        np.testing.assert_allclose(frequency_response(model, [0.0]), 0.0, atol=1e-15)
    for model in (m for m in MODELS.values() if m.organ == "otolith"):
        np.testing.assert_allclose(frequency_response(model, [0.0]), 0.4, rtol=1e-14)
    # constant yaw rate of 0.5 rad/s for 20 min: no rotation perceived any more
    held = perceive(SEMI_2, np.full((120000, 3), 0.5), DT)
    assert abs(held[-1, 2]) < 1e-5 < abs(held[1000, 2])


def test_bode_sanity_values():
    # semicircular: high-pass, |H| → 1 above the band; -40 dB/decade below 1/τ_A
    h = np.abs(frequency_response(SEMI_2, [1e-4, 1e-3, 100.0])[:, 0])
    np.testing.assert_allclose(h[2], 1.0, atol=2e-4)
    np.testing.assert_allclose(h[1] / h[0], 100.0, rtol=1e-2)
    # otolith: mid-band gain κ τ_A / τ_L = 0.8 between 1/τ_L and 1/τ_S, -20 dB/decade beyond
    h = np.abs(frequency_response(OTO_2, [3.0, 1e4, 1e5])[:, 0])
    np.testing.assert_allclose(h[0], 0.8, rtol=0.02)
    np.testing.assert_allclose(h[1] / h[2], 10.0, rtol=1e-3)


def test_euler_bound_of_eq_5_36():
    assert euler_max_sample_time() == pytest.approx(0.032, rel=1e-12)
    assert euler_max_sample_time([SEMI_2]) == pytest.approx(2 * 5.73, rel=1e-12)
    # complex poles −1 ± 2j: bound −2 Re λ / |λ|² = 0.4, where Euler's spectral radius is 1
    model = VestibularModel("osc", "otolith", ((1.0,),) * 3, ((1.0, 2.0, 5.0),) * 3, "test")
    t_max = euler_max_sample_time([model])
    assert t_max == pytest.approx(0.4)
    A = state_space(model)[0]
    radius = [max(abs(np.linalg.eigvals(np.eye(6) + A * t))) for t in (t_max, 1.02 * t_max)]
    assert radius[0] == pytest.approx(1.0) and radius[1] > 1.0


def test_perception_thresholds():
    th = PerceptionThresholds()
    np.testing.assert_allclose(th.as_vector(), [0.17] * 3 + [math.radians(3.0)] * 3)
    custom = PerceptionThresholds(specific_force=(0.17, 0.17, 0.28), angular_velocity=0.05)
    np.testing.assert_allclose(custom.as_vector(), [0.17, 0.17, 0.28, 0.05, 0.05, 0.05])
    with pytest.raises(VestibularModelError, match=r"specific_force: expected one or three"):
        PerceptionThresholds(specific_force=-0.1)
    with pytest.raises(VestibularModelError, match=r"angular_velocity"):
        PerceptionThresholds(angular_velocity=(0.1, 0.2))


def test_dead_zone():
    x = np.array([[-0.5, 0.1, 0.17], [0.3, -0.17, 0.0]])
    np.testing.assert_allclose(dead_zone(x, 0.17), [[-0.33, 0.0, 0.0], [0.13, 0.0, 0.0]])
    np.testing.assert_allclose(dead_zone(x, [0.1, 0.2, 0.3]),
                               [[-0.4, 0.0, 0.0], [0.2, 0.0, 0.0]])
    with pytest.raises(VestibularModelError, match="threshold: expected values > 0"):
        dead_zone(x, 0.0)
    with pytest.raises(VestibularModelError, match="does not broadcast"):
        dead_zone(x, [0.1, 0.2])


def test_bad_inputs_give_clear_errors():
    with pytest.raises(VestibularModelError, match=r"expected an array of shape \(N, 3\)"):
        perceive(SEMI_2, np.zeros((10, 2)))
    with pytest.raises(VestibularModelError, match="physical: non-finite value at sample 3"):
        perceive(SEMI_2, np.vstack([np.zeros((3, 3)), [[np.nan, 0, 0]]]))
    with pytest.raises(VestibularModelError, match="dt: expected a sample time > 0"):
        perceive(SEMI_2, np.zeros((10, 3)), dt=-0.01)
    with pytest.raises(VestibularModelError, match="start: expected"):
        perceive(SEMI_2, np.zeros((10, 3)), start="rest")
    with pytest.raises(VestibularModelError, match=r"expected one sample of shape \(3,\)"):
        VestibularFilter(SEMI_2).step(1.0)
    with pytest.raises(VestibularModelError, match="improper"):
        VestibularModel("bad", "otolith", ((1.0, 0.0, 0.0),) * 3, ((1.0, 1.0),) * 3, "")
    with pytest.raises(VestibularModelError, match="open left half-plane"):
        VestibularModel("bad", "otolith", ((1.0,),) * 3, ((1.0, -1.0),) * 3, "")
    with pytest.raises(VestibularModelError, match=r"same order, got \[1, 1, 2\]"):
        VestibularModel("bad", "otolith", ((1.0,),) * 3, ((1.0, 1.0),) * 2 + ((1.0, 2.0, 1.0),),
                        "")
    with pytest.raises(VestibularModelError, match="tau_L must be one time constant"):
        semicircular_model("bad", tau_L=(1.0, 2.0), tau_A=3.0)
    with pytest.raises(VestibularModelError, match="tau_A must be a finite time constant"):
        otolith_model("bad", kappa=0.4, tau_A=-1.0, tau_L=5.0)
