"""Adapter for smartphone-class drive logs (IMU + GPS), such as the Dresden 2014 drive.

Input: a CSV with (at least) the columns ``millis`` (epoch time [ms]), ``ax, ay, az``
(accelerometer [m/s²], gravity included, sensor axes), ``rollrate, pitchrate, yawrate``
(gyroscope [deg/s]), ``speed`` [km/h], ``course`` [deg clockwise from north], ``latitude``,
``longitude`` [deg, WGS84] and ``altitude`` [m]. The IMU is sampled irregularly (~50 Hz,
each row), the GPS fields at ~10 Hz (a row repeats the last fix until a new one arrives).

Steps, each estimated from the data:

1. **Spikes**: a Hampel filter on every IMU channel (running median over
   ``2·half_window + 1`` samples; samples further than ``n_sigmas`` scaled MADs from it are
   replaced by the median).
2. **Resampling** to :data:`~mca_runtime.motion.SAMPLE_TIME`: IMU rows interpolated
   linearly; each GPS field interpolated between the rows where it changes (its fixes).
3. **GPS delay**: GPS speed, course and position lag the IMU (a receiver filters them;
   ~1.1 s here). The lag maximising |correlation| between the GPS heading rate and the
   gyroscope's rate about the gravity axis (0 … ``max_gps_lag``) is removed from all GPS
   fields. The last ``lag`` seconds, which the delayed GPS no longer covers, are
   dead-reckoned from the IMU (speed from f_x, heading from ω_z), so the drive keeps the
   length of the log.
4. **Frames**: the vertical axis is the direction of the mean accelerometer reading while
   the car neither accelerates nor turns (|dv/dt| and |v ψ̇| < 0.3 m/s²); the forward axis
   is the horizontal direction whose specific force best explains dv/dt of the GPS speed
   (least squares); left = up × forward, so V is right-handed. Whether the accelerometer
   reports the specific force or its negative (both conventions exist; a level phone reads
   +g or −g on the axis out of its screen) cannot be told from gravity alone: the sign is
   chosen so that the lateral specific force correlates positively with v ψ̇ of the GPS
   track, i.e. points into left turns. The gyroscope is rotated with the same matrix and
   its sense chosen so that ω_z correlates positively with the GPS heading rate. The
   Dresden log reads −f (z axis out of the screen, pointing up) and its gyroscope is
   right-handed.
5. **Gyroscope bias**: ω_x and ω_y lose their mean (the car's roll and pitch return), ω_z
   the part that makes ∫ω_z dt differ from the GPS heading change.
6. **Filtering**: f and ω low-pass (zero-phase Butterworth, ``imu_cutoff``); position and
   heading ``gps_cutoff``; altitude ``altitude_cutoff``; speed is not filtered (its peak
   stays the source's).
7. **Inertial frame**: local east-north-up tangent plane of WGS84 at the first fix (x east,
   y north, z up); heading ψ = 90° − course (counter-clockwise from east); road station
   s = ∫ v dt with the GPS (Doppler) speed — the GPS track itself is a few percent longer
   because its position noise adds length.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.ndimage import median_filter
from scipy.signal import butter, sosfiltfilt

from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.drive_csv import read_numeric_csv, resample_uniform
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion

__all__ = [
    "SmartphoneDrive",
    "SmartphoneSettings",
    "geodetic_to_enu",
    "hampel_filter",
    "read_smartphone_drive",
]

COLUMNS = ("millis", "ax", "ay", "az", "rollrate", "pitchrate", "yawrate", "speed", "course",
           "latitude", "longitude", "altitude")
"""Columns the adapter reads (others are ignored)."""

_WGS84_A = 6378137.0  # semi-major axis [m]
_WGS84_E2 = 6.69437999014e-3  # first eccentricity squared
_QUIET = 0.3  # m/s², |dv/dt| and |v ψ̇| below this count as "not accelerating"


@dataclass(frozen=True)
class SmartphoneSettings:
    """Filter settings of the smartphone adapter (module docstring, steps 1, 3, 6)."""

    hampel_half_window: int = 10
    """Half width of the Hampel window [samples] (~0.2 s at 50 Hz)."""
    hampel_sigmas: float = 3.0
    """Outlier threshold in scaled median absolute deviations."""
    imu_cutoff: float = 5.0
    """Low-pass corner of f and ω [Hz]."""
    gps_cutoff: float = 0.5
    """Low-pass corner of the signals used to estimate delay and frames [Hz]."""
    fusion_cutoff: float = 0.2
    """Cross-over of the complementary filters of speed, heading and position [Hz]."""
    altitude_cutoff: float = 0.2
    """Low-pass corner of the GPS altitude [Hz]."""
    max_gps_lag: float = 3.0
    """Largest GPS delay searched [s]."""
    moving_speed: float = 1.0
    """GPS course is used only above this speed [m/s]."""


@dataclass(frozen=True, eq=False)
class SmartphoneDrive:
    """An imported smartphone drive and what the adapter estimated."""

    motion: VehicleMotion
    """The drive at 100 Hz in frame V / the local tangent plane."""
    rotation: np.ndarray
    """``R_VS``: rows are V's x (forward), y (left), z (up) axes in sensor coordinates."""
    accel_sign: float
    """+1 if the accelerometer reads the specific force, −1 if it reads its negative."""
    gyro_sign: float
    """+1 if the gyroscope is right-handed about the sensor axes, −1 if reversed."""
    gps_lag: float
    """Delay of the GPS fields behind the IMU that was removed [s]."""
    gyro_bias: np.ndarray
    """Removed gyroscope bias in V [rad/s]."""
    spikes: int
    """Number of IMU values replaced by the Hampel filter."""


def hampel_filter(x: np.ndarray, half_window: int, n_sigmas: float = 3.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Replace outliers of ``x`` by the running median (Hampel identifier).

    Parameters
    ----------
    x : numpy.ndarray
        Samples, shape (N,).
    half_window : int
        The median and the median absolute deviation (MAD) use ``2·half_window + 1``
        samples.
    n_sigmas : float
        A sample is an outlier if it is further than ``n_sigmas · 1.4826 · MAD`` from the
        median (1.4826 MAD estimates the standard deviation of Gaussian noise).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The filtered samples and the boolean outlier mask.
    """
    size = 2 * half_window + 1
    median = median_filter(x, size=size, mode="nearest")
    deviation = np.abs(x - median)
    scale = 1.4826 * median_filter(deviation, size=size, mode="nearest")
    outliers = deviation > n_sigmas * scale
    return np.where(outliers, median, x), outliers


def geodetic_to_enu(latitude: np.ndarray, longitude: np.ndarray, altitude: np.ndarray,
                    origin: tuple[float, float, float]) -> np.ndarray:
    """WGS84 latitude, longitude [deg] and altitude [m] to east-north-up [m] at ``origin``.

    Exact (via Earth-centred coordinates), shape (N, 3).
    """
    def ecef(lat, lon, alt):
        lat, lon = np.radians(lat), np.radians(lon)
        n = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
        return np.stack([(n + alt) * np.cos(lat) * np.cos(lon),
                         (n + alt) * np.cos(lat) * np.sin(lon),
                         (n * (1.0 - _WGS84_E2) + alt) * np.sin(lat)], axis=-1)

    lat0, lon0 = np.radians(origin[0]), np.radians(origin[1])
    east = np.array([-np.sin(lon0), np.cos(lon0), 0.0])
    north = np.array([-np.sin(lat0) * np.cos(lon0), -np.sin(lat0) * np.sin(lon0), np.cos(lat0)])
    up = np.array([np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)])
    delta = ecef(latitude, longitude, altitude) - ecef(*origin)
    return delta @ np.column_stack([east, north, up])


def _lowpass(x: np.ndarray, cutoff: float) -> np.ndarray:
    sos = butter(2, cutoff, fs=1.0 / SAMPLE_TIME, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def _fixes(t: np.ndarray, *fields: np.ndarray) -> np.ndarray:
    """Rows where any of ``fields`` changes: the GPS fixes (the first row is one)."""
    changed = np.zeros(t.size, dtype=bool)
    changed[0] = True
    for field in fields:
        changed[1:] |= np.diff(field) != 0
    return changed


def _gps_lag(grid: np.ndarray, heading_rate: np.ndarray, gyro: np.ndarray, up: np.ndarray,
             settings: SmartphoneSettings) -> float:
    """Delay of the GPS heading rate behind the gyroscope (step 3)."""
    vertical = _lowpass(gyro @ up, settings.gps_cutoff)
    best, best_lag = -1.0, 0
    for lag in range(0, int(settings.max_gps_lag / SAMPLE_TIME) + 1, 2):
        late, early = heading_rate[lag:], vertical[: vertical.size - lag]
        score = abs(np.corrcoef(late, early)[0, 1])
        if score > best:
            best, best_lag = score, lag
    return best_lag * SAMPLE_TIME


class _Gps:
    """GPS fields of a log, interpolated at any times after removing a delay."""

    def __init__(self, t: np.ndarray, table, settings: SmartphoneSettings) -> None:
        self.settings = settings
        fix = _fixes(t, table["latitude"].to_numpy(), table["longitude"].to_numpy())
        self.t_fix, self.lat, self.lon = t[fix], table["latitude"].to_numpy()[fix], \
            table["longitude"].to_numpy()[fix]
        alt = _fixes(t, table["altitude"].to_numpy())
        self.t_alt, self.alt = t[alt], table["altitude"].to_numpy()[alt]
        spd = _fixes(t, table["speed"].to_numpy())
        self.t_speed, self.speed = t[spd], table["speed"].to_numpy()[spd] / 3.6
        course = _fixes(t, table["course"].to_numpy())
        moving = table["speed"].to_numpy()[course] / 3.6 > settings.moving_speed
        if moving.sum() < 2:
            raise ManoeuvreError("smartphone log: the car never moves: cannot align frames")
        self.t_course = t[course][moving]
        self.end = float(min(self.t_fix[-1], self.t_speed[-1], self.t_course[-1]))
        self.heading = np.unwrap(np.radians(90.0 - table["course"].to_numpy()[course][moving]))

    def speed_at(self, grid: np.ndarray, lag: float) -> np.ndarray:
        return np.interp(grid, self.t_speed - lag, self.speed)

    def heading_at(self, grid: np.ndarray, lag: float) -> np.ndarray:
        return np.interp(grid, self.t_course - lag, self.heading)

    def position_at(self, grid: np.ndarray, lag: float) -> np.ndarray:
        lat = np.interp(grid, self.t_fix - lag, self.lat)
        lon = np.interp(grid, self.t_fix - lag, self.lon)
        alt = np.interp(grid, self.t_alt - lag, self.alt)
        return geodetic_to_enu(lat, lon, alt, (lat[0], lon[0], alt[0]))


def _axes(accel: np.ndarray, dvdt: np.ndarray, lateral: np.ndarray):
    """Rotation R_VS and accelerometer sign from low-passed readings (step 4)."""
    quiet = (np.abs(dvdt) < _QUIET) & (np.abs(lateral) < _QUIET)
    if quiet.sum() < 100:
        raise ManoeuvreError("smartphone log: less than 1 s without acceleration: "
                             "cannot find the gravity direction")
    up = accel[quiet].mean(axis=0)
    up /= np.linalg.norm(up)
    horizontal = accel - np.outer(accel @ up, up)
    design = np.column_stack([horizontal, np.ones(dvdt.size)])
    coefficients = np.linalg.lstsq(design, dvdt, rcond=None)[0][:3]
    forward = coefficients - (coefficients @ up) * up
    forward /= np.linalg.norm(forward)
    left = np.cross(up, forward)
    sign = 1.0 if np.corrcoef(accel @ left, lateral)[0, 1] > 0 else -1.0
    # a reading of −f flips every axis estimated from it; left = up × forward is unchanged
    return np.vstack([sign * forward, left, sign * up]), sign


def _fuse(gps: np.ndarray, rate: np.ndarray, covered: np.ndarray, cutoff: float) -> np.ndarray:
    """Complementary filter: ``∫rate dt`` plus the low-passed GPS correction (step 6).

    Below ``cutoff`` the result follows the GPS, above it the integrated IMU rate. After
    the GPS coverage ends the last correction is held (dead reckoning).
    """
    integral = cumulative_trapezoid(rate, dx=SAMPLE_TIME, axis=0, initial=0.0)
    correction = gps - integral
    last = int(np.flatnonzero(covered)[-1])
    correction[last + 1:] = correction[last]
    return integral + _lowpass(correction, cutoff)


def read_smartphone_drive(path: str | Path, name: str | None = None,
                          settings: SmartphoneSettings | None = None) -> SmartphoneDrive:
    """Import a smartphone drive log (module docstring) as vehicle motion at 100 Hz.

    Parameters
    ----------
    path : str or Path
        The CSV log.
    name : str, optional
        Name of the motion (default: the file stem).
    settings : SmartphoneSettings, optional
        Filter settings.

    Raises
    ------
    ManoeuvreError
        For a missing column, a non-numeric value (naming line and column), time that does
        not increase, or a log in which the frames cannot be aligned.
    """
    settings = settings or SmartphoneSettings()
    path = Path(path)
    table, header = read_numeric_csv(path, COLUMNS)
    t = (table["millis"].to_numpy() - table["millis"].iloc[0]) / 1000.0
    if np.any(np.diff(t) <= 0):
        row = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ManoeuvreError(f"{path} line {len(header) + 2 + row}, column 'millis': expected "
                             f"increasing times, found {float(table['millis'].iloc[row])!r} "
                             f"after {float(table['millis'].iloc[row - 1])!r}")
    imu = table[["ax", "ay", "az", "rollrate", "pitchrate", "yawrate"]].to_numpy()
    cleaned = np.column_stack([hampel_filter(column, settings.hampel_half_window,
                                             settings.hampel_sigmas)[0] for column in imu.T])
    spikes = int(np.sum(cleaned != imu))
    cleaned[:, 3:] = np.radians(cleaned[:, 3:])
    grid, imu_grid = resample_uniform(t, cleaned)
    accel_raw, gyro_raw = imu_grid[:, :3], imu_grid[:, 3:]
    gps = _Gps(t, table, settings)
    accel_slow = _lowpass(accel_raw, settings.gps_cutoff)
    up_guess = accel_slow.mean(axis=0) / np.linalg.norm(accel_slow.mean(axis=0))
    heading_rate = np.gradient(_lowpass(gps.heading_at(grid, 0.0), settings.gps_cutoff),
                               SAMPLE_TIME)
    lag = _gps_lag(grid, heading_rate, gyro_raw, up_guess, settings)
    speed = gps.speed_at(grid, lag)
    heading = gps.heading_at(grid, lag)
    speed_slow = _lowpass(speed, settings.gps_cutoff)
    heading_rate = np.gradient(_lowpass(heading, settings.gps_cutoff), SAMPLE_TIME)
    rotation, accel_sign = _axes(accel_slow, np.gradient(speed_slow, SAMPLE_TIME),
                                 speed_slow * heading_rate)
    f = accel_sign * _lowpass(accel_raw, settings.imu_cutoff) @ rotation.T
    omega = _lowpass(gyro_raw, settings.imu_cutoff) @ rotation.T
    gyro_sign = 1.0 if np.corrcoef(_lowpass(omega[:, 2], settings.gps_cutoff),
                                   heading_rate)[0, 1] > 0 else -1.0
    omega *= gyro_sign
    covered = grid <= gps.end - lag
    bias = omega[covered].mean(axis=0)
    bias[2] -= (heading[covered][-1] - heading[0]) / (grid[covered][-1] - grid[0])
    omega -= bias
    cutoff = settings.fusion_cutoff
    speed = np.maximum(_fuse(speed, f[:, 0], covered, cutoff), 0.0)
    heading = _fuse(heading, omega[:, 2], covered, cutoff)
    velocity = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading),
                                                 np.zeros_like(heading)])
    position = gps.position_at(grid, lag)
    position[:, :2] = _fuse(position[:, :2], velocity[:, :2], covered, cutoff)
    position[:, 2] = _lowpass(position[:, 2], settings.altitude_cutoff)
    motion = VehicleMotion(
        t=grid, f=f, omega=omega, p=position - position[0], heading=heading, speed=speed,
        s=cumulative_trapezoid(speed, grid, initial=0.0), section=np.zeros(grid.size, int),
        name=name or path.stem,
    )
    return SmartphoneDrive(motion, rotation, accel_sign, gyro_sign, lag, bias, spikes)
