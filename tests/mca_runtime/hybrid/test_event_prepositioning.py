import math

import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.hybrid.event_prepositioning import (
    AccelerationEvent,
    EventPrepositioningConfig,
    extract_events,
    prepositioning_motion,
)
from mca_runtime.motion import VehicleMotion
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import specific_force

T = 0.01
DIM = load_simulator("dim")


def _drive(events, duration=120.0, cruise=15.0):
    """A straight drive at ``cruise`` with (start station, dv [m/s]) events of ±2 m/s²."""
    t = np.arange(0.0, duration, T)
    speed, s = np.empty_like(t), np.empty_like(t)
    v, x, pending = cruise, 0.0, sorted(events)
    target = None
    for k in range(t.size):
        if pending and x >= pending[0][0] and target is None:
            target = v + pending.pop(0)[1]
        if target is not None:
            v += math.copysign(min(2.0 * T, abs(target - v)), target - v)
            if v == target:
                target = None
        x += v * T
        speed[k], s[k] = v, x
    n = t.size
    zeros = np.zeros(n)
    return VehicleMotion(t=t, f=np.tile([0.0, 0.0, 9.81], (n, 1)), omega=np.zeros((n, 3)),
                         p=np.column_stack([s, zeros, zeros]), heading=zeros, speed=speed,
                         s=s, section=np.zeros(n, dtype=int))


def test_events_are_grouped_by_road_position_across_drives():
    drives = [
        _drive([(100.0, 6.0), (500.0, -8.0)]),
        _drive([(125.0, 6.0), (480.0, -8.0)]),
        _drive([(510.0, -8.0), (800.0, 5.0)]),  # a braking everybody does, one lone start
    ]
    events = extract_events(drives)
    assert [(e.sign, e.drives) for e in events] == [(1, 2), (-1, 3)]
    accel, brake = events
    assert accel.station == pytest.approx(112.5, abs=1.0)
    assert brake.station == pytest.approx(496.7, abs=1.0)
    assert brake.peak == pytest.approx(2.0, abs=0.05)
    assert brake.duration == pytest.approx(4.0, abs=0.1)
    strict = extract_events(drives, EventPrepositioningConfig(min_share=1.0))
    assert [e.sign for e in strict] == [-1]


def test_prepositioning_moves_against_the_coming_event_below_the_thresholds():
    config = EventPrepositioningConfig()
    t = np.arange(0.0, 120.0, T)
    station = 15.0 * t
    events = (AccelerationEvent(600.0, 1, 2.0, 4.0, 3),   # at 40 s: accelerating
              AccelerationEvent(1200.0, -1, 3.0, 5.0, 3))  # at 80 s: braking, strongest
    pos, vel, acc = prepositioning_motion(events, t, station, config)
    assert not np.any(pos[:, [1, 2, 3, 4, 5, 6, 8]])  # tripod x and pitch only
    x = pos[:, 0]
    before_accel, before_brake = (t > 38.5) & (t < 40), (t > 78.5) & (t < 80)
    assert np.all(x[before_accel] < -0.05) and np.all(x[before_brake] > 0.1)  # against it
    assert x.max() <= config.stroke and -x.min() <= config.stroke * 2.0 / 3.0 + 1e-9
    assert np.abs(acc[:, 0]).max() <= config.acceleration < 0.17  # below the threshold
    theta = pos[:, 7]
    assert np.abs(theta).max() <= math.radians(2.0) + 1e-12
    assert np.abs(vel[:, 7]).max() <= config.tilt_rate + 1e-12 < math.radians(3.0)
    # the tilt's specific force points with the event just before it starts
    f_x = specific_force(DIM, pos * [0, 0, 0, 0, 0, 0, 0, 1, 0], np.zeros_like(pos),
                         np.zeros_like(pos))[:, 0]
    tilted = 9.81 * math.sin(config.tilt) * 0.95
    assert np.all(f_x[(t > 39.5) & (t < 40)] > tilted)
    assert np.all(f_x[(t > 79.5) & (t < 80)] < -tilted)
    assert abs(theta[-1]) < 1e-9 and abs(x[-1]) < 1e-4  # back to neutral
    # position, velocity, acceleration consistent as every command
    np.testing.assert_allclose(np.diff(vel, axis=0), T * acc[1:], atol=1e-12)
    np.testing.assert_allclose(np.diff(pos, axis=0), 0.5 * T * (vel[1:] + vel[:-1]), atol=1e-12)


def test_thresholds_of_the_tilt_are_enforced():
    with pytest.raises(McaConfigError, match=r"'tilt': expected 0 to 2°"):
        EventPrepositioningConfig(tilt=math.radians(3))
    with pytest.raises(McaConfigError, match=r"'tilt_rate': expected below the 3 °/s"):
        EventPrepositioningConfig(tilt_rate=math.radians(3))
