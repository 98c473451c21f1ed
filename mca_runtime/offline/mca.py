"""MCA_OFF (thesis ch. 4): the full-horizon optimal trajectory, solved offline, played back.

The factory :func:`make_offline_mca` solves the optimal control problem of eq. 4.6 for the
whole pre-recorded manoeuvre (:mod:`mca_runtime.offline.ocp`, :mod:`mca_runtime.offline.ipm`),
checks the result with the nonlinear inverse kinematics (:func:`~mca_runtime.simulator.workspace.
check_workspace`: every DoF and actuator limit at every 100 Hz sample), and returns an
:class:`OfflineMca` whose :meth:`~OfflineMca.step` plays the trajectory back one sample per
cycle. The solver's convergence shows in ``/mca/diagnostics`` (whose extra fields are
scalars): the first step carries the summary (status, iterations, objective, solve time,
weights, margin, cache), and step ``k`` for ``k = 0 ... iterations`` carries iteration
``k``'s record: ``iteration`` = k and ``iteration_objective``, ``iteration_violation``,
``iteration_stationarity``, ``iteration_gap``, ``iteration_mu``, ``iteration_step``,
``iteration_elapsed``.

Solutions are cached by content: the SHA-256 of the simulator definition, the reference
signals, the weights and the solver settings names a file in the cache folder
(``cache_dir`` parameter, else ``$CUELAB_CACHE_DIR``, else ``$XDG_CACHE_HOME/cuelab`` or
``~/.cache/cuelab``, sub-folder ``mca-off``), so a study that plays the same manoeuvre
repeatedly solves it once.

Parameters (``--param key=value``, protocol ``params``):

``preset``          weights of ``protocols/mca/offline-weights.toml``: ``D.4`` (default, the
                    weights of ch. 4), ``D.5`` (ch. 7), ``D.6`` (ch. 8's reference)
``tolerance``       relative optimality tolerance of the solver (default 1e-6)
``max_iterations``  iteration limit (default 150)
``margin``          fraction of every limit kept free (default 0.001)
``cache``           ``true``/``false`` (default true)
``cache_dir``       folder of the cache
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mca_runtime.exceptions import McaConfigError, McaRuntimeError
from mca_runtime.mca import McaStep, json_ready, protocol_file_sha256
from mca_runtime.motion import SAMPLE_TIME, SimCommand, SimMotion, VehicleMotion, VehicleSample
from mca_runtime.offline.ipm import IpmSettings, IterationRecord, solve_ipm
from mca_runtime.offline.ocp import (
    DEFAULT_WEIGHTS,
    WEIGHTS_FILE,
    OfflineWeights,
    load_offline_weights,
    offline_problem,
)
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.workspace import check_workspace

__all__ = [
    "OfflineMca",
    "OfflineMcaConfig",
    "OfflineSolution",
    "make_offline_mca",
    "parse_offline_params",
    "solve_offline",
    "vehicle_reference",
]

SOLVER_VERSION = "banded-ipm-1"
"""Part of every cache key: change it when the solver's result would change."""
_MARGIN_RETRIES = 2  # re-solves with a 10× larger margin if the check finds a violation


@dataclass(frozen=True)
class OfflineMcaConfig:
    """Settings of MCA_OFF (module docstring lists them as parameters).

    Attributes
    ----------
    preset : str
        Weights preset (Tables D.4-D.6).
    tolerance : float
        Relative optimality tolerance.
    max_iterations : int
        Solver iteration limit.
    margin : float
        Fraction of every DoF and actuator limit kept free.
    cache : bool
        Whether solutions are read from and written to the cache.
    cache_dir : pathlib.Path or None
        Cache folder (None: the default of the module docstring).
    """

    preset: str = DEFAULT_WEIGHTS
    tolerance: float = 1e-6
    max_iterations: int = 150
    margin: float = 1e-3
    cache: bool = True
    cache_dir: Path | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.tolerance < 1.0:
            raise McaConfigError(
                f"MCA off parameter 'tolerance': expected 0 < tolerance < 1, got {self.tolerance}"
            )
        if self.max_iterations < 1:
            raise McaConfigError(
                f"MCA off parameter 'max_iterations': expected >= 1, got {self.max_iterations}"
            )
        if not 0.0 <= self.margin < 0.5:
            raise McaConfigError(
                f"MCA off parameter 'margin': expected 0 <= margin < 0.5, got {self.margin}"
            )


_PARAMS = ("preset", "tolerance", "max_iterations", "margin", "cache", "cache_dir")


def _parse(name: str, text: str, kind):
    try:
        if kind is bool:
            lowered = text.strip().lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(text)
            return lowered in ("true", "1", "yes", "on")
        value = kind(text)
    except ValueError:
        expected = {int: "an integer", float: "a number", bool: "true or false"}[kind]
        raise McaConfigError(
            f"MCA off parameter {name!r}: expected {expected}, got {text!r}"
        ) from None
    if kind is float and not math.isfinite(value):
        raise McaConfigError(f"MCA off parameter {name!r}: expected a finite number, got {text!r}")
    return value


def parse_offline_params(params: Mapping[str, str]) -> OfflineMcaConfig:
    """Build the configuration from string parameters (unknown names are refused).

    Raises
    ------
    McaConfigError
        Naming the parameter, what was expected and what was found.
    """
    unknown = sorted(set(params) - set(_PARAMS))
    if unknown:
        raise McaConfigError(
            f"MCA off: unknown parameter {unknown[0]!r} (known: {', '.join(_PARAMS)})"
        )
    kinds = {"tolerance": float, "max_iterations": int, "margin": float, "cache": bool}
    values: dict[str, object] = {}
    for name, text in params.items():
        if name in kinds:
            values[name] = _parse(name, text, kinds[name])
        elif name == "cache_dir":
            values[name] = Path(text)
        else:
            values[name] = text
    return OfflineMcaConfig(**values)


@dataclass(frozen=True, eq=False)
class OfflineSolution:
    """A solved (or cached) MCA_OFF trajectory.

    Attributes
    ----------
    motion : SimMotion
        The 9-DoF trajectory at 100 Hz, time axis of the reference.
    objective : float
        J of eq. 4.6.
    status : str
        Solver status (``converged`` / ``max_iterations``).
    history : tuple of IterationRecord
        Convergence history.
    solve_time : float
        Wall time of the solve [s] (of the original solve, for a cached solution).
    weights : str
        Weights preset.
    margin : float
        Margin used (larger than asked for if a re-solve was needed).
    cached : bool
        Read from the cache.
    key : str
        Content hash (cache key).
    """

    motion: SimMotion
    objective: float
    status: str
    history: tuple[IterationRecord, ...]
    solve_time: float
    weights: str
    margin: float
    cached: bool
    key: str

    def summary(self) -> dict[str, object]:
        """Describe the solve in scalar fields (the first step's ``/mca/diagnostics``)."""
        return {
            "solver": SOLVER_VERSION,
            "status": self.status,
            "iterations": len(self.history) - 1,
            "objective": self.objective,
            "solve_time_s": self.solve_time,
            "weights": self.weights,
            "margin": self.margin,
            "cached": self.cached,
            "key": self.key,
        }


def vehicle_reference(vehicle: VehicleMotion) -> np.ndarray:
    """``y_V = [f; ω]`` of a manoeuvre (eq. 4.1), shape (N, 6) [m/s², rad/s]."""
    return np.column_stack([vehicle.f, vehicle.omega])


def _cache_folder(config: OfflineMcaConfig) -> Path:
    if config.cache_dir is not None:
        return Path(config.cache_dir)
    root = os.environ.get("CUELAB_CACHE_DIR")
    if root:
        return Path(root) / "mca-off"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cuelab" / "mca-off"


def _key(definition: SimulatorDefinition, reference: np.ndarray, weights: OfflineWeights,
         config: OfflineMcaConfig) -> str:
    digest = hashlib.sha256()
    digest.update(SOLVER_VERSION.encode())
    digest.update(definition.sha256.encode())
    digest.update(np.ascontiguousarray(reference, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(weights.q, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(weights.r, dtype="<f8").tobytes())
    digest.update(repr((config.tolerance, config.max_iterations, config.margin)).encode())
    return digest.hexdigest()


def _read_cache(path: Path, t: np.ndarray) -> OfflineSolution | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            motion = SimMotion(t=t, pos=data["pos"], vel=data["vel"], acc=data["acc"])
    except (OSError, ValueError, KeyError):
        return None  # unreadable or from another layout: solve again (and overwrite)
    history = tuple(IterationRecord(**record) for record in meta["history"])
    return OfflineSolution(motion, meta["objective"], meta["status"], history,
                           meta["solve_time_s"], meta["weights"], meta["margin"], True,
                           meta["key"])


def _write_cache(path: Path, solution: OfflineSolution) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = json.dumps({**solution.summary(), "cached": False,
                       "history": [asdict(record) for record in solution.history]})
    handle, temporary = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            np.savez(stream, pos=solution.motion.pos, vel=solution.motion.vel,
                     acc=solution.motion.acc, meta=np.array(meta))
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def _progress_printer(label: str, tolerance: float):
    """Return a bar of the solve's progress in % with an ETA, and its update function.

    An interior-point solve's iteration count is not known in advance; its duality measure
    falls from the first iterate's to ``tolerance`` roughly geometrically, so the share of
    that fall on a log scale, ``log(gap₀/gap) / log(gap₀/tolerance)``, is the progress.
    """
    from tqdm import tqdm

    bar = tqdm(desc=label, total=100, unit="%", file=sys.stderr, leave=True,
               bar_format="{l_bar}{bar}| {n:.0f}/100 % [{elapsed}<{remaining}] {postfix}")
    first: list[float] = []

    def show(record: IterationRecord) -> None:
        gap = max(record.gap, tolerance)
        if not first:
            first.append(max(gap, tolerance * 10))
        span = math.log(first[0] / tolerance)
        done = 100.0 * min(1.0, math.log(first[0] / gap) / span) if span > 0 else 100.0
        bar.update(max(0.0, done - bar.n))
        bar.set_postfix_str(
            f"it {record.iteration} J={record.objective:.6g} viol={record.violation:.1e} "
            f"gap={record.gap:.1e}"
        )

    return show, bar


def solve_offline(
    definition: SimulatorDefinition,
    reference: np.ndarray,
    t: np.ndarray,
    config: OfflineMcaConfig | None = None,
    label: str = "MCA off",
    progress: bool = True,
) -> OfflineSolution:
    """Solve (or load from the cache) MCA_OFF for the reference ``y_V`` (N, 6).

    Parameters
    ----------
    definition : SimulatorDefinition
    reference : numpy.ndarray
        Shape (N, 6): ``[f; ω]`` per 100 Hz sample [m/s², rad/s].
    t : numpy.ndarray
        Shape (N,): its sample times [s].
    config : OfflineMcaConfig, optional
    label : str
        Progress bar label.
    progress : bool
        Show a progress bar with the convergence numbers on stderr.

    Raises
    ------
    McaRuntimeError
        If the solved trajectory violates a limit even after re-solving with larger margins.
    """
    config = config or OfflineMcaConfig()
    weights = load_offline_weights(config.preset)
    key = _key(definition, reference, weights, config)
    path = _cache_folder(config) / f"{key}.npz"
    if config.cache and path.is_file():
        cached = _read_cache(path, t)
        if cached is not None and cached.motion.n == len(t):
            return cached
    margin = config.margin
    for attempt in range(_MARGIN_RETRIES + 1):
        problem = offline_problem(definition, reference, weights, margin, SAMPLE_TIME)
        show, bar = _progress_printer(label, config.tolerance) if progress else (None, None)
        try:
            result = solve_ipm(problem, IpmSettings(config.tolerance, config.max_iterations),
                               show)
        finally:
            if bar is not None:
                bar.close()
        motion = SimMotion(t=t, pos=result.pos, vel=result.vel, acc=result.acc)
        check = check_workspace(definition, motion.pos, motion.vel, motion.acc)
        if check.all_in_limits:
            break
        if attempt == _MARGIN_RETRIES:
            raise McaRuntimeError(
                f"MCA off: the solved trajectory violates a limit even with margin {margin}: "
                f"{check.first_violation}"
            )
        margin = max(10.0 * margin, 1e-4)
    solution = OfflineSolution(motion, result.objective, result.status, result.history,
                               result.history[-1].elapsed, weights.name, margin, False, key)
    if config.cache:
        _write_cache(path, solution)
    return solution


class OfflineMca:
    """Plays back a solved MCA_OFF trajectory, one sample per 10 ms cycle.

    The sample of the trajectory nearest to ``sample.t`` (on the reference's time axis) is
    commanded; before the first sample the neutral pose, after the last one the final pose
    at rest (the trajectory ends at rest).

    Parameters
    ----------
    solution : OfflineSolution
    config : OfflineMcaConfig
        What it was solved with (provenance).
    weights : OfflineWeights
        The weights of eq. 4.6 it was solved with (provenance).
    """

    kind = "off"

    def __init__(self, solution: OfflineSolution, config: OfflineMcaConfig,
                 weights: OfflineWeights) -> None:
        self.solution, self.config, self.weights = solution, config, weights
        self._t0 = float(solution.motion.t[0])
        self._first = True

    def resolved_config(self) -> dict[str, object]:
        """Preset, the weights of eq. 4.6, solver settings, the solution and the file sha256."""
        return {
            "kind": self.kind, "preset": self.config.preset,
            "weights": {"q": self.weights.q.tolist(), "r": self.weights.r.tolist()},
            "solver": {"name": "interior point (mca_runtime.offline.ipm)",
                       **json_ready(self.config)},
            "solution": {"status": self.solution.status, "objective": self.solution.objective,
                         "margin": self.solution.margin, "key": self.solution.key},
            "files": {WEIGHTS_FILE: protocol_file_sha256("mca", WEIGHTS_FILE)},
        }

    def reset(self) -> None:
        """Back to the first sample (the summary is reported again on the next step)."""
        self._first = True

    def step(self, sample: VehicleSample) -> McaStep:
        """Command of the sample nearest to ``sample.t``."""
        motion = self.solution.motion
        index = round((sample.t - self._t0) / motion.dt)
        k = min(max(index, 0), motion.n - 1)
        if index < 0:
            zeros = np.zeros(9)
            command = SimCommand(sample.t, zeros, zeros.copy(), zeros.copy())
        elif index >= motion.n:
            zeros = np.zeros(9)
            command = SimCommand(sample.t, motion.pos[k].copy(), zeros, zeros.copy())
        else:
            command = SimCommand(sample.t, motion.pos[k].copy(), motion.vel[k].copy(),
                                 motion.acc[k].copy())
        diagnostics: dict[str, object] = {"index": index}
        if self._first:
            diagnostics.update(self.solution.summary())
            self._first = False
        if 0 <= index < len(self.solution.history):
            record = asdict(self.solution.history[index])
            diagnostics["iteration"] = record.pop("iteration")
            diagnostics.update({f"iteration_{key}": value for key, value in record.items()})
        return McaStep(command, diagnostics)


def make_offline_mca(
    definition: SimulatorDefinition,
    params: Mapping[str, str],
    manoeuvre: VehicleMotion | None = None,
) -> OfflineMca:
    """Build MCA_OFF for a manoeuvre: the factory of the ``off`` kind (``MCA_FACTORIES``).

    Raises
    ------
    McaConfigError
        Without a manoeuvre (MCA_OFF needs the whole drive in advance), for a sample time
        other than :data:`~mca_runtime.motion.SAMPLE_TIME`, or for a bad parameter.
    """
    config = parse_offline_params(params)
    if manoeuvre is None:
        raise McaConfigError(
            "MCA off needs the pre-recorded manoeuvre (it optimises over the whole drive); "
            "none was given"
        )
    if abs(manoeuvre.dt - SAMPLE_TIME) > 1e-9:
        raise McaConfigError(
            f"manoeuvre {manoeuvre.name!r}: MCA off runs at {SAMPLE_TIME} s, "
            f"the manoeuvre is sampled at {manoeuvre.dt} s"
        )
    solution = solve_offline(definition, vehicle_reference(manoeuvre), manoeuvre.t, config,
                             label=f"MCA off ({manoeuvre.name})")
    return OfflineMca(solution, config, load_offline_weights(config.preset))


def check_offline_params(definition: SimulatorDefinition, params: Mapping[str, str]) -> None:
    """Check MCA_OFF's parameters without solving (:data:`mca_runtime.mca.MCA_CHECKS`)."""
    parse_offline_params(params)
