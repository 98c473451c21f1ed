import math

import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.mpc.config import mpc_config
from mca_runtime.mpc.weights import load_weights
from mca_runtime.simulator.definition import load_simulator
from tests.mca_runtime.mpc_drives import SMALL, pulse_drive

DEFINITION = load_simulator("dim")


def test_single_weights_replace_the_presets():
    config = mpc_config("mpc", {"Q.omega_x": "25", "R.hexapod_phi": "0.5", "S.tripod_x_ddot": "2"})
    assert config.weight_overrides == (("Q.omega_x", 25.0), ("R.hexapod_phi", 0.5),
                                       ("S.tripod_x_ddot", 2.0))
    preset = load_weights("d3", DEFINITION)
    changed = load_weights("d3", DEFINITION, overrides=dict(config.weight_overrides))
    assert changed.q[0] == 25.0 and changed.r[0] == 0.5 and changed.s[7] == 2.0
    assert changed.t[7] == 2.0  # d3: T = t_over_s · S follows the S override
    keep = np.ones(6, dtype=bool)
    keep[0] = False
    np.testing.assert_array_equal(changed.q[keep], preset.q[keep])
    mca = make_mca("mpc", DEFINITION, {**SMALL, "weights": "d3", "Q.omega_x": "25"})
    resolved = mca.resolved_config()
    assert resolved["weights"]["Q"]["omega_x"] == 25.0 and resolved["preset"] == "d3"
    assert resolved["weights"]["Q"]["f_x"] == preset.q[3]
    assert resolved["horizons"] == {"Hp": 24, "Hu": 4, "Hc": 8}


@pytest.mark.parametrize(("params", "message"), [
    ({"Q.f_w": "1"}, "unknown parameter"),
    ({"Q.f_x": "-1"}, r"parameter Q.f_x: expected a number >= 0"),
    ({"tilt_rate_max_deg_s": "0"}, r"tilt_rate_max_deg_s: expected a number > 0 or off"),
])
def test_bad_weights_and_bounds_are_named(params, message):
    with pytest.raises(McaConfigError, match=message):
        mpc_config("mpc", params)


def test_tilt_rate_and_angular_acceleration_bounds_hold_in_the_commands():
    vehicle = pulse_drive(160)
    free = run_streaming(make_mca("mpc", DEFINITION, {**SMALL, "weights": "d3-tuned"}),
                         vehicle).motion
    bounds = {"tilt_rate_max_deg_s": "0.05", "angular_acceleration_max_deg_s2": "4"}
    bounded = run_streaming(make_mca("mpc", DEFINITION, {**SMALL, "weights": "d3-tuned",
                                                         **bounds}), vehicle).motion
    rate, acceleration = math.radians(0.05), math.radians(4.0)
    assert np.max(np.abs(free.vel[:, 6:8])) > 2 * rate  # the bound is active
    assert np.max(np.abs(bounded.vel[:, 6:8])) <= rate * (1 + 1e-9)
    assert np.max(np.abs(free.acc[:, [2, 6, 7, 8]])) > 2 * acceleration
    assert np.max(np.abs(bounded.acc[:, [2, 6, 7, 8]])) <= acceleration * (1 + 1e-9)
