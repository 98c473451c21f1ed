import numpy as np
import pytest

from mca_runtime.exceptions import MotionDataError
from mca_runtime.motion import DOF_NAMES, SimCommand, SimMotion, VehicleMotion


def _motion(n=5, dt=0.01, **override):
    t = np.arange(n) * dt
    fields = dict(
        t=t,
        f=np.tile([0.0, 0.0, 9.81], (n, 1)),
        omega=np.zeros((n, 3)),
        p=np.zeros((n, 3)),
        heading=np.zeros(n),
        speed=np.zeros(n),
        s=np.zeros(n),
        section=np.ones(n, dtype=int),
        section_names=("start",),
    )
    fields.update(override)
    return VehicleMotion(**fields)


def test_sample_round_trip():
    motion = _motion()
    sample = motion.sample(3)
    assert sample.t == pytest.approx(0.03)
    assert sample.f.tolist() == [0.0, 0.0, 9.81]
    assert motion.dt == pytest.approx(0.01) and motion.n == 5


@pytest.mark.parametrize(
    "override, message",
    [
        (dict(f=np.zeros((5, 2))), r"f: expected an array of shape \(5, 3\)"),
        (dict(t=np.array([0, 0.01, 0.03, 0.04, 0.05])), "uniform"),
        (dict(speed=np.array([0, 1, np.nan, 1, 1.0])), "speed: non-finite value at sample 2"),
        (dict(s=np.array([0, 1, 0.5, 2, 3.0])), "road station decreases at sample 2"),
        (dict(section=np.array([0, 1, 2, 1, 1])), "id 2 has no name"),
    ],
)
def test_bad_motion_names_the_field(override, message):
    with pytest.raises(MotionDataError, match=message):
        _motion(**override)


def test_sim_motion_from_commands_round_trip():
    rng = np.random.default_rng(0)
    commands = [
        SimCommand(k * 0.01, rng.normal(size=9), rng.normal(size=9), rng.normal(size=9))
        for k in range(4)
    ]
    motion = SimMotion.from_commands(commands)
    assert motion.pos.shape == (4, len(DOF_NAMES))
    for k, sent in enumerate(commands):  # every sample and level comes back where it was put
        back = motion.command(k)
        assert back.t == sent.t
        for level in ("pos", "vel", "acc"):
            np.testing.assert_array_equal(getattr(back, level), getattr(sent, level))
            np.testing.assert_array_equal(getattr(motion, level)[k], getattr(sent, level))
