from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

import protocols
from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.manoeuvres.drive_csv import COLUMNS, export_csv, import_csv, resample_uniform
from mca_runtime.manoeuvres.smartphone_drive import (
    geodetic_to_enu,
    hampel_filter,
    read_smartphone_drive,
)

SOURCE_PEAK_KMH = 57.83  # max of the 'speed' column of dresden-2014-03-26.csv


@pytest.fixture(scope="module")
def roundabout():
    return load_manoeuvre("roundabout")


def test_export_import_round_trip_is_exact(roundabout, tmp_path):
    path = export_csv(roundabout, tmp_path / "drive.csv", notes=["source: a test"])
    back = import_csv(path)
    for key in ("t", "f", "omega", "p", "heading", "speed", "s", "section"):
        np.testing.assert_array_equal(getattr(back, key), getattr(roundabout, key))
    assert back.name == "roundabout" and back.section_names == roundabout.section_names
    table = pd.read_csv(path, comment="#")  # what the docstring promises for pandas
    assert tuple(table.columns) == COLUMNS and len(table) == roundabout.n
    assert table["section"].dtype.kind == "i"
    assert "# note: source: a test" in path.read_text().splitlines()[:8]


def test_import_resamples_non_uniform_time_to_100_hz(tmp_path):
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.005, 0.04, 400))])
    line = lambda a, b: a + b * t  # noqa: E731 - linear signals are resampled exactly
    table = pd.DataFrame({
        "t": t, "f_x": line(0.1, 0.2), "f_y": line(-0.3, 0.05), "f_z": line(9.81, 0.0),
        "omega_x": line(0.0, 0.01), "omega_y": line(0.0, -0.01), "omega_z": line(0.1, 0.0),
        "x": line(0.0, 5.0), "y": line(1.0, 0.0), "z": line(0.0, 0.1), "heading": line(0, 0.3),
        "speed": line(5.0, 0.0), "s": line(0.0, 5.0), "section": (t > 4).astype(int) + 1,
    })
    path = tmp_path / "uneven.csv"
    path.write_text("# section 2: second half\n" + table.to_csv(index=False))
    motion = import_csv(path)
    assert motion.dt == pytest.approx(0.01) and motion.t[-1] <= t[-1]
    np.testing.assert_allclose(motion.f[:, 0], 0.1 + 0.2 * motion.t, atol=1e-12)
    np.testing.assert_allclose(motion.p[:, 0], 5.0 * motion.t, atol=1e-12)
    assert motion.section_names == ("section 1", "second half")
    first_two = motion.t[np.flatnonzero(motion.section == 2)[0]]
    switch = t[np.searchsorted(t, 4.0, side="right")]  # first raw sample of section 2
    assert switch <= first_two < switch + 0.01  # held from the previous raw sample


def test_import_unwraps_a_wrapped_heading(tmp_path, roundabout):
    wrapped = replace(roundabout, heading=np.angle(np.exp(1j * (roundabout.heading + 3.0))))
    back = import_csv(export_csv(wrapped, tmp_path / "wrapped.csv"))
    np.testing.assert_allclose(back.heading - back.heading[0],
                               roundabout.heading - roundabout.heading[0], atol=1e-12)


def write_table(tmp_path, edit):
    rows = ["t,f_x,f_y,f_z,omega_x,omega_y,omega_z,x,y,z,heading,speed,s,section"]
    rows += [f"{0.01 * i:.2f},0,0,9.81,0,0,0,{i},0,0,0,1,{i},0" for i in range(5)]
    path = tmp_path / "bad.csv"
    path.write_text("# name: bad\n" + edit("\n".join(rows) + "\n"))
    return path


BROKEN_CSV = {
    "missing column": (lambda s: s.replace(",f_z", "", 1),
                       r"bad\.csv line 2: missing column 'f_z' \(expected columns t,f_x,"),
    "unexpected column": (lambda s: s.replace("section", "section,extra").replace(
        ",0\n", ",0,1\n"), r"bad\.csv line 2: unexpected column 'extra'"),
    "text in a number": (lambda s: s.replace("0.02,0,0,9.81", "0.02,0,0,fast"),
                         r"bad\.csv line 5, column 'f_z': expected a finite number, found 'fast'"),
    "nan": (lambda s: s.replace("0.03,0,0,9.81", "0.03,0,0,nan"),
            r"bad\.csv line 6, column 'f_z': expected a finite number, found 'nan'"),
    "empty cell": (lambda s: s.replace("0.01,0,0", "0.01,,0"),
                   r"bad\.csv line 4, column 'f_x': expected a finite number, found ''"),
    "time going back": (lambda s: s.replace("0.03,", "0.01,"),
                        r"bad\.csv line 6, column 't': expected increasing times, found 0\.01"),
    "fractional section": (lambda s: s.replace(",3,0\n", ",3,1.5\n"),
                           r"bad\.csv line 6, column 'section': expected an integer >= 0, "
                           r"found 1\.5"),
    "negative section": (lambda s: s.replace(",2,0\n", ",2,-1\n"),
                         r"line 5, column 'section': expected an integer >= 0, found -1"),
    "station going back": (lambda s: s.replace(",1,3,0\n", ",1,0.5,0\n"),
                           r"bad\.csv line 6, column 's': expected a non-decreasing road station"),
    "huge section id": (lambda s: s.replace(",2,0\n", ",2,1000000000\n"),
                        r"bad\.csv line 5, column 'section': expected an id <= 999, found 1e\+09"),
    "huge last time": (lambda s: s.replace("0.04,", "1e9,"),
                       r"bad\.csv line 7, column 't': expected a drive of at most 14400 s, "
                       r"found 1e\+09 s"),
    "one row": (lambda s: "\n".join(s.splitlines()[:2]) + "\n",
                r"bad\.csv: expected at least 2 data rows, found 1"),
    "empty": (lambda s: "", r"bad\.csv: not a readable CSV table"),
}


@pytest.mark.parametrize("case", list(BROKEN_CSV))
def test_broken_csv_files_give_one_clear_line(tmp_path, case):
    edit, message = BROKEN_CSV[case]
    with pytest.raises(ManoeuvreError, match=message) as error:
        import_csv(write_table(tmp_path, edit))
    assert "\n" not in str(error.value)


def test_a_huge_section_id_in_a_name_line_is_refused(tmp_path):
    path = write_table(tmp_path, lambda s: "# section 100000000: far away\n" + s)
    with pytest.raises(ManoeuvreError, match=r"bad\.csv line 2: section name: expected an id "
                                             r"<= 999, found 100000000"):
        import_csv(path)


def test_a_csv_saved_with_a_byte_order_mark_reads_as_without(tmp_path, roundabout):
    plain = export_csv(roundabout, tmp_path / "plain.csv")
    marked = tmp_path / "marked.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    with_mark, without = import_csv(marked), import_csv(plain)
    np.testing.assert_array_equal(with_mark.f, without.f)
    assert with_mark.section_names == without.section_names and with_mark.name == without.name


def test_missing_csv_file(tmp_path):
    with pytest.raises(ManoeuvreError, match=r"nothing\.csv: no such file"):
        import_csv(tmp_path / "nothing.csv")


def test_resample_hold_takes_the_previous_sample():
    grid, held = resample_uniform(np.array([0.0, 0.015, 0.031]), np.array([1, 2, 3]), hold=True)
    np.testing.assert_allclose(grid, [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_array_equal(held, [1, 1, 2, 2])


def test_hampel_filter_removes_injected_spikes_and_keeps_the_signal():
    rng = np.random.default_rng(3)
    t = np.arange(2000) * 0.02
    clean = np.sin(0.5 * t) + rng.normal(0.0, 0.05, t.size)
    spiky = clean.copy()
    where = rng.choice(np.arange(20, 1980), 25, replace=False)
    spiky[where] += rng.choice([-1, 1], 25) * rng.uniform(3, 12, 25)
    filtered, outliers = hampel_filter(spiky, half_window=10, n_sigmas=3.0)
    assert outliers[where].all()
    assert np.abs(filtered - clean).max() < 0.3
    assert outliers.sum() < 25 + 0.02 * t.size  # Gaussian noise is left alone (3σ: ~0.3 %)


def test_geodetic_to_enu_matches_the_meridian_and_parallel_radii():
    a, e2 = 6378137.0, 6.69437999014e-3
    lat0 = np.radians(51.04)
    meridian = a * (1 - e2) / (1 - e2 * np.sin(lat0) ** 2) ** 1.5
    normal = a / np.sqrt(1 - e2 * np.sin(lat0) ** 2)
    d = 1e-4  # degrees: ~11 m north, ~7 m east
    enu = geodetic_to_enu(np.array([51.04 + d, 51.04]), np.array([13.79, 13.79 + d]),
                          np.array([120.0, 120.0]), (51.04, 13.79, 120.0))
    assert enu[0, 1] == pytest.approx(meridian * np.radians(d), rel=1e-4)
    assert enu[1, 0] == pytest.approx(normal * np.cos(lat0) * np.radians(d), rel=1e-4)
    assert abs(enu[0, 0]) < 1e-6 and abs(enu[0, 2]) < 0.01


def synthetic_log(motion, rotation_vs, lag, tmp_path, rng):
    """A smartphone log of ``motion``: IMU at ~50 Hz reading −f in a tilted sensor frame,
    right-handed gyroscope in deg/s, 10 Hz GPS delayed by ``lag``, spikes."""
    t_imu = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.03, 8000))])
    t_imu = t_imu[t_imu <= motion.t[-1]]
    at = lambda x, t: np.column_stack([np.interp(t, motion.t, c) for c in x.T])  # noqa: E731
    f_sensor = at(motion.f, t_imu) @ rotation_vs  # rows: R_SV f_V
    omega_sensor = at(motion.omega, t_imu) @ rotation_vs
    accel = -f_sensor + rng.normal(0.0, 0.05, f_sensor.shape)
    spikes = rng.choice(t_imu.size, 20, replace=False)
    accel[spikes, 0] += 14.0
    t_gps = np.arange(0.0, motion.t[-1], 0.1)
    delayed = np.clip(t_gps - lag, 0.0, None)
    gps = at(np.column_stack([motion.p, motion.heading, motion.speed]), delayed)
    lat0, lon0 = 51.04, 13.79
    a, e2 = 6378137.0, 6.69437999014e-3
    s2 = np.sin(np.radians(lat0)) ** 2
    meridian, normal = a * (1 - e2) / (1 - e2 * s2) ** 1.5, a / np.sqrt(1 - e2 * s2)
    fix = np.searchsorted(t_gps, t_imu, side="right") - 1
    table = pd.DataFrame({
        "millis": 1.4e12 + 1000 * t_imu,
        "ax": accel[:, 0], "ay": accel[:, 1], "az": accel[:, 2],
        "rollrate": np.degrees(omega_sensor[:, 0]), "pitchrate": np.degrees(omega_sensor[:, 1]),
        "yawrate": np.degrees(omega_sensor[:, 2]),
        "speed": np.round(3.6 * gps[fix, 4], 2),
        "course": np.mod(90.0 - np.degrees(gps[fix, 3]), 360.0),
        "latitude": lat0 + np.degrees(gps[fix, 1] / meridian),
        "longitude": lon0 + np.degrees(gps[fix, 0] / (normal * np.cos(np.radians(lat0)))),
        "altitude": 100.0 + gps[fix, 2],
    })
    path = tmp_path / "phone.csv"
    table.to_csv(path, index=False)
    return path


def test_smartphone_adapter_recovers_frame_delay_and_motion_of_a_known_drive(tmp_path):
    motion = load_manoeuvre("training")
    rotation_vs = Rotation.from_euler("xyz", [4.0, -11.0, 95.0], degrees=True).as_matrix()
    path = synthetic_log(motion, rotation_vs, 0.8, tmp_path, np.random.default_rng(11))
    drive = read_smartphone_drive(path)
    assert drive.accel_sign == -1.0 and drive.gyro_sign == 1.0
    assert drive.gps_lag == pytest.approx(0.8, abs=0.06)
    error = Rotation.from_matrix(drive.rotation @ rotation_vs.T).magnitude()
    assert np.degrees(error) < 1.5
    assert drive.spikes >= 20
    got = drive.motion
    assert got.duration == pytest.approx(motion.duration, abs=0.05)
    n = got.n
    inner = slice(200, n - 200)
    assert np.abs(got.f[inner] - motion.f[:n][inner]).max() < 0.6
    assert np.sqrt(np.mean((got.f[inner] - motion.f[:n][inner]) ** 2)) < 0.1
    assert np.abs(got.omega[inner, 2] - motion.omega[:n][inner, 2]).max() < 0.03
    assert np.abs(got.speed[inner] - motion.speed[:n][inner]).max() < 0.3
    np.testing.assert_allclose(got.p[inner, :2], motion.p[:n][inner, :2], atol=1.5)
    assert got.s[-1] == pytest.approx(motion.s[-1], rel=0.01)


def test_smartphone_adapter_missing_column(tmp_path):
    source = protocols.data_path("manoeuvres", "dresden-2014-03-26.csv")
    table = pd.read_csv(source, nrows=50).drop(columns=["yawrate"])
    table.to_csv(tmp_path / "short.csv", index=False)
    with pytest.raises(ManoeuvreError, match=r"short\.csv line 1: missing column 'yawrate'"):
        read_smartphone_drive(tmp_path / "short.csv")


@pytest.fixture(scope="module")
def dresden():
    return read_smartphone_drive(protocols.data_path("manoeuvres", "dresden-2014-03-26.csv"))


def test_dresden_lasts_216_s_with_the_source_peak_speed(dresden):
    motion = load_manoeuvre("dresden-2014")
    assert motion.duration == pytest.approx(216.0, abs=1.0)
    assert motion.dt == pytest.approx(0.01)
    # speed is GPS fused with the IMU (complementary filter): the peak stays the source's
    assert motion.speed.max() * 3.6 == pytest.approx(SOURCE_PEAK_KMH, abs=0.5)
    np.testing.assert_array_equal(motion.f, dresden.motion.f)


def test_dresden_frames_are_aligned(dresden):
    motion = dresden.motion
    assert dresden.accel_sign == -1.0  # the log reads −f with z out of the screen
    assert dresden.gps_lag == pytest.approx(1.1, abs=0.2)
    mean = motion.f.mean(axis=0)
    assert mean[2] == pytest.approx(9.8, abs=0.1) and np.hypot(*mean[:2]) < 0.3
    # source spikes (ax up to +14 m/s²) are gone
    assert np.abs(motion.f[:, :2]).max() < 6.0
    # yaw rate sign and size agree with the heading change
    heading_rate = np.gradient(motion.heading, motion.dt)
    assert np.corrcoef(motion.omega[:, 2], heading_rate)[0, 1] > 0.85
    assert trapezoid(motion.omega[:, 2], dx=motion.dt) == pytest.approx(
        motion.heading[-1] - motion.heading[0], abs=0.1)  # of -2.8 rad in all
    # forward force follows dv/dt and lateral force v·ψ̇ (positive into left turns)
    smooth = lambda x: np.convolve(x, np.ones(100) / 100, mode="same")  # noqa: E731
    assert np.corrcoef(smooth(motion.f[:, 0]), np.gradient(smooth(motion.speed), 0.01))[0, 1] > 0.7
    assert np.corrcoef(smooth(motion.f[:, 1]), smooth(motion.speed * heading_rate))[0, 1] > 0.7
    extent = motion.p.max(axis=0) - motion.p.min(axis=0)
    assert 300 < extent[0] < 1000 and 200 < extent[1] < 1000
    assert motion.s[-1] == pytest.approx(trapezoid(motion.speed, motion.t), rel=1e-9)
