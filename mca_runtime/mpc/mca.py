"""The MPC motion cueing algorithm: MCA_MPC (ch. 5, 7) and MCA_OPT (ch. 6) as StreamingMca.

Every 10 ms the MCA linearises the prediction model at the current pose, builds the
condensed QP (:mod:`mca_runtime.mpc.qp`), solves it (:mod:`mca_runtime.mpc.backends`) and
applies the first input of the optimal sequence; the rest of the sequence is kept as the
plan. Kinds differ only in the prediction strategy and the defaults
(:mod:`mca_runtime.mpc.config`):

* ``mpc`` — MCA_MPC: the current vehicle input is held over Hp (``constant``);
* ``opt`` — MCA_OPT: the known future of the pre-recorded manoeuvre (``ideal``).

Prediction strategies are pluggable (:class:`PredictionStrategy`): anything that returns the
vehicle inputs ``[ω_V; f_V]`` for the next Hp samples. The reference ``ŷ_V`` is the
vestibular response of those inputs after the reference limitation of ch. 7.2.3.

**The command of a step.** With the state ``d_S[k]`` and the applied input ``u_S[k]`` the
command at step k is ``pos = w(d_S[k])``, ``vel`` = translational velocities of ``d_S[k]``
and the Cardan rates of ``u_S[k]``, ``acc`` = translational accelerations of ``u_S[k]`` and
``(rates[k] − rates[k−1]) / T``: exactly the pose whose cue the model's first predicted
output describes. The model state then advances with what was sent (``x[k+1] = A_d x +
B_d v``), so consecutive commands satisfy ``pos[k+1] = pos[k] + T vel[k]`` and
``vel[k+1] = vel[k] + T acc[k]`` (translations) exactly.

**Real-time interface** (used by :mod:`mca_runtime.realtime.runner`): :meth:`MpcMca.prepare` takes a
snapshot and returns the heavy job (model update, QP build, solve), which touches no MCA
state and may run in a worker thread; :meth:`MpcMca.commit` applies its plan;
:meth:`MpcMca.fallback` instead applies the next element of the previous plan (deadline
missed, ch. 7.2.2). ``step`` is ``commit(prepare(sample)())``. A failed solve (infeasible,
time limit, …) never raises: the previous plan is used and a ``solver_fallback`` event
records the status.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from threadpoolctl import ThreadpoolController

from mca_runtime.exceptions import McaConfigError, McaRuntimeError
from mca_runtime.mca import McaEvent, McaStep, protocol_file_sha256
from mca_runtime.motion import SimCommand, VehicleMotion, VehicleSample
from mca_runtime.mpc.backends import QpBackend, QpProblem, QpSolution, make_backend
from mca_runtime.mpc.config import DEFAULTS_FILE, MpcConfig, mpc_config
from mca_runtime.mpc.model import (
    KIN,
    N_INPUT,
    PredictionModel,
    dof_acceleration,
    dof_position,
    dof_velocity,
)
from mca_runtime.mpc.qp import CondensedMpcQp
from mca_runtime.mpc.weights import WEIGHTS_FILE, as_tables, load_weights
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.kinematics import cues_sample, simplified_specific_force_sample

__all__ = [
    "ConstantPrediction",
    "IdealPrediction",
    "MpcJob",
    "MpcMca",
    "MpcPlan",
    "PredictionStrategy",
    "limit_reference",
    "make_mpc_mca",
    "make_opt_mca",
]


_BLAS = ThreadpoolController()
"""BLAS of this process: each step runs with one BLAS thread. Its matrices are small (≤ 900 ×
131), so more threads only add synchronisation, and on a loaded 2-core machine the default
of two OpenBLAS threads made the step 8× slower (p50 11.8 ms instead of 1.5 ms, measured)."""


class PredictionStrategy(Protocol):
    """Predicts the vehicle inputs over the horizon (ch. 5.4, 6.3.1, 7.2.1)."""

    name: str

    def predict(self, sample: VehicleSample, steps: int) -> np.ndarray:
        """Vehicle inputs ``[ω_V (3); f_V (3)]`` for this sample and the next ``steps − 1``.

        Returns
        -------
        numpy.ndarray
            (steps, 6) [rad/s, m/s²], before the reference limitation.
        """


class ConstantPrediction:
    """The current vehicle input held over the horizon (MCA_MPC, ch. 7.2.1)."""

    name = "constant"

    def predict(self, sample: VehicleSample, steps: int) -> np.ndarray:
        """Return ``steps`` copies of the current ``[ω; f]``."""
        return np.tile(np.concatenate((sample.omega, sample.f)), (steps, 1))


class IdealPrediction:
    """The known future of a pre-recorded manoeuvre (MCA_OPT, ch. 6.3.1).

    The sample is located in the manoeuvre by its time; beyond the end the last sample is
    held.
    """

    name = "ideal"

    def __init__(self, manoeuvre: VehicleMotion) -> None:
        self.manoeuvre = manoeuvre
        self._inputs = np.hstack((manoeuvre.omega, manoeuvre.f))

    def predict(self, sample: VehicleSample, steps: int) -> np.ndarray:
        """Rows k .. k + steps − 1 of the manoeuvre's ``[ω; f]``, k the sample's index."""
        m = self.manoeuvre
        k = round((sample.t - m.t[0]) / m.dt)
        if not (0 <= k < m.n and abs(m.t[k] - sample.t) < 0.5 * m.dt):
            raise McaRuntimeError(
                f"ideal prediction: sample at t = {sample.t:.3f} s is not in manoeuvre "
                f"{m.name!r} ({m.t[0]:.3f}-{m.t[-1]:.3f} s)"
            )
        rows = np.minimum(np.arange(k, k + steps), m.n - 1)
        return self._inputs[rows]


def limit_reference(
    inputs: np.ndarray, limits: tuple[float, float] | None, gravity: float
) -> np.ndarray:
    """Apply the reference limitation of ch. 7.2.3 to vehicle inputs ``[ω; f]`` (..., 6).

    ``f_x``, ``f_y`` and ``f_z − g`` are clipped to ``±limits[0]`` [m/s²] and ``ω_z`` to
    ``±limits[1]`` [rad/s]; ``None`` returns the inputs unchanged.
    """
    if limits is None:
        return inputs
    force, yaw = limits
    out = np.array(inputs, dtype=float)
    out[..., 2] = np.clip(out[..., 2], -yaw, yaw)
    out[..., 3:5] = np.clip(out[..., 3:5], -force, force)
    out[..., 5] = np.clip(out[..., 5], gravity - force, gravity + force)
    return out


@dataclass(frozen=True, eq=False)
class MpcPlan:
    """Result of one MPC job.

    Attributes
    ----------
    step : int
        Index of the MCA step the plan was computed for.
    inputs : numpy.ndarray or None
        (Hu, 9) optimal ``u_S[k, 1..Hu]`` (``u`` stays at the last row beyond Hu); ``None``
        if the solve failed.
    solution : QpSolution
    diagnostics : dict
        ``model_ms``, ``build_ms``, ``solve_ms``, ``status``, ``iterations``, ``slack``.
    """

    step: int
    inputs: np.ndarray | None
    solution: QpSolution
    diagnostics: dict[str, object]


@dataclass(frozen=True, eq=False)
class MpcJob:
    """The heavy part of one step, on a snapshot (thread-safe w.r.t. the MCA's state)."""

    step: int
    x: np.ndarray
    u_prev: np.ndarray
    x_vehicle: np.ndarray
    u_vehicle: np.ndarray
    warm_start: np.ndarray | None
    qp: CondensedMpcQp = field(repr=False)
    backend: QpBackend = field(repr=False)
    on_qp: Callable[[QpProblem, QpSolution], None] | None = field(default=None, repr=False)

    def __call__(self) -> MpcPlan:
        """Model update, QP build and solve (with one BLAS thread)."""
        with _BLAS.limit(limits=1, user_api="blas"):
            return self._plan()

    def _plan(self) -> MpcPlan:
        start = time.perf_counter()
        lin = self.qp.linearise(self.x)
        built = time.perf_counter()
        problem = self.qp.build(lin, self.x, self.u_prev, self.x_vehicle, self.u_vehicle)
        solved = time.perf_counter()
        solution = self.backend.solve(problem, self.warm_start)
        end = time.perf_counter()
        if self.on_qp is not None:
            self.on_qp(problem, solution)
        inputs = None
        slack = 0.0
        if solution.ok:
            inputs = self.qp.inputs(self.u_prev, solution.x)
            slack = max(self.qp.slack_usage(solution.x).values(), default=0.0)
        diagnostics = {
            "model_ms": 1e3 * (built - start),
            "build_ms": 1e3 * (solved - built),
            "solve_ms": 1e3 * (end - solved),
            "status": solution.status,
            "iterations": solution.iterations,
            "slack": slack,
        }
        return MpcPlan(self.step, inputs, solution, diagnostics)


class MpcMca:
    """MCA_MPC / MCA_OPT (see the module docstring).

    Parameters
    ----------
    definition : SimulatorDefinition
    config : MpcConfig
    prediction : PredictionStrategy
    backend : QpBackend, optional
        Default: :func:`~mca_runtime.mpc.backends.make_backend` of the configured solver.

    Attributes
    ----------
    kind : str
        ``mpc`` or ``opt``.
    on_qp : callable or None
        Called with every (problem, solution) pair (e.g. to record the QP sequence); the
        problem's arrays are reused by the next step, copy them.
    """

    def __init__(
        self,
        definition: SimulatorDefinition,
        config: MpcConfig,
        prediction: PredictionStrategy,
        backend: QpBackend | None = None,
    ) -> None:
        self.kind = config.kind
        self.definition, self.config, self.prediction = definition, config, prediction
        self.model = PredictionModel.create(definition.gravity)
        weights = load_weights(config.weights, definition, config.normalise,
                               dict(config.weight_overrides))
        self.qp = CondensedMpcQp(
            self.model, definition, config.horizons, weights, config.constraints
        )
        self.backend = backend or make_backend(config.solver, config.time_limit)
        self.on_qp: Callable[[QpProblem, QpSolution], None] | None = None
        self.reset()

    def resolved_config(self) -> dict[str, object]:
        """Return everything this MCA was built from (``StreamingMca.resolved_config``).

        The preset and the final diagonal weights of eq. 5.37 (SI units, after overrides
        and normalisation), horizons, prediction, reference limits, constraint settings,
        solver and its time limit, and the sha256 of ``mpc.toml`` and ``mpc-weights.toml``.
        """
        config, settings, weights = self.config, self.config.constraints, self.qp.weights
        return {
            "kind": self.kind,
            "preset": config.weights,
            "weight_overrides": dict(config.weight_overrides),
            "weights_label": weights.name,
            "weights": as_tables(weights),
            "horizons": {"Hp": config.horizons.prediction, "Hu": config.horizons.control,
                         "Hc": config.horizons.constraint},
            "prediction": self.prediction.name,
            "reference_limits": None if config.reference_limits is None else {
                "specific_force_m_s2": config.reference_limits[0],
                "yaw_rate_rad_s": config.reference_limits[1]},
            "constraints": {
                "stroke_margin": settings.stroke_margin,
                "velocity_margin": settings.velocity_margin,
                "acceleration_margin": settings.acceleration_margin,
                "dof_margin": settings.dof_margin,
                "slack_weight": settings.slack_weight,
                "slack_max": settings.slack_max,
                "translational_change_m_s2": settings.translational_change.tolist(),
                "tilt_rate_max_rad_s": settings.tilt_rate_max,
                "angular_acceleration_max_rad_s2": settings.angular_acceleration_max,
            },
            "solver": {"name": getattr(self.backend, "name", config.solver),
                       "time_limit_ms": 1e3 * config.time_limit},
            "files": {name: protocol_file_sha256("mca", name)
                      for name in (DEFAULTS_FILE, WEIGHTS_FILE)},
        }

    def reset(self) -> None:
        """Neutral pose at rest; vestibular states steady under gravity; no plan."""
        self._x = self.model.rest_state()
        self._u_prev = np.zeros(N_INPUT)
        self._x_vehicle: np.ndarray | None = None
        self._plan: np.ndarray | None = None  # (Hu, 9) inputs of the last solved plan
        self._plan_solution: np.ndarray | None = None
        self._plan_index = 0  # index into _plan of the input for the current step
        self._step = 0

    @property
    def planned_inputs(self) -> np.ndarray | None:
        """The remaining planned inputs ``u_S`` (n, 9) from the current step on, or ``None``."""
        if self._plan is None:
            return None
        return self._plan[min(self._plan_index, len(self._plan) - 1) :].copy()

    def _vehicle_inputs(self, sample: VehicleSample) -> np.ndarray:
        predicted = self.prediction.predict(sample, self.config.horizons.prediction)
        return limit_reference(predicted, self.config.reference_limits, self.model.gravity)

    def prepare(self, sample: VehicleSample) -> MpcJob:
        """Snapshot the state for this step and return the job that plans it."""
        u_vehicle = self._vehicle_inputs(sample)
        if self._x_vehicle is None:  # the vehicle's vestibular system at rest with its input
            self._x_vehicle = self.model.vehicle_rest_state(u_vehicle[0, :3], u_vehicle[0, 3:])
        warm = None
        if self._plan_solution is not None:
            warm = self._plan_solution.copy()
            n_u = self.qp.n_u
            warm[: n_u - N_INPUT] = warm[N_INPUT:n_u]
            warm[n_u - N_INPUT : n_u] = 0.0
        return MpcJob(
            step=self._step, x=self._x.copy(), u_prev=self._u_prev.copy(),
            x_vehicle=self._x_vehicle.copy(), u_vehicle=u_vehicle, warm_start=warm,
            qp=self.qp, backend=self.backend, on_qp=self.on_qp,
        )

    def commit(self, plan: MpcPlan, sample: VehicleSample) -> McaStep:
        """Apply the plan computed for this step (or fall back if it has no solution)."""
        if plan.step != self._step:
            raise McaRuntimeError(
                f"MPC: plan of step {plan.step} committed at step {self._step} (stale plan)"
            )
        if plan.inputs is None:
            event = McaEvent(sample.t, "solver_fallback", {"status": plan.solution.status})
            return self._advance(sample, self._next_planned(), dict(plan.diagnostics),
                                 fallback=True, events=(event,))
        self._plan, self._plan_solution, self._plan_index = plan.inputs, plan.solution.x, 0
        return self._advance(sample, plan.inputs[0], dict(plan.diagnostics), fallback=False)

    def fallback(self, sample: VehicleSample) -> McaStep:
        """Apply the next element of the previous plan (the deadline was missed)."""
        return self._advance(sample, self._next_planned(), {"status": "deadline"},
                             fallback=True)

    def step(self, sample: VehicleSample) -> McaStep:
        """One synchronous cycle: plan and apply."""
        return self.commit(self.prepare(sample)(), sample)

    def _next_planned(self) -> np.ndarray:
        """Next planned input, or the last input held if there is no plan."""
        if self._plan is None:
            return self._u_prev.copy()
        self._plan_index += 1
        return self._plan[min(self._plan_index, len(self._plan) - 1)].copy()

    def _advance(
        self,
        sample: VehicleSample,
        u: np.ndarray,
        diagnostics: dict[str, object],
        fallback: bool,
        events: tuple[McaEvent, ...] = (),
    ) -> McaStep:
        """Send ``u``: build the command, advance the model and the vehicle reference state."""
        d = self._x[KIN]
        command = SimCommand(
            sample.t, dof_position(d), dof_velocity(d, u), dof_acceleration(u, self._u_prev,
                                                                           self.model.dt),
        )
        self._x = self.model.a_d @ self._x + self.model.b_d @ self.model.virtual_input(d[:4], u)
        self._u_prev = u
        current = self._vehicle_inputs_now(sample)
        self._x_vehicle = self.model.vehicle_a_d @ self._x_vehicle \
            + self.model.vehicle_b_d @ current
        self._step += 1
        full, _ = cues_sample(self.definition, command.pos, command.vel, command.acc)
        neglected = full - simplified_specific_force_sample(self.definition, command.pos,
                                                            command.acc)
        for axis, value in zip("xyz", neglected.tolist(), strict=True):
            diagnostics[f"eq5_5_{axis}"] = value  # the terms eq. 5.4 neglects [m/s²]
        diagnostics["fallback"] = fallback
        diagnostics["plan_index"] = self._plan_index
        return McaStep(command, diagnostics, events)

    def _vehicle_inputs_now(self, sample: VehicleSample) -> np.ndarray:
        current = np.concatenate((sample.omega, sample.f))
        return limit_reference(current, self.config.reference_limits, self.model.gravity)


def _prediction_for(config: MpcConfig, manoeuvre: VehicleMotion | None) -> PredictionStrategy:
    if config.prediction == "constant":
        return ConstantPrediction()
    if manoeuvre is None:
        raise McaConfigError(
            f"MCA {config.kind}: prediction=ideal needs the pre-recorded manoeuvre"
        )
    return IdealPrediction(manoeuvre)


def make_mpc_mca(
    definition: SimulatorDefinition,
    params: Mapping[str, str],
    manoeuvre: VehicleMotion | None = None,
) -> MpcMca:
    """Build kind ``mpc`` (MCA_MPC; :mod:`mca_runtime.mpc.config` lists the ``params``)."""
    config = mpc_config("mpc", params)
    return MpcMca(definition, config, _prediction_for(config, manoeuvre))


def make_opt_mca(
    definition: SimulatorDefinition,
    params: Mapping[str, str],
    manoeuvre: VehicleMotion | None = None,
) -> MpcMca:
    """Build kind ``opt`` (MCA_OPT: ideal prediction of ``manoeuvre``, Hp = 300)."""
    config = mpc_config("opt", params)
    return MpcMca(definition, config, _prediction_for(config, manoeuvre))
