import numpy as np
import pytest

from mca_runtime.filter.config import load_filter_config
from mca_runtime.filter.mca import make_filter_mca
from mca_runtime.filter.prepositioning import (
    Prepositioning,
    acceleration_target,
    averaged_acceleration,
    speed_target,
)
from mca_runtime.mca import run_streaming
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.vestibular.models import PerceptionThresholds

CONFIG = load_filter_config().prepositioning


def test_speed_target_is_eq_3_18():
    c = CONFIG
    assert speed_target(0.0, c) == pytest.approx(-c.rear)
    assert speed_target(0.5 * c.v1, c) == pytest.approx(-0.5 * c.rear)
    assert speed_target(c.v1, c) == pytest.approx(0.0)
    assert speed_target(0.5 * (c.v1 + c.v2), c) == 0.0
    assert speed_target(0.5 * (c.v2 + c.v_max), c) == pytest.approx(0.5 * c.front)
    assert speed_target(c.v_max, c) == pytest.approx(c.front)
    assert speed_target(2 * c.v_max, c) == c.front
    assert speed_target(-1.0, c) == pytest.approx(-c.rear)


def test_acceleration_target_is_eq_3_19_3_20_opposite_to_the_expected_acceleration():
    c = CONFIG
    speeds = np.linspace(0, 70, 300)
    averages = np.array([averaged_acceleration(v, c) for v in speeds])
    # eq. 3.19 at a table speed: the mean of the acceleration and braking capabilities
    assert averaged_acceleration(c.a_pos_speeds[2], c) == pytest.approx(
        0.5 * (c.a_pos_max[2] + c.a_neg_max))
    targets = np.array([acceleration_target(v, c) for v in speeds])
    np.testing.assert_allclose(np.sign(targets), -np.sign(averages))
    assert np.abs(targets).max() == pytest.approx(c.max_offset)  # eq. 3.20 normalisation
    assert targets[0] < 0 < targets[-1]  # standstill: rear; fast: front


def test_neutral_point_moves_below_the_perception_threshold():
    pre = Prepositioning(load_filter_config({"prepositioning.mode": "speed"}).prepositioning,
                         SAMPLE_TIME)
    speeds = np.concatenate((np.zeros(3000), np.full(4000, 30.0), np.zeros(3000)))
    out = np.array([pre.step(v) for v in speeds])
    threshold = PerceptionThresholds().specific_force[0]
    assert np.abs(out[:, 2]).max() <= CONFIG.acceleration_max < threshold
    assert np.abs(out[:, 1]).max() <= CONFIG.velocity_max
    assert out[2999, 0] == pytest.approx(-CONFIG.rear, abs=1e-3)
    assert out[6999, 0] == pytest.approx(speed_target(30.0, CONFIG), abs=1e-3)


def test_mca_shifts_the_tripod_x_neutral_point_without_a_perceivable_cue():
    dim = load_simulator("dim")
    n = 4000
    f = np.tile([0.0, 0.0, dim.gravity], (n, 1))
    vehicle = VehicleMotion(t=np.arange(n) * SAMPLE_TIME, f=f, omega=np.zeros((n, 3)),
                            p=np.zeros((n, 3)), heading=np.zeros(n), speed=np.zeros(n),
                            s=np.zeros(n), section=np.zeros(n, dtype=int))
    run = run_streaming(make_filter_mca(dim, {"prepositioning.mode": "speed"}), vehicle)
    assert run.events == []
    assert run.motion.pos[-1, 0] == pytest.approx(-CONFIG.rear, abs=1e-3)
    np.testing.assert_allclose(run.motion.pos[-1, 1:], 0.0, atol=1e-12)
    error = cues(dim, run.motion).f - f
    assert np.abs(error).max() < PerceptionThresholds().specific_force[0]
