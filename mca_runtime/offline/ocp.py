"""MCA_OFF's optimal control problem over a whole manoeuvre (thesis ch. 4, eq. 4.1-4.9).

**Problem (eq. 4.6).** Over the N samples of the manoeuvre at 100 Hz,

    min  J = Σ_i ||y_S[i] - y_V[i]||²_Q + ||o_S[i]||²_R

with ``y_V = [f; ω]`` the vehicle's specific force and angular velocity at the driver's head
(eq. 4.1), ``y_S`` the simulator's at the CRP from the full kinematics (eq. 2.10, 2.17 —
:func:`~mca_runtime.simulator.kinematics.cues_terms`), ``o_S[i]`` the positions, velocities and
accelerations of the nine DoFs (eq. 4.7; the angular accelerations, not among the thesis'
parameters, carry zero weight), subject at every sample to the DoF limits of Table 2.2 and
the nonlinear actuator limits on stroke, velocity and acceleration (eq. 4.2-4.5 —
:func:`~mca_runtime.simulator.actuators.actuator_terms`), each reduced by a relative ``margin``.

**Time discretisation (replaces eq. 4.8-4.9).** The explicit Euler relations of eq. 4.8
make position, velocity and acceleration mutually inconsistent by O(T²). cuelab's command
convention (every MCA, the supervision, the recordings) is instead the exact one of a
trajectory whose acceleration is constant on each sample interval::

    v[i] = v[i-1] + T a[i],      p[i] = p[i-1] + T (v[i] + v[i-1]) / 2

(``a[i]`` acts on ``(t[i-1], t[i]]``). These trajectories are exactly the quadratic splines
with knots at the samples, so instead of carrying ``F_S[i] = 0`` (eq. 4.9) as equality
constraints, o_S is parameterised by the spline's B-spline coefficients ``c`` (nine per
knot), which satisfy them identically::

    p[i] = (c[i+1] + c[i+2]) / 2,   v[i] = (c[i+2] - c[i+1]) / T,
    a[i] = (c[i] - 2 c[i+1] + c[i+2]) / T²

Sample ``i`` depends on three consecutive coefficient blocks only, so every Hessian and
normal matrix of the problem is banded (27 × 27 blocks on the diagonal band). The
simulator starts at the neutral pose at rest (``p = v = a = 0`` at the first sample:
``c[0] = c[1] = c[2] = 0``) and ends at rest (``v = 0`` at the last sample:
``c[N+1] = c[N]``); the free variables ``z`` are ``c[3..N]``.

**Linearisation.** Values and exact Jacobians of the cues and actuator states w.r.t. each
sample's 27 DoF quantities come from the kinematics kernels evaluated on forward-mode dual
numbers (:mod:`mca_runtime.offline.forward_diff`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

import protocols
from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import CUE_CHANNELS, DOF_NAMES, N_DOF
from mca_runtime.offline.forward_diff import DUAL_MATH, jacobian, seed
from mca_runtime.simulator.actuators import actuator_terms
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.kinematics import cues_terms

__all__ = [
    "DEFAULT_WEIGHTS",
    "HEXAPOD_INPUTS",
    "TRIPOD_INPUTS",
    "Linearisation",
    "NormalMatrix",
    "OfflineProblem",
    "OfflineWeights",
    "coefficients",
    "cue_values",
    "free_gradient",
    "linearise",
    "load_offline_weights",
    "objective",
    "offline_problem",
    "preset_key",
    "quantities",
    "trajectory",
    "weight_presets",
]

"""The tracked channels ``y = [f; ω]`` at the CRP (eq. 4.1) [m/s², rad/s]."""

LEVELS = ("position", "velocity", "acceleration")
DEFAULT_WEIGHTS = "d4"
"""Preset of ``protocols/mca/offline-weights.toml`` used unless another is asked for: Table
D.4, the weights with which ch. 4 defines and evaluates MCA_OFF."""

WEIGHTS_FILE = "offline-weights.toml"
N_LEVEL = 3
N_STATE = N_LEVEL * N_DOF  # p, v, a of the nine DoFs at one sample
TRIPOD_INPUTS = (0, 1, 2, 9, 10, 11, 18, 19, 20)
"""Indices of the tripod's p, v, a among a sample's 27 DoF quantities."""
HEXAPOD_INPUTS = tuple(i for i in range(N_STATE) if i not in TRIPOD_INPUTS)


def _quantity_names(definition_labels: tuple[str, ...]) -> tuple[str, ...]:
    dofs = tuple(f"{name}.{level}" for level in LEVELS for name in DOF_NAMES)
    tripod, hexapod = definition_labels[:3], definition_labels[3:]
    actuators = tuple(
        f"{label}.{level}" for labels in (tripod, hexapod) for level in LEVELS for label in labels
    )
    return dofs + actuators


@dataclass(frozen=True, eq=False)
class OfflineWeights:
    """Weights of eq. 4.6 (one preset of ``offline-weights.toml``, Tables D.4-D.6).

    Attributes
    ----------
    name : str
        Preset name (``d5``).
    description : str
        Where the thesis uses it.
    q : numpy.ndarray
        Shape (6,): weights of the tracking error of :data:`CUE_CHANNELS` [1/(m/s²)², 1/(rad/s)²].
    r : numpy.ndarray
        Shape (3, 9): neutral-push weights of position, velocity and acceleration of each DoF
        (order ``DOF_NAMES``) [SI].
    """

    name: str
    description: str
    q: np.ndarray
    r: np.ndarray


def weight_presets(path: Path | None = None) -> dict[str, str]:
    """Preset names of the weights file → their descriptions."""
    data = _read_weights(path)
    return {name: str(table.get("description", "")) for name, table in data[1].items()}


def preset_key(name: str) -> str:
    """Normalise a preset name: ``"D.5"``, ``"table-d5"`` and ``"d5"`` all name ``d5``."""
    return name.strip().lower().removeprefix("table-").replace(".", "").replace(" ", "")


def _read_weights(path: Path | None) -> tuple[Path, dict]:
    source = Path(path) if path is not None else protocols.data_path("mca", WEIGHTS_FILE)
    try:
        with open(source, "rb") as handle:
            return source, tomllib.load(handle)
    except FileNotFoundError:
        raise McaConfigError(f"{source}: no such MCA_OFF weights file") from None
    except tomllib.TOMLDecodeError as error:
        raise McaConfigError(f"{source}: not valid TOML ({error})") from None


def _weight(source: Path, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
        raise McaConfigError(f"{source}: key {key!r}: expected a number >= 0, found {value!r}")
    return float(value)


def load_offline_weights(preset: str = DEFAULT_WEIGHTS, path: Path | None = None) -> OfflineWeights:
    """Load preset ``preset`` of the MCA_OFF weights file (default: the shipped one).

    Raises
    ------
    McaConfigError
        Unknown preset (the message lists the known ones), or a missing, unknown or
        negative weight (the message names the file and key).
    """
    source, data = _read_weights(path)
    key = preset_key(preset)
    if key not in data:
        known = ", ".join(sorted(data))
        raise McaConfigError(f"{source}: no weights preset {preset!r} (presets: {known})")
    table = data[key]
    preset = key
    q_table = table.get("q", {})
    r_table = table.get("r", {})
    for key, allowed, found in (("q", CUE_CHANNELS, q_table), ("r", DOF_NAMES, r_table)):
        if not isinstance(found, dict) or set(found) != set(allowed):
            keys = sorted(found) if isinstance(found, dict) else found
            raise McaConfigError(
                f"{source}: key '{preset}.{key}': expected the keys {', '.join(allowed)}, "
                f"found {keys}"
            )
    q = np.array([_weight(source, f"{preset}.q.{c}", q_table[c]) for c in CUE_CHANNELS])
    r = np.zeros((N_LEVEL, N_DOF))
    for j, name in enumerate(DOF_NAMES):
        entry = r_table[name]
        if not isinstance(entry, dict) or set(entry) != set(LEVELS):
            raise McaConfigError(
                f"{source}: key '{preset}.r.{name}': expected a table with "
                f"{', '.join(LEVELS)}, found {entry!r}"
            )
        for level, level_name in enumerate(LEVELS):
            r[level, j] = _weight(source, f"{preset}.r.{name}.{level_name}", entry[level_name])
    return OfflineWeights(preset, str(table.get("description", "")), q, r)


@dataclass(frozen=True, eq=False)
class OfflineProblem:
    """One instance of eq. 4.6 (build it with :func:`offline_problem`).

    Attributes
    ----------
    definition : SimulatorDefinition
    reference : numpy.ndarray
        Shape (N, 6): ``y_V`` per sample, order :data:`CUE_CHANNELS` [m/s², rad/s].
    weights : OfflineWeights
    margin : float
        Fraction of every limit kept free.
    dt : float
        Sample time T [s].
    lower, upper : numpy.ndarray
        Shape (54,): bounds of the 54 bounded quantities of a sample after the margin [SI]:
        DoF positions, velocities, accelerations (27), tripod actuator lengths, velocities,
        accelerations (9), hexapod leg lengths, velocities, accelerations (18)
        (:attr:`names`).
    """

    definition: SimulatorDefinition
    reference: np.ndarray
    weights: OfflineWeights
    margin: float
    dt: float
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n_samples(self) -> int:
        """N."""
        return int(self.reference.shape[0])

    @property
    def n_variables(self) -> int:
        """Number of free spline coefficients, ``9 (N - 2)``."""
        return N_DOF * (self.n_samples - 2)

    @cached_property
    def names(self) -> tuple[str, ...]:
        """Names of the 54 bounded quantities of a sample."""
        return _quantity_names(self.definition.actuator_labels)

    @cached_property
    def scale(self) -> np.ndarray:
        """Half-width of every bound, shape (54,): constraint margins are relative to it."""
        return 0.5 * (self.upper - self.lower)

    @cached_property
    def push_weights(self) -> np.ndarray:
        """R of eq. 4.6 as a vector over a sample's (p, v, a), shape (27,)."""
        return self.weights.r.reshape(-1)


def offline_problem(
    definition: SimulatorDefinition,
    reference: np.ndarray,
    weights: OfflineWeights,
    margin: float = 1e-3,
    dt: float = 0.01,
) -> OfflineProblem:
    """Set up eq. 4.6 for the reference ``y_V`` (N, 6) on the simulator ``definition``.

    Raises
    ------
    McaConfigError
        For fewer than 3 samples, non-finite reference values or a margin outside [0, 0.5).
    """
    reference = np.asarray(reference, dtype=float)
    if reference.ndim != 2 or reference.shape[1] != len(CUE_CHANNELS) or reference.shape[0] < 3:
        raise McaConfigError(
            f"MCA off: expected a reference of shape (N >= 3, 6), got {reference.shape}"
        )
    if not np.all(np.isfinite(reference)):
        raise McaConfigError("MCA off: the reference y_V contains non-finite values")
    if not 0.0 <= margin < 0.5:
        raise McaConfigError(
            f"MCA off parameter 'margin': expected 0 <= margin < 0.5, got {margin}"
        )
    keep = 1.0 - margin
    dof = definition.dof_limits
    dof_bound = keep * np.concatenate([dof.position, dof.velocity, dof.acceleration])
    bounds_low, bounds_high = [-dof_bound], [dof_bound]
    for mechanism in (definition.tripod, definition.hexapod):
        n = mechanism.n
        half = np.concatenate(
            [
                np.full(n, keep * mechanism.half_stroke),
                np.full(n, keep * mechanism.velocity_max),
                np.full(n, keep * mechanism.acceleration_max),
            ]
        )
        centre = np.concatenate([np.full(n, mechanism.mid_stroke), np.zeros(2 * n)])
        bounds_low.append(centre - half)
        bounds_high.append(centre + half)
    return OfflineProblem(
        definition,
        reference,
        weights,
        float(margin),
        float(dt),
        np.concatenate(bounds_low),
        np.concatenate(bounds_high),
    )


# --- the spline parameterisation --------------------------------------------------------------


def coefficients(z: np.ndarray, n_samples: int) -> np.ndarray:
    """B-spline coefficients ``c`` (N + 2, 9) of the free variables ``z`` (module docstring)."""
    c = np.zeros((n_samples + 2, N_DOF))
    c[3 : n_samples + 1] = np.reshape(z, (n_samples - 2, N_DOF))
    c[n_samples + 1] = c[n_samples]
    return c


def trajectory(z: np.ndarray, n_samples: int, dt: float) -> tuple[np.ndarray, ...]:
    """DoF positions, velocities, accelerations (N, 9) each of the free variables ``z``.

    The samples satisfy ``v[i] - v[i-1] = T a[i]`` and ``p[i] - p[i-1] = T (v[i] + v[i-1])/2``
    exactly (the module docstring's discretisation).
    """
    c = coefficients(z, n_samples)
    middle, last = c[1 : n_samples + 1], c[2 : n_samples + 2]
    return (
        0.5 * (middle + last),
        (last - middle) / dt,
        (c[:n_samples] - 2.0 * middle + last) / (dt * dt),
    )


def sample_weights(dt: float) -> np.ndarray:
    """Weights (3 levels, 3 blocks) of ``c[i]``, ``c[i+1]``, ``c[i+2]`` in sample ``i``."""
    return np.array(
        [[0.0, 0.5, 0.5], [0.0, -1.0 / dt, 1.0 / dt], [1.0 / dt**2, -2.0 / dt**2, 1.0 / dt**2]]
    )


def last_sample_weights(dt: float) -> np.ndarray:
    """:func:`sample_weights` of the last sample, with ``c[N+1] = c[N]`` folded in."""
    w = sample_weights(dt)
    w[:, 1] += w[:, 2]
    w[:, 2] = 0.0
    return w


_BLOCK = N_DOF
_FIXED_BLOCKS = 3  # c[0], c[1], c[2]: the neutral pose at rest
BANDWIDTH = 3 * N_DOF - 1
"""Lower bandwidth of every normal matrix over the free variables (three blocks of nine)."""


def free_gradient(problem: OfflineProblem, per_sample: np.ndarray) -> np.ndarray:
    """Map per-sample gradients w.r.t. (p, v, a) (N, 27) to the free variables ``z``."""
    n, dt = problem.n_samples, problem.dt
    g = per_sample.reshape(n, N_LEVEL, N_DOF)
    w, w_last = sample_weights(dt), last_sample_weights(dt)
    per_block = np.einsum("lr,kld->krd", w, g)
    per_block[-1] = np.einsum("lr,ld->rd", w_last, g[-1])
    full = np.zeros((n + 2, N_DOF))
    for r in range(3):
        full[r : r + n] += per_block[:, r]
    return full[_FIXED_BLOCKS : n + 1].reshape(-1)


def _level_to_block(weights: np.ndarray) -> np.ndarray:
    """``K`` (27, 27) with ``states = K @ blocks``: ``W ⊗ I₉`` of one sample's weights."""
    return np.kron(weights, np.eye(N_DOF))


class NormalMatrix:
    """Accumulates ``H = Σ_i B_iᵀ M_i B_i`` over the free variables, a chunk of samples at a time.

    ``B_i`` maps the free variables to sample ``i``'s (p, v, a); ``M_i`` (27 × 27, symmetric)
    is given w.r.t. those. Every sample touches three consecutive coefficient blocks, so ``H``
    is banded with lower bandwidth :data:`BANDWIDTH`, accumulated directly in LAPACK lower
    band storage. Chunks keep the per-sample matrices small (the whole manoeuvre's would
    take 175 MB).

    Parameters
    ----------
    problem : OfflineProblem
    order : numpy.ndarray, optional
        Shape (27,): the (p, v, a) index of each row/column of the ``M_i`` given to
        :meth:`add` (default: p, v, a in ``DOF_NAMES`` order).
    """

    def __init__(self, problem: OfflineProblem, order: np.ndarray | None = None) -> None:
        rows = slice(None) if order is None else order
        self._n = problem.n_samples
        self._k = _level_to_block(sample_weights(problem.dt))[rows]
        self._k_last = _level_to_block(last_sample_weights(problem.dt))[rows]
        # band[d, j, e] = H[9 j + e + d, 9 j + e]: column block j, column e within it
        self._band = np.zeros((BANDWIDTH + 1, self._n + 2, N_DOF))

    def add(self, start: int, per_sample: np.ndarray) -> None:
        """Add ``B_iᵀ M_i B_i`` of the samples from ``start`` on (``per_sample``: m × 27 × 27)."""
        m = per_sample.shape[0]
        # K_iᵀ M_i K_i as two matrix products (M_i symmetric: (M K)ᵀ K)
        x = (per_sample.reshape(-1, N_STATE) @ self._k).reshape(m, N_STATE, N_STATE)
        blocks = (x.transpose(0, 2, 1).reshape(-1, N_STATE) @ self._k).reshape(
            m, N_STATE, N_STATE
        )
        if start + m == self._n:
            blocks[-1] = self._k_last.T @ per_sample[-1] @ self._k_last
        blocks = blocks.reshape(m, 3, N_DOF, 3, N_DOF)
        for r in range(3):
            for s in range(r + 1):
                # block (r, s) of sample i: block row i + r, column block i + s
                d, row, e = _BLOCK_ENTRIES[r - s]
                self._band[d, start + s : start + s + m, e] += blocks[:, r, row, s, e].T

    def band(self) -> np.ndarray:
        """``H`` in LAPACK lower band storage, shape (:data:`BANDWIDTH` + 1, n_variables).

        ``ab[d, j] = H[j + d, j]`` (:func:`scipy.linalg.cholesky_banded` with
        ``lower=True``).
        """
        flat = self._band.reshape(BANDWIDTH + 1, -1)
        return flat[:, _BLOCK * _FIXED_BLOCKS : _BLOCK * (self._n + 1)]


def _block_entries() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """For a 9 × 9 block δ block rows below the diagonal: band offsets, rows, columns.

    Entry (row, e) of the block lies at band offset ``9 δ + row - e`` of its column; on the
    diagonal (δ = 0) only the lower triangle is stored.
    """
    row, e = np.meshgrid(np.arange(N_DOF), np.arange(N_DOF), indexing="ij")
    entries = []
    for tier in range(3):
        keep = (row >= e) if tier == 0 else np.full(row.shape, True)
        entries.append((_BLOCK * tier + row[keep] - e[keep], row[keep], e[keep]))
    return entries


_BLOCK_ENTRIES = _block_entries()


# --- evaluation -------------------------------------------------------------------------------


def quantities(problem: OfflineProblem, pos, vel, acc) -> np.ndarray:
    """Evaluate the 54 bounded quantities per sample (N, 54): DoF p, v, a, actuator states."""
    p, v, a = (list(np.moveaxis(x, -1, 0)) for x in (pos, vel, acc))
    states = actuator_terms(np, problem.definition, p, v, a)
    return np.column_stack([pos, vel, acc, *(np.stack(level, axis=-1) for level in states)])


def cue_values(problem: OfflineProblem, pos, vel, acc) -> np.ndarray:
    """``y_S`` per sample (N, 6): specific force and angular velocity at the CRP."""
    p, v, a = (list(np.moveaxis(x, -1, 0)) for x in (pos, vel, acc))
    f, omega = cues_terms(np, problem.definition, p, v, a)
    return np.column_stack([*f, *omega])


def objective(problem: OfflineProblem, pos, vel, acc, cues: np.ndarray | None = None) -> float:
    """J of eq. 4.6 for a trajectory (N, 9) × 3."""
    if cues is None:
        cues = cue_values(problem, pos, vel, acc)
    error = cues - problem.reference
    states = np.concatenate([pos, vel, acc], axis=1)
    return float(np.sum(error * error * problem.weights.q) + np.sum(states * states *
                                                                    problem.push_weights))


@dataclass(frozen=True, eq=False)
class Linearisation:
    """Values and Jacobians of one iterate, per sample (w.r.t. the sample's 27 DoF quantities).

    Attributes
    ----------
    states : numpy.ndarray
        (N, 27): p, v, a.
    residual : numpy.ndarray
        (N, 6): ``y_S - y_V``.
    cue_jacobian : numpy.ndarray
        (N, 6, 27): ∂y_S/∂(p, v, a).
    values : numpy.ndarray
        (N, 54): the bounded quantities.
    tripod_jacobian : numpy.ndarray
        (N, 9, 9): tripod actuator states w.r.t. :data:`TRIPOD_INPUTS`.
    hexapod_jacobian : numpy.ndarray
        (N, 18, 18): hexapod actuator states w.r.t. :data:`HEXAPOD_INPUTS`.
    objective : float
        J (eq. 4.6).
    """

    states: np.ndarray
    residual: np.ndarray
    cue_jacobian: np.ndarray
    values: np.ndarray
    tripod_jacobian: np.ndarray
    hexapod_jacobian: np.ndarray
    objective: float


def linearise(problem: OfflineProblem, z: np.ndarray) -> Linearisation:
    """Evaluate and differentiate the cues and actuator states at the iterate ``z``."""
    n = problem.n_samples
    pos, vel, acc = trajectory(z, n, problem.dt)
    p, v, a = seed(pos, 0), seed(vel, N_DOF), seed(acc, 2 * N_DOF)
    f, omega = cues_terms(DUAL_MATH, problem.definition, p, v, a)
    cues, cue_jacobian = jacobian([*f, *omega], range(N_STATE), n)
    states = actuator_terms(DUAL_MATH, problem.definition, p, v, a)
    tripod, tripod_jacobian = jacobian([x for level in states[:3] for x in level],
                                       TRIPOD_INPUTS, n)
    hexapod, hexapod_jacobian = jacobian([x for level in states[3:] for x in level],
                                         HEXAPOD_INPUTS, n)
    return Linearisation(
        states=np.concatenate([pos, vel, acc], axis=1),
        residual=cues - problem.reference,
        cue_jacobian=cue_jacobian,
        values=np.concatenate([pos, vel, acc, tripod, hexapod], axis=1),
        tripod_jacobian=tripod_jacobian,
        hexapod_jacobian=hexapod_jacobian,
        objective=objective(problem, pos, vel, acc, cues),
    )
