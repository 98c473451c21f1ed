"""The sweep specification: which MCA, which drives, which parameters (a TOML file).

Example (``protocols/mca/sweeps/`` has the shipped ones)::

    mca = "mpc"                # MCA kind
    simulator = "dim"          # simulator definition
    drives = "tuning"          # a set of protocols/mca/evaluation.toml, or a list of drives
    search = "grid"            # "grid": every combination; "random": `samples` draws

    [params]                   # fixed for every point
    weights = "d3-tuned"

    [grid]                     # search = "grid": parameter → values
    "Q.omega_x" = [1.0, 10.0]

    [random]                   # search = "random"
    samples = 16
    seed = 1
    [random.ranges]            # parameter → {low, high, log}; log-uniform where log = true
    "R.hexapod_phi" = { low = 0.01, high = 1.0, log = true }

A point is one set of parameters; each point runs on every drive. Parameter values are
passed to the MCA as strings (``--param NAME=VALUE``); numbers drawn at random are rounded
to 4 significant digits, so that a point can be typed again.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mca_runtime.cue_targets import load_evaluation
from mca_runtime.exceptions import McaConfigError

__all__ = ["SEARCHES", "SweepSpec", "load_spec"]

SEARCHES = ("grid", "random")
_KEYS = {"mca", "simulator", "drives", "search", "params", "grid", "random", "description"}


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep specification.

    Attributes
    ----------
    path : Path
        The file.
    mca : str
        MCA kind.
    simulator : str
        Simulator definition (name or file).
    drives : tuple of str
        Manoeuvre names.
    points : tuple of dict
        Parameters of every point (name → string value), fixed ones included.
    swept : tuple of str
        Names of the parameters that vary between points.
    """

    path: Path
    mca: str
    simulator: str
    drives: tuple[str, ...]
    points: tuple[dict[str, str], ...]
    swept: tuple[str, ...]


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, list):
        return ",".join(_text(v) for v in value)
    return str(value)


def _grid(path: Path, grid: object) -> list[dict[str, str]]:
    if not isinstance(grid, dict) or not grid:
        raise McaConfigError(f"{path}: grid: expected a table parameter → list of values")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise McaConfigError(f"{path}: grid.{name}: expected a non-empty list of values, "
                                 f"got {values!r}")
    names = list(grid)
    return [dict(zip(names, map(_text, combo), strict=True))
            for combo in itertools.product(*grid.values())]


def _draw(path: Path, random: object) -> list[dict[str, str]]:
    if not isinstance(random, dict):
        raise McaConfigError(f"{path}: random: expected a table with samples, seed, ranges")
    samples, seed, ranges = random.get("samples"), random.get("seed", 0), random.get("ranges")
    if not isinstance(samples, int) or samples < 1:
        raise McaConfigError(f"{path}: random.samples: expected an integer >= 1, got {samples!r}")
    if not isinstance(ranges, dict) or not ranges:
        raise McaConfigError(f"{path}: random.ranges: expected a table parameter → "
                             "{low, high, log}")
    generator = np.random.default_rng(seed)
    columns = {}
    for name, spec in ranges.items():
        low, high = (spec.get(k) if isinstance(spec, dict) else None for k in ("low", "high"))
        log = spec.get("log", False) if isinstance(spec, dict) else False
        if not (isinstance(low, int | float) and isinstance(high, int | float) and low < high
                and (not log or low > 0)):
            raise McaConfigError(f"{path}: random.ranges.{name}: expected low < high (> 0 "
                                 f"with log = true), got {spec!r}")
        draws = (np.exp(generator.uniform(math.log(low), math.log(high), samples)) if log
                 else generator.uniform(low, high, samples))
        columns[name] = [f"{value:.4g}" for value in draws]
    return [{name: columns[name][k] for name in columns} for k in range(samples)]


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep specification.

    Raises
    ------
    McaConfigError
        The file cannot be read, a key is unknown, or a value is malformed (names it).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise McaConfigError(f"{path}: cannot read the sweep spec: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise McaConfigError(f"{path}: invalid TOML: {error}") from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise McaConfigError(f"{path}: unknown key(s) {', '.join(unknown)}; expected "
                             f"{', '.join(sorted(_KEYS))}")
    mca = data.get("mca")
    if not isinstance(mca, str):
        raise McaConfigError(f"{path}: mca: expected an MCA kind (mpc, opt, filt, ...)")
    search = data.get("search", "grid")
    if search not in SEARCHES:
        raise McaConfigError(f"{path}: search: expected one of {', '.join(SEARCHES)}, "
                             f"got {search!r}")
    drives = data.get("drives", "tuning")
    if isinstance(drives, str):
        drives = list(load_evaluation().drives(drives))
    if not isinstance(drives, list) or not drives or not all(isinstance(d, str) for d in drives):
        raise McaConfigError(f"{path}: drives: expected a set name or a list of manoeuvres")
    fixed = {k: _text(v) for k, v in data.get("params", {}).items()}
    varied = _grid(path, data.get("grid")) if search == "grid" else _draw(path, data.get("random"))
    clash = sorted(set(fixed) & set(varied[0]))
    if clash:
        raise McaConfigError(f"{path}: {', '.join(clash)} both fixed (params) and swept")
    return SweepSpec(
        path=path, mca=mca, simulator=str(data.get("simulator", "dim")), drives=tuple(drives),
        points=tuple({**fixed, **point} for point in varied), swept=tuple(varied[0]),
    )
