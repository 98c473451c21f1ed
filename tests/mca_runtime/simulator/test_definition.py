import hashlib
import itertools
import re

import numpy as np
import pytest

import protocols
from mca_runtime.exceptions import SimulatorDefinitionError
from mca_runtime.motion import DOF_NAMES
from mca_runtime.simulator.actuators import actuator_lengths, actuator_states, twist_jacobians
from mca_runtime.simulator.definition import load_simulator

DIM = load_simulator()
DIM_TEXT = protocols.data_path("simulators", "dim.toml").read_text()
MECHANISMS = {"tripod": (slice(0, 3), DIM.tripod), "hexapod": (slice(3, 9), DIM.hexapod)}


def _levels(definition):
    limits = definition.dof_limits
    return (limits.position, limits.velocity, limits.acceleration)


def _actuator_usage(definition, pos, vel, acc):
    """Per sample, the largest fraction of any actuator limit (stroke, velocity, acceleration)."""
    states = actuator_states(definition, pos, vel, acc)
    usage = []
    for name, actuators in (("tripod", definition.tripod), ("hexapod", definition.hexapod)):
        length = getattr(states, f"{name}_length")
        usage.append(np.abs(length - actuators.mid_stroke) / actuators.half_stroke)
        usage.append(np.abs(getattr(states, f"{name}_vel")) / actuators.velocity_max)
        usage.append(np.abs(getattr(states, f"{name}_acc")) / actuators.acceleration_max)
    return np.concatenate(usage, axis=1).max(axis=1)


def test_dim_holds_table_2_2_crp_and_gravity_in_si_units():
    limits = DIM.dof_limits
    np.testing.assert_allclose(limits.position[:3], [0.80, 0.75, np.radians(25)])
    np.testing.assert_allclose(limits.velocity[2], np.radians(165))
    np.testing.assert_allclose(limits.acceleration[8], np.radians(3000))
    np.testing.assert_allclose(limits.position[3:6], [0.28, 0.25, 0.22])
    np.testing.assert_allclose(limits.velocity[3:6], [2.0, 1.7, 1.6])
    np.testing.assert_allclose(limits.acceleration[6:], np.radians([2500, 2000, 3000]))
    np.testing.assert_allclose(DIM.crp, [-0.435, 0.2815, 1.04])
    assert DIM.gravity == 9.81 and DIM.name == "dim"
    assert DIM.tripod.n == 3 and DIM.hexapod.n == 6
    assert DIM.actuator_labels[3] == "hexapod.legs[0]"
    expected_sha = hashlib.sha256(protocols.data_path("simulators", "dim.toml").read_bytes())
    assert DIM.sha256 == expected_sha.hexdigest()
    assert load_simulator(DIM.source).sha256 == DIM.sha256


def test_neutral_pose_is_mid_stroke_for_every_actuator():  # property (a)
    for _, actuators in MECHANISMS.values():
        np.testing.assert_allclose(actuators.neutral_lengths, actuators.mid_stroke, atol=1e-4)


@pytest.mark.parametrize("dof", range(9), ids=DOF_NAMES)
def test_single_dof_excursions_fit_the_actuators(dof):  # property (b)
    pos, vel, acc = (np.zeros((2, 9)) for _ in range(3))
    pos[:, dof] = np.array([1, -1]) * DIM.dof_limits.position[dof]
    assert np.all(_actuator_usage(DIM, pos, vel, acc) <= 1.0)
    pos[:] = 0.0
    vel[:, dof] = np.array([1, -1]) * DIM.dof_limits.velocity[dof]
    assert np.all(_actuator_usage(DIM, pos, vel, acc) <= 1.0)
    vel[:] = 0.0
    acc[:, dof] = np.array([1, -1]) * DIM.dof_limits.acceleration[dof]
    assert np.all(_actuator_usage(DIM, pos, vel, acc) <= 1.0)


@pytest.mark.parametrize("mechanism", ["tripod", "hexapod"])
@pytest.mark.parametrize("level", [0, 1, 2], ids=["position", "velocity", "acceleration"])
def test_combined_excursions_exceed_the_actuators(mechanism, level):  # property (c)
    dofs, _ = MECHANISMS[mechanism]
    width = dofs.stop - dofs.start
    corners = np.array(list(itertools.product([-1, 1], repeat=width)))
    states = [np.zeros((len(corners), 9)) for _ in range(3)]
    states[level][:, dofs] = corners * _levels(DIM)[level][dofs]
    usage = _actuator_usage(DIM, *states)
    assert np.all(usage > 1.0)  # every corner of the Table 2.2 box is beyond an actuator limit


def test_hexapod_and_tripod_are_well_conditioned_in_the_workspace():  # no internal singularity
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1, 1, (5000, 9)) * DIM.dof_limits.position
    lengths = actuator_lengths(DIM, pos)
    reachable = np.all(
        (lengths[:, 3:] >= DIM.hexapod.length_min) & (lengths[:, 3:] <= DIM.hexapod.length_max),
        axis=1,
    )
    tripod, hexapod = twist_jacobians(DIM, pos)
    scale = 1 / np.linalg.norm(DIM.hexapod.upper[:, :2], axis=1).mean()
    cond_h = np.linalg.cond(hexapod * [1, 1, 1, scale, scale, scale])
    cond_t = np.linalg.cond(tripod[:, :, [0, 1, 5]] * [1, 1, 1 / 1.5])
    assert reachable.sum() > 500
    assert cond_h[reachable].max() < 5 and cond_h.max() < 30
    assert cond_t.max() < 3


SECOND_SIMULATOR = """
name = "mini"
description = "a small hexapod on a small tripod (test fixture)"
gravity = 9.80665
crp = [0.0, 0.0, 0.8]
[dof_limits]
tripod_x      = { position = 0.3, velocity = 0.5, acceleration = 3 }
tripod_y      = { position = 0.3, velocity = 0.5, acceleration = 3 }
tripod_psi    = { position = 10, velocity = 40, acceleration = 200 }
hexapod_x     = { position = 0.1, velocity = 0.5, acceleration = 5 }
hexapod_y     = { position = 0.1, velocity = 0.5, acceleration = 5 }
hexapod_z     = { position = 0.1, velocity = 0.5, acceleration = 5 }
hexapod_phi   = { position = 10, velocity = 40, acceleration = 300 }
hexapod_theta = { position = 10, velocity = 40, acceleration = 300 }
hexapod_psi   = { position = 10, velocity = 40, acceleration = 300 }
[tripod]
limits = { length_min = 0.5, length_max = 1.5, velocity_max = 2.0, acceleration_max = 10.0 }
actuators = [
    { lower = [1.0, 0.5, 0.0], upper = [0.0, 0.5, 0.0] },
    { lower = [-0.933, 0.616, 0.0], upper = [-0.433, -0.25, 0.0] },
    { lower = [-0.067, -1.116, 0.0], upper = [0.433, -0.25, 0.0] },
]
[hexapod]
neutral_position = [0.0, 0.0, 0.6]
limits = { length_min = 0.4, length_max = 1.0, velocity_max = 1.0, acceleration_max = 20.0 }
legs = [
    { lower = [0.6, -0.1, 0.0], upper = [0.3, -0.4, 0.0] },
    { lower = [0.6, 0.1, 0.0], upper = [0.3, 0.4, 0.0] },
    { lower = [-0.2, 0.57, 0.0], upper = [0.2, 0.46, 0.0] },
    { lower = [-0.4, 0.47, 0.0], upper = [-0.5, 0.06, 0.0] },
    { lower = [-0.4, -0.47, 0.0], upper = [-0.5, -0.06, 0.0] },
    { lower = [-0.2, -0.57, 0.0], upper = [0.2, -0.46, 0.0] },
]
"""


def test_another_simulator_is_defined_by_another_file(tmp_path):
    path = tmp_path / "mini.toml"
    path.write_text(SECOND_SIMULATOR)
    mini = load_simulator(path)
    assert mini.name == "mini" and mini.gravity == 9.80665 and mini.sha256 != DIM.sha256
    np.testing.assert_allclose(mini.dof_limits.position[2], np.radians(10))
    np.testing.assert_allclose(mini.hexapod.neutral_lengths[0], np.sqrt(0.3**2 + 0.3**2 + 0.6**2))
    np.testing.assert_allclose(
        actuator_lengths(mini, np.zeros(9)),
        np.concatenate([mini.tripod.neutral_lengths, mini.hexapod.neutral_lengths]),
    )
    assert load_simulator(str(path)).sha256 == mini.sha256


def _edit(old, new, count=1):
    assert DIM_TEXT.count(old) >= 1, old
    return DIM_TEXT.replace(old, new, count)


BAD_FILES = {
    "leg with two numbers": (
        _edit("upper = [0.7071, -0.8426, -0.10]", "upper = [0.7071, -0.8426]"),
        r"bad\.toml: hexapod\.legs\[0\]\.upper: expected 3 numbers \[m\], got 2$",
    ),
    "missing gravity": (
        _edit("gravity = 9.81 ", "# gravity = 9.81 "),
        r"bad\.toml: gravity: missing \(expected a number\)$",
    ),
    "non-positive DoF limit": (
        _edit("position = 0.28, velocity = 2.0,", "position = 0.28, velocity = -2.0,"),
        r"bad\.toml: dof_limits\.hexapod_x\.velocity: expected a positive number, got -2\.0$",
    ),
    "zero actuator limit": (
        _edit("velocity_max = 4.8", "velocity_max = 0"),
        r"bad\.toml: tripod\.limits\.velocity_max: expected a positive number, got 0$",
    ),
    "min not below max": (
        _edit("length_min = 2.12", "length_min = 3.88"),
        r"bad\.toml: tripod\.limits\.length_min: expected length_min < length_max, "
        r"got 3\.88 >= 3\.88$",
    ),
    "neutral pose outside stroke": (
        _edit("neutral_position = [0.0, 0.0, 1.30]", "neutral_position = [0.0, 0.0, 1.80]"),
        r"bad\.toml: hexapod\.legs: entries 0, 1, 2, 3, 4, 5: neutral lengths 1\.826\d-1\.826\d m "
        r"are outside the stroke \[1\.1064, 1\.7464\] m",
    ),
    "one leg outside stroke": (
        _edit("lower = [-0.9642, 1.1491, 0.15]", "lower = [-0.9642, 1.1491, -0.45]"),
        r"bad\.toml: hexapod\.legs\[3\]: neutral length 1\.9117 m is outside the stroke "
        r"\[1\.1064, 1\.7464\] m \(the neutral pose must lie within the stroke\)$",
    ),
    "five legs": (
        _edit("    { lower = [-0.5130, -1.4095, 0.15], upper = [0.3762, -1.0337, -0.10] },\n", ""),
        r"bad\.toml: hexapod\.legs: expected 6 entries, got 5$",
    ),
    "unknown key": (
        _edit("[tripod]\n", "[tripod]\nstroke = 1.0\n"),
        r"bad\.toml: tripod\.stroke: unknown key \(expected one of: limits, actuators\)$",
    ),
    "missing DoF": (
        _edit("hexapod_psi   = {", "# hexapod_psi   = {"),
        r"bad\.toml: dof_limits\.hexapod_psi: missing \(expected a table with position, "
        r"velocity, acceleration\)$",
    ),
    "text for a number": (
        _edit("acceleration = 12 }", 'acceleration = "fast" }'),
        r"bad\.toml: dof_limits\.tripod_x\.acceleration: expected a number, got str 'fast'$",
    ),
    "crp not a list": (
        _edit("crp = [-0.435, 0.2815, 1.04]", "crp = 1.04"),
        r"bad\.toml: crp: expected 3 numbers \[m\], got float 1\.04$",
    ),
    "invalid TOML": (
        _edit('name = "dim"', "name = dim"),
        r"bad\.toml: invalid TOML: .*line 3\d",
    ),
}


@pytest.mark.parametrize("case", BAD_FILES, ids=list(BAD_FILES))
def test_bad_simulator_file_gives_one_clear_line(tmp_path, case):
    text, pattern = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SimulatorDefinitionError) as error:
        load_simulator(path)
    message = str(error.value)
    assert "\n" not in message, message
    assert re.search(pattern, message), message


def test_several_problems_give_one_line_each(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        DIM_TEXT.replace("gravity = 9.81 ", "").replace("length_min = 2.12", "length_min = -1")
    )
    with pytest.raises(SimulatorDefinitionError) as error:
        load_simulator(path)
    assert str(error.value).splitlines() == [
        f"{path}: gravity: missing (expected a number)",
        f"{path}: tripod.limits.length_min: expected a positive number, got -1",
    ]


def test_unknown_names_and_missing_files(tmp_path):
    with pytest.raises(
        SimulatorDefinitionError, match=r"^nope: no shipped simulator definition .*shipped: dim"
    ):
        load_simulator("nope")
    missing = tmp_path / "absent.toml"
    with pytest.raises(
        SimulatorDefinitionError, match=r"absent\.toml: no such simulator definition file"
    ):
        load_simulator(missing)
