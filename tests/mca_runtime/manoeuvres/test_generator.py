import math

import numpy as np
import pytest
from scipy.integrate import trapezoid

from mca_runtime.manoeuvres.consistency import check_consistency
from mca_runtime.manoeuvres.course import (
    Course,
    Curve,
    DriverParameters,
    SpeedTarget,
    Stop,
    Straight,
    VehicleParameters,
    VerticalCurve,
)
from mca_runtime.manoeuvres.course_file import load_course
from mca_runtime.manoeuvres.drive_csv import export_csv, import_csv
from mca_runtime.manoeuvres.generator import GRAVITY, DriverStyle, generate_drive
from mca_runtime.motion import SAMPLE_TIME
from mca_runtime.simulator.rotations import cardan_matrix

DT = SAMPLE_TIME
RELAXED = DriverParameters(accel=2.0, decel=2.5, lateral=9.0, jerk=3.0)


def drive_of(*sections, driver=RELAXED, vehicle=None):
    course = Course("test", (Stop(1.0), *sections, Stop(1.0)), driver=driver,
                    vehicle=vehicle or VehicleParameters())
    return generate_drive(course)


@pytest.fixture(scope="module")
def arc_drive():
    # 10 m/s through a 50 m radius left arc of 180° (plus clothoids): a_y = 2 m/s², ψ̇ = 0.2
    return drive_of(SpeedTarget(10.0), Straight(100.0),
                    Curve(radius=50.0, angle=math.pi, transition=15.0), Straight(60.0))


@pytest.fixture(scope="module")
def urban():
    return generate_drive(load_course("thesis-urban"))


def steady_arc(drive):
    # samples well inside the circular arc (clothoids: 100-115 m, 242-257 m)
    s = drive.motion.s
    return (s > 130) & (s < 230)


def test_speed_change_is_the_integral_of_the_longitudinal_acceleration(urban):
    motion = urban.motion
    v = motion.speed
    for start, stop in [(0, motion.n - 1), (500, 2600), (7000, 9000), (20000, 29000)]:
        window = slice(start, stop + 1)
        assert trapezoid(urban.longitudinal_acceleration[window], dx=DT) == pytest.approx(
            v[stop] - v[start], abs=2e-3)
        # the same from the specific force alone: f_x = dv/dt + g sin γ (eq. 3.6: θ = −γ)
        a_x = motion.f[window, 0] - GRAVITY * np.sin(urban.grade[window])
        assert trapezoid(a_x, dx=DT) == pytest.approx(v[stop] - v[start], abs=2e-3)


def test_lateral_acceleration_and_yaw_rate_on_a_circular_arc(arc_drive):
    motion, inside = arc_drive.motion, steady_arc(arc_drive)
    assert inside.sum() > 500
    v = motion.speed[inside]
    np.testing.assert_allclose(v, 10.0, rtol=1e-6)
    # independent: finite differences of the exported position and heading
    velocity = np.gradient(motion.p, DT, axis=0)
    accel = np.gradient(velocity, DT, axis=0)
    normal = np.column_stack([-np.sin(motion.heading), np.cos(motion.heading)])
    lateral = np.einsum("ni,ni->n", accel[:, :2], normal)[inside]
    np.testing.assert_allclose(lateral, v**2 / 50.0, rtol=1e-4)  # eq. 8.1
    yaw_rate = np.gradient(motion.heading, DT)[inside]
    np.testing.assert_allclose(yaw_rate, v / 50.0, rtol=1e-6)  # eq. 8.2
    roll = arc_drive.angles[inside, 0]
    np.testing.assert_allclose(motion.omega[inside, 2], np.cos(roll) * v / 50.0, rtol=1e-9)


def test_roll_in_a_left_turn_dips_the_right_side(arc_drive):
    motion, inside = arc_drive.motion, steady_arc(arc_drive)
    roll = arc_drive.angles[inside, 0]
    # steady state of τφ̇ + φ = K a_y: 0.5 °/(m/s²) × 2 m/s² = 1°, positive in ISO 8855
    np.testing.assert_allclose(np.degrees(roll[200:]), 1.0, rtol=1e-6)
    rotation = cardan_matrix(*arc_drive.angles[inside].T)
    left_axis_in_inertial = rotation[:, 1, :]  # row y of R_VI = V's y axis in I
    assert np.all(left_axis_in_inertial[:, 2] > 0.017)  # left side up, right side down
    # the tilt adds gravity to the measured lateral force: f_y = a_y cos φ + g sin φ
    np.testing.assert_allclose(motion.f[inside, 1][200:],
                               2.0 * np.cos(roll[200:]) + GRAVITY * np.sin(roll[200:]),
                               rtol=1e-6)
    assert np.all(motion.f[inside, 1] > 2.0)


def test_right_turn_rolls_the_other_way():
    drive = drive_of(SpeedTarget(10.0), Straight(50.0), Curve(50.0, -math.pi / 2, 10.0),
                     Straight(30.0))
    assert drive.angles[:, 0].min() < -0.015 and drive.angles[:, 0].max() < 1e-12
    assert drive.motion.omega[:, 2].min() < -0.19


def test_specific_force_at_rest_is_plus_g(urban):
    motion = urban.motion
    still = motion.speed == 0.0
    at_rest = still & np.roll(still, 1) & np.roll(still, -1)  # not starting or stopping
    assert at_rest[1:295].all() and at_rest[-295:-1].all()  # 3 s start and end holds
    np.testing.assert_allclose(motion.f[at_rest], np.tile([0.0, 0.0, GRAVITY],
                                                          (at_rest.sum(), 1)), atol=1e-6)
    np.testing.assert_allclose(motion.omega[at_rest], 0.0, atol=1e-9)


def test_specific_force_is_rotated_acceleration_plus_gravity(urban):
    motion = urban.motion
    accel = np.gradient(np.gradient(motion.p, DT, axis=0), DT, axis=0)  # independent of a_I
    rotation = cardan_matrix(*urban.angles.T)
    expected = np.einsum("nij,nj->ni", rotation, accel + np.array([0.0, 0.0, GRAVITY]))
    np.testing.assert_allclose(motion.f[2:-2], expected[2:-2], atol=0.05)
    # with a constant pitch θ the longitudinal force is −g sin θ (eq. 3.6): road grade only
    climbing = (np.abs(urban.longitudinal_acceleration) < 1e-9) & (np.abs(urban.grade) > 0.05)
    assert climbing.sum() > 10
    np.testing.assert_allclose(motion.f[climbing, 0],
                               -GRAVITY * np.sin(urban.angles[climbing, 1]), atol=2e-4)


def test_position_derivative_is_the_velocity_along_the_road(urban):
    motion = urban.motion
    velocity = np.gradient(motion.p, DT, axis=0)
    grade = urban.grade
    expected = motion.speed[:, None] * np.column_stack(
        [np.cos(grade) * np.cos(motion.heading), np.cos(grade) * np.sin(motion.heading),
         np.sin(grade)])
    np.testing.assert_allclose(velocity[1:-1], expected[1:-1], atol=2e-4)
    # horizontal speed times grade is the climb: v·[cψ, sψ, tan γ] cos γ
    np.testing.assert_allclose(velocity[1:-1, 2],
                               (np.hypot(*velocity[1:-1, :2].T) * np.tan(grade[1:-1])),
                               atol=2e-4)
    assert trapezoid(motion.speed, dx=DT) == pytest.approx(motion.s[-1], rel=1e-9)


def test_crest_pitches_the_car_and_lightens_it_at_the_top():
    radius, speed = 100.0, 15.0
    drive = drive_of(SpeedTarget(speed), Straight(80.0),
                     VerticalCurve(length=100.0, radius=radius, crest=True), Straight(50.0))
    motion = drive.motion
    top = np.argmin(np.abs(motion.s - 130.0))
    assert motion.p[top, 2] == pytest.approx(100**2 / (4 * np.pi**2 * radius), rel=2e-3)
    assert motion.f[top, 2] == pytest.approx(GRAVITY - speed**2 / radius, rel=1e-3)
    assert motion.omega[top, 1] == pytest.approx(speed / radius, rel=1e-3)  # nose down
    uphill = np.argmin(np.abs(motion.s - 100.0))
    assert drive.angles[uphill, 1] < 0  # nose up on the way up (ISO 8855)
    np.testing.assert_allclose(np.gradient(drive.angles[:, 1], DT)[2:-2],
                               drive.angle_rates[2:-2, 1], atol=1e-4)


def test_limits_of_the_driver_are_respected(urban):
    course = load_course("thesis-urban")
    motion = urban.motion
    assert motion.speed.max() <= 90 / 3.6 * (1 + 1e-6)
    jerk = np.gradient(urban.longitudinal_acceleration, DT)
    assert np.abs(jerk).max() <= course.driver.jerk * 1.001
    assert urban.longitudinal_acceleration.max() <= course.driver.accel * (1 + 1e-6)
    assert urban.longitudinal_acceleration.min() >= -3.5 * (1 + 1e-6)  # strongest target decel
    # the comfort limit of v²κ holds except where jerk smoothing rounds the curve entry
    assert np.abs(urban.lateral_acceleration).max() <= course.driver.lateral * 1.05


def test_stop_holds_the_car_at_its_station_for_its_dwell_time():
    drive = drive_of(SpeedTarget(12.0), Straight(80.0), Stop(4.0), Straight(60.0))
    motion = drive.motion
    middle = (motion.t > 5) & (motion.t < motion.t[-1] - 5)
    still = middle & (motion.speed == 0.0)
    assert still.sum() * DT == pytest.approx(4.0, abs=2 * DT)
    np.testing.assert_allclose(motion.s[still], 80.0, atol=1e-6)
    assert motion.s[-1] == pytest.approx(140.0, abs=1e-9)
    assert motion.speed[0] == 0.0 and motion.speed[-1] == 0.0


def test_sections_follow_the_road_station(urban):
    motion = urban.motion
    assert set(np.unique(motion.section)) == set(range(1, 11))
    assert np.all(np.diff(motion.section) >= 0)  # thesis-urban is rated end to end, in order
    assert motion.section_names[2] == "Roundabout"


def test_driver_style_changes_only_what_it_says():
    course = load_course("roundabout")
    base = generate_drive(course)
    faster = generate_drive(course, DriverStyle(speed_offsets=(2.0, 2.0, 2.0)))
    assert faster.motion.speed.max() == pytest.approx(base.motion.speed.max() + 2.0, abs=1e-6)
    np.testing.assert_allclose(faster.motion.p[-1], base.motion.p[-1], atol=1e-2)
    with pytest.raises(ValueError, match="speed_offsets: expected 3 values"):
        generate_drive(course, DriverStyle(speed_offsets=(1.0,)))


def test_thesis_urban_export_passes_the_physical_consistency_checks(urban, tmp_path):
    path = export_csv(urban.motion, tmp_path / "thesis-urban.csv")
    checks = check_consistency(import_csv(path))
    assert [c.name for c in checks if not c.passed] == []
    assert len(checks) == 10


def test_consistency_checks_catch_a_wrong_sign_and_a_missing_gravity(urban):
    from dataclasses import replace

    motion = urban.motion
    flipped = replace(motion, omega=motion.omega * [1, 1, -1])
    failed = {c.name for c in check_consistency(flipped) if not c.passed}
    assert "yaw rate" in failed
    no_gravity = replace(motion, f=motion.f - [0.0, 0.0, GRAVITY])
    failed = {c.name for c in check_consistency(no_gravity) if not c.passed}
    assert {"specific force", "at rest (f_z = g)"} <= failed
