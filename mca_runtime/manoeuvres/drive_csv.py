"""Recorded drives as CSV: the export format, its import, and resampling to 100 Hz.

File format (what ``cuelab manoeuvre export`` writes and :func:`import_csv` reads)::

    # cuelab vehicle motion: SI units (s, m/s², rad/s, m, rad, m/s); frame V at the ...
    # name: thesis-urban
    # section 1: Acceleration procedure
    # section 2: Overland course 1
    # note: any further line (e.g. the source and licence of recorded data)
    t,f_x,f_y,f_z,omega_x,omega_y,omega_z,x,y,z,heading,speed,s,section
    0.0,0.0,0.0,9.81,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,1

* ``t`` time [s]; ``f_x, f_y, f_z`` specific force in V including gravity (f_z ≈ +9.81 at
  rest) [m/s²]; ``omega_*`` angular velocity of V in V [rad/s] (ISO 8855, z up); ``x, y, z``
  position in the inertial frame [m]; ``heading`` yaw angle [rad] (continuous); ``speed``
  [m/s]; ``s`` road station [m] (non-decreasing); ``section`` rated-section id (integer,
  0 = none, at most :data:`MAX_SECTION_ID`). A drive lasts at most :data:`MAX_DURATION_S`.
  The file is UTF-8, with or without a byte-order mark (as spreadsheets save it).
* Leading ``#`` lines carry the name, the section names (``# section N: NAME``) and notes;
  ids without a name line are named ``section N`` on import. pandas reads the file with
  ``pd.read_csv(path, comment="#")``; spreadsheet programs show the ``#`` lines as text
  rows above the table.
* Floats are written in the shortest form that reads back to the same double, so export
  and import round-trip exactly.
* Import accepts the columns in any order, uniform or non-uniform increasing time, and
  resamples to :data:`~mca_runtime.motion.SAMPLE_TIME` unless already sampled at it
  (linear interpolation; heading unwrapped first; section held from the previous sample).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion

__all__ = ["COLUMNS", "export_csv", "import_csv", "read_numeric_csv", "resample_uniform"]

COLUMNS: tuple[str, ...] = (
    "t", "f_x", "f_y", "f_z", "omega_x", "omega_y", "omega_z",
    "x", "y", "z", "heading", "speed", "s", "section",
)
"""Columns of the recorded-drive CSV format, in the order they are written."""

_TITLE = ("cuelab vehicle motion: SI units (s, m/s², rad/s, m, rad, m/s); frame V at the "
          "driver's head, ISO 8855 z up; f includes gravity (f_z = +9.81 at rest)")
_SECTION_LINE = re.compile(r"section\s+(\d+)\s*:\s*(.*)")

MAX_SECTION_ID = 999
"""Largest rated-section id a drive may name (the thesis' courses have 7 to 12)."""
MAX_DURATION_S = 4 * 3600.0
"""Longest drive a CSV may hold [s] (a study's drives last minutes; 4 h is 1.44 million
samples at 100 Hz)."""


def export_csv(motion: VehicleMotion, path: str | Path, notes: Sequence[str] = ()) -> Path:
    """Write ``motion`` in the recorded-drive CSV format (module docstring).

    Parameters
    ----------
    motion : VehicleMotion
        The drive.
    path : str or Path
        Output file (parent folders are created).
    notes : sequence of str
        Extra header lines, e.g. the source and licence of recorded data.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = [_TITLE, f"name: {motion.name}"]
    header += [f"section {i}: {name}" for i, name in enumerate(motion.section_names, start=1)]
    header += [f"note: {note}" for note in notes]
    table = pd.DataFrame(
        np.column_stack([motion.t, motion.f, motion.omega, motion.p, motion.heading,
                         motion.speed, motion.s]),
        columns=COLUMNS[:-1],
    )
    table["section"] = motion.section
    with open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write("".join(f"# {line}\n" for line in header))
        table.to_csv(handle, index=False, lineterminator="\n")
    return path


def _header(path: Path) -> tuple[list[str], int]:
    """Return the ``#`` lines at the top of ``path`` (without ``#``) and their count."""
    lines = []
    try:
        with open(path, encoding="utf-8-sig") as handle:  # a spreadsheet's byte-order mark
            for line in handle:
                if not line.startswith("#"):
                    break
                lines.append(line[1:].strip())
    except FileNotFoundError:
        raise ManoeuvreError(f"{path}: no such file") from None
    except UnicodeDecodeError as error:
        raise ManoeuvreError(f"{path}: expected a UTF-8 text file ({error.reason})") from None
    return lines, len(lines)


def read_numeric_csv(path: str | Path, required: Sequence[str],
                     allowed: Sequence[str] | None = None) -> tuple[pd.DataFrame, list[str]]:
    """Read a CSV of numbers with one-line errors naming file, line and column.

    Parameters
    ----------
    path : str or Path
        The file; leading ``#`` lines are returned as the header.
    required : sequence of str
        Columns that must be present; only these are converted and returned.
    allowed : sequence of str, optional
        If given, any other column is an error.

    Returns
    -------
    (pandas.DataFrame, list of str)
        The required columns as float, and the header lines.
    """
    path = Path(path)
    header, skip = _header(path)
    try:
        raw = pd.read_csv(path, skiprows=skip, dtype=str, keep_default_na=False,
                          encoding="utf-8-sig")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        message = str(error).replace("\n", " ")
        raise ManoeuvreError(f"{path}: not a readable CSV table ({message})") from None
    found = list(raw.columns)
    missing = [c for c in required if c not in found]
    if missing:
        raise ManoeuvreError(
            f"{path} line {skip + 1}: missing column {missing[0]!r} "
            f"(expected columns {','.join(required)}; found {','.join(map(str, found))})"
        )
    unknown = [c for c in found if allowed is not None and c not in allowed]
    if unknown:
        raise ManoeuvreError(
            f"{path} line {skip + 1}: unexpected column {unknown[0]!r} "
            f"(expected columns {','.join(allowed)})"
        )
    if len(raw) < 2:
        raise ManoeuvreError(f"{path}: expected at least 2 data rows, found {len(raw)}")
    values = pd.DataFrame(index=raw.index)
    for column in required:
        text = raw[column].str.strip()
        numbers = pd.to_numeric(text, errors="coerce")
        bad = ~np.isfinite(numbers.to_numpy(dtype=float))
        if bad.any():
            row = int(np.argmax(bad))
            raise ManoeuvreError(
                f"{path} line {skip + 2 + row}, column {column!r}: expected a finite number, "
                f"found {raw[column].iloc[row]!r}"
            )
        values[column] = numbers.astype(float)
    return values, header


def resample_uniform(t: np.ndarray, values: np.ndarray, dt: float = SAMPLE_TIME,
                     hold: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``values`` (N, ...) given at increasing times ``t`` to the grid ``t0 + k dt``.

    Linear interpolation, or the previous sample's value if ``hold``. The grid ends at the
    last sample not after ``t[-1]``.
    """
    t = np.asarray(t, dtype=float)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1) * dt
    values = np.asarray(values)
    if hold:
        index = np.clip(np.searchsorted(t, grid + 1e-9 * dt, side="right") - 1, 0, t.size - 1)
        return grid, values[index]
    flat = values.reshape(t.size, -1)
    out = np.column_stack([np.interp(grid, t, column) for column in flat.T])
    return grid, out.reshape((grid.size, *values.shape[1:]))


def _section_names(header: list[str], largest: int, path: Path) -> tuple[tuple[str, ...], str]:
    names: dict[int, str] = {}
    name = path.stem
    for number, line in enumerate(header, start=1):
        if line.startswith("name:"):
            name = line.removeprefix("name:").strip() or name
        match = _SECTION_LINE.fullmatch(line)
        if match:
            if int(match.group(1)) > MAX_SECTION_ID:
                raise ManoeuvreError(f"{path} line {number}: section name: expected an id <= "
                                     f"{MAX_SECTION_ID}, found {match.group(1)}")
            names[int(match.group(1))] = match.group(2).strip()
    count = max([largest, *names])
    return tuple(names.get(i, f"section {i}") for i in range(1, count + 1)), name


def import_csv(path: str | Path, dt: float = SAMPLE_TIME) -> VehicleMotion:
    """Read a recorded drive in the CSV format of :func:`export_csv` (module docstring).

    Raises
    ------
    ManoeuvreError
        One line naming the file, the line and column, what was expected and found.
    """
    path = Path(path)
    table, header = read_numeric_csv(path, COLUMNS, allowed=COLUMNS)
    skip = len(header)
    t = table["t"].to_numpy()
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 1
        raise ManoeuvreError(
            f"{path} line {skip + 2 + row}, column 't': expected increasing times, found "
            f"{float(t[row])!r} after {float(t[row - 1])!r}"
        )
    section = table["section"].to_numpy()
    bad = (section < 0) | (section != np.round(section))
    if bad.any():
        row = int(np.argmax(bad))
        raise ManoeuvreError(
            f"{path} line {skip + 2 + row}, column 'section': expected an integer >= 0, "
            f"found {float(section[row]):g}"
        )
    if section.max() > MAX_SECTION_ID:
        row = int(np.argmax(section > MAX_SECTION_ID))
        raise ManoeuvreError(
            f"{path} line {skip + 2 + row}, column 'section': expected an id <= "
            f"{MAX_SECTION_ID}, found {float(section[row]):g}"
        )
    if t[-1] - t[0] > MAX_DURATION_S:
        raise ManoeuvreError(
            f"{path} line {skip + 1 + t.size}, column 't': expected a drive of at most "
            f"{MAX_DURATION_S:g} s, found {float(t[-1] - t[0]):g} s from the first time"
        )
    s = table["s"].to_numpy()
    if np.any(np.diff(s) < 0):
        row = int(np.argmax(np.diff(s) < 0)) + 1
        raise ManoeuvreError(
            f"{path} line {skip + 2 + row}, column 's': expected a non-decreasing road station, "
            f"found {float(s[row])!r} after {float(s[row - 1])!r}"
        )
    data = table[list(COLUMNS[:-1])].to_numpy()
    data[:, COLUMNS.index("heading")] = np.unwrap(data[:, COLUMNS.index("heading")])
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:
        _, section = resample_uniform(t, section, dt, hold=True)
        t, data = resample_uniform(t, data, dt)
    names, name = _section_names(header, int(section.max()), path)
    return VehicleMotion(
        t=t, f=data[:, 1:4], omega=data[:, 4:7], p=data[:, 7:10], heading=data[:, 10],
        speed=data[:, 11], s=data[:, 12], section=section.astype(np.int64), name=name,
        section_names=names,
    )
