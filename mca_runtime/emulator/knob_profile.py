"""A scripted knob for dry runs: the raw knob value the emulated driving simulation forwards.

A profile is a CSV file of ``t,raw`` points (``#`` comment lines allowed): trial time [s]
since the start of the drive, non-decreasing, and the raw device value [device units]. The
value at a vehicle state's time is interpolated linearly between the points and held before
the first and after the last. ``cuelab sim emulate --knob-profile NAME_OR_FILE`` forwards it
with every vehicle state (``knob_raw``, docs/bridge-udp.md), so that a session without a knob
(``session run`` without ``--knob``) records a plausible continuous rating. The shipped
profile ``dry-run`` (``protocols/knob/dry-run.csv``) is made by hand, not measured.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

import protocols
from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import VehicleSample

__all__ = ["load_knob_profile"]


def load_knob_profile(name_or_path: str | Path) -> Callable[[VehicleSample], float]:
    """Return ``knob(sample) -> raw`` of a profile (a shipped name or a CSV file).

    Raises
    ------
    McaConfigError
        The file is missing or a line is not ``t,raw`` with finite numbers and
        non-decreasing ``t`` (the message names the file and line).
    """
    path = Path(name_or_path)
    if not path.is_file():
        try:
            path = protocols.data_path("knob", f"{name_or_path}.csv")
        except FileNotFoundError as error:
            raise McaConfigError(f"knob profile {name_or_path!r}: expected a CSV file or a "
                                 f"shipped profile ({error})") from None
    times, values = [], []
    with open(path, newline="", encoding="utf-8-sig") as stream:
        rows = csv.reader(line for line in stream if not line.lstrip().startswith("#"))
        header = next(rows, None)
        if header != ["t", "raw"]:
            raise McaConfigError(f"{path}: knob profile: expected the header t,raw, found "
                                 f"{','.join(header or [])!r}")
        for line, row in enumerate(rows, start=2):
            try:
                t, raw = (float(x) for x in row)
            except ValueError:
                raise McaConfigError(f"{path}: data row {line - 1}: expected t,raw (two "
                                     f"numbers), found {','.join(row)!r}") from None
            if not (math.isfinite(t) and math.isfinite(raw)) or (times and t < times[-1]):
                raise McaConfigError(f"{path}: data row {line - 1}: expected finite values and "
                                     f"t ≥ {times[-1] if times else 0:g} s, found t={t:g}, "
                                     f"raw={raw:g}")
            times.append(t)
            values.append(raw)
    if not times:
        raise McaConfigError(f"{path}: knob profile: expected at least one t,raw row, found none")
    t_points, raw_points = np.array(times), np.array(values)
    return lambda sample: float(np.interp(sample.t, t_points, raw_points))
