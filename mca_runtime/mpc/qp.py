"""Condensed QP of the MPC: prediction over the horizons, objective, constraints, slack.

Thesis eq. 5.37-5.69 and 7.1-7.3. The decision variables are the input changes
``ΔU = [Δu_1 … Δu_Hu]`` (eq. 5.41-5.47; ``Δu = 0`` beyond the control horizon Hu, so
``u_i = u_Hu`` for ``i > Hu``) followed by the slack variables ``η`` of eq. 7.3.

**Why condensed.** The sparse (non-condensed) form keeps the 26 states of all Hp = 150
steps as variables (3990 variables, 3900 equality rows whose values change every step with
the angles), so every step needs a new sparse KKT factorisation of that size: OSQP took a
median 13.6 ms per step on it with only the input box as inequalities
(``benchmarks/mpc_sparse_vs_condensed.py``, same objective, inputs equal to 3e-3). The
condensed form has 9 Hu (+ slack) = 131 variables; with the virtual-input factorisation of
:mod:`mca_runtime.mpc.model` everything large is precomputed once, the per-step work is a
few small dense products (≈ 0.3 ms), and the QP usually has no active constraint, so the
backend's unconstrained check ends it; otherwise DAQP (exact, dual active set) runs on it
(``benchmarks/mpc_qp_solvers.py``).

**Prediction** (eq. 5.42-5.44). With ``v_i = M u_i + [0; c; 0]`` and ``M``, ``c`` held over
the horizon, ``v_i = v_0 + Σ_{l ≤ min(i, Hu)} M Δu_l`` with ``v_0 = M u_prev + [0; c; 0]``,
so the outputs over Hp are ``Y = Ψ x + Θ_0 v_0 + Θ_Δ N ΔU``, ``N = I_Hu ⊗ M``, with constant
``Ψ``, ``Θ_0``, ``Θ_Δ``.

**Objective** (eq. 5.37, 5.51-5.55): ``J = ½ ΔUᵀ H ΔU + gᵀ ΔU + const`` with
``H = 2 (Nᵀ G N + κᵀ S κ + T)``, ``G = Θ_Δᵀ W Θ_Δ`` (W = blockdiag over the horizon of Q on
ŷ and R on d_S; constant, 15 Hu × 15 Hu) and ``g = 2 Nᵀ (F_x x + F_0 v_0 − F_V Ŷ_V) + ...``.
The reference ``ŷ_V`` over Hp is the vestibular response (same Euler model) of the vehicle
inputs the prediction strategy gives, from the vehicle's current vestibular state.

**Constraints** (eq. 5.58-5.69), each row divided by its limit, so slack is in fractions of
the limit. Over the constraint horizon ``i ≤ Hc``:

* inputs ``u_i`` (``i ≤ Hu``; constant beyond): the Cardan-rate and acceleration limits of
  Table 2.2 (hard); ``Δu_i``: T × the angular-acceleration limits (the command's angular
  acceleration is ``Δu/T``) and a chosen bound for the translational ones (simple bounds);
* DoF positions and translational velocities ``d_S`` (Table 2.2), soft;
* actuator strokes ``q_i = q_1 + J (w_i − w_1)`` (eq. 5.62-5.65, ``q_1`` the exact lengths
  at the current pose), velocities ``q̇_i = J ẇ_i`` (eq. 5.59, 5.66) and accelerations
  ``q̈_i = J ẅ_i`` (eq. 5.67 up to the index: the acceleration the command at step i carries)
  for all 9 actuators, with safety margins, soft. ``J`` is the DoF Jacobian at the current
  pose, held over Hc.

Rows that cannot depend on ΔU (positions at i = 1, 2; velocities at i = 1) are left out.
Where a predicted quantity is affine in i beyond Hu (DoF velocities and angles, actuator
velocities; accelerations are constant there), only the end points of that stretch are
constrained: an affine function is bounded on an interval iff it is at its ends, so this is
exact and drops ~40 % of the rows.

**Slack** (eq. 7.3): one variable per soft subject (each actuator per level, each DoF per
level) shifts that subject's window, ``lower ≤ a x − η ≤ upper``, penalised by ``P η²``.
Eq. 7.3 shifts both bounds by η ≥ 0, which only relaxes the upper one; here η takes either
sign (``|η| ≤ η_max``), so whichever side is violated is relaxed. The thesis softens the
strokes and the tripod yaw; the other actuator and DoF rows are soft as well because the
Jacobian is re-linearised at every step, so a row that was active at the margin can be
infeasible by a hair one step later — soft rows keep every QP feasible (the input box
always is: ``ΔU = 0`` satisfies it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import DOF_NAMES
from mca_runtime.mpc.backends import QpProblem
from mca_runtime.mpc.model import (
    ANGULAR_DOFS,
    DOF_ACCELERATION_FROM_INPUT,
    DOF_POSITION_FROM_STATE,
    DOF_VELOCITY_FROM_INPUT,
    DOF_VELOCITY_FROM_STATE,
    INPUT_NAMES,
    KIN,
    N_INPUT,
    N_OUTPUT,
    N_PERCEIVED,
    N_STATE,
    N_VIRTUAL,
    TRANSLATIONAL_DOFS,
    PredictionModel,
    dof_position,
    gravity_offset,
    virtual_input_matrix,
)
from mca_runtime.mpc.weights import MpcWeights
from mca_runtime.simulator.actuators import actuator_lengths, dof_jacobian_sample
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "CondensedMpcQp", "ConstraintSettings", "Horizons", "Linearisation", "RowFamily",
    "vehicle_maps",
]

_N_KIN = 14
_ACTUATOR_FAMILIES = ("stroke", "actuator_velocity", "actuator_acceleration")


@dataclass(frozen=True)
class Horizons:
    """Prediction, control and constraint horizons in steps (Fig. 5.6).

    Attributes
    ----------
    prediction : int
        Hp: steps of the objective (eq. 5.37).
    control : int
        Hu ≤ Hp: steps with free input changes.
    constraint : int
        2 ≤ Hc ≤ Hp: steps over which the constraints are imposed.
    """

    prediction: int
    control: int
    constraint: int

    def __post_init__(self) -> None:
        hp, hu, hc = self.prediction, self.control, self.constraint
        if not (1 <= hu <= hp and 2 <= hc <= hp):
            raise McaConfigError(
                f"horizons: expected 1 <= Hu <= Hp and 2 <= Hc <= Hp, got Hp={hp}, Hu={hu}, "
                f"Hc={hc}"
            )


@dataclass(frozen=True)
class ConstraintSettings:
    """Margins, slack and input-change bounds of the QP.

    Attributes
    ----------
    stroke_margin, velocity_margin, acceleration_margin : float
        Safety margins of the actuator limits, as fractions of the half-stroke, the
        velocity limit and the acceleration limit [-] (absorb the linearisation error).
    dof_margin : float
        Margin on the DoF position and velocity limits (Table 2.2) [-].
    slack_weight : float
        P of eq. 7.3 relative to the objective: ``P = slack_weight · h_max`` with ``h_max``
        the largest diagonal element of the input-change Hessian at the neutral pose (so
        the penalty dominates whatever the scale of the weight preset) [-].
    slack_max : float
        |η| bound (fraction of the limit) [-].
    translational_change : numpy.ndarray
        (5,) bound on |Δu| of the translational accelerations per step (hexapod x, y, z,
        tripod x, y) [m/s² per step].
    tilt_rate_max : float or None
        Bound on |φ̇_TH| and |θ̇_TH| below the Table 2.2 rate limits [rad/s] (tilt
        coordination below the rotational perception threshold, ch. 3.3); ``None``: Table 2.2.
    angular_acceleration_max : float or None
        Bound on the angular acceleration of all four Cardan rates (``|Δu|/T``) below the
        Table 2.2 limits [rad/s²]: it bounds the tangential acceleration ``ω̇ × r_CRP`` that
        eq. 5.4 neglects (eq. 5.5); ``None``: Table 2.2.
    """

    stroke_margin: float
    velocity_margin: float
    acceleration_margin: float
    dof_margin: float
    slack_weight: float
    slack_max: float
    translational_change: np.ndarray
    tilt_rate_max: float | None = None
    angular_acceleration_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("stroke_margin", "velocity_margin", "acceleration_margin", "dof_margin"):
            value = getattr(self, name)
            if not 0.0 <= value < 0.5:
                raise McaConfigError(f"{name}: expected a fraction in [0, 0.5), got {value!r}")
        if not (self.slack_weight > 0 and self.slack_max > 0):
            raise McaConfigError(
                f"slack: expected slack_weight > 0 and slack_max > 0, got "
                f"{self.slack_weight!r} and {self.slack_max!r}"
            )
        change = np.asarray(self.translational_change, dtype=float)
        if change.shape != (5,) or not np.all(change > 0):
            raise McaConfigError(
                f"translational_change: expected 5 positive bounds [m/s² per step], got {change}"
            )
        object.__setattr__(self, "translational_change", change)
        for name in ("tilt_rate_max", "angular_acceleration_max"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise McaConfigError(f"{name}: expected a bound > 0 or None, got {value!r}")


@dataclass(frozen=True)
class RowFamily:
    """A block of constraint rows: one kind of limit over some horizon steps.

    Attributes
    ----------
    name : str
        ``input``, ``dof_position``, ``dof_velocity``, ``stroke``, ``actuator_velocity`` or
        ``actuator_acceleration``.
    rows : slice
        Rows of A.
    steps : tuple of int
        Horizon steps i (1-based) in row-block order.
    subjects : tuple of str
        The DoFs/actuators/inputs of each step block.
    slack : slice or None
        Slack variables of the family (one per subject), ``None`` for hard rows.
    """

    name: str
    rows: slice
    steps: tuple[int, ...]
    subjects: tuple[str, ...]
    slack: slice | None


def _affine_steps(first: int, hu: int, hc: int) -> tuple[int, ...]:
    """Return steps first..min(Hu, Hc) plus Hc: enough where a quantity is affine beyond Hu."""
    steps = list(range(first, min(hu, hc) + 1))
    if hc > hu and hc >= first:
        steps.append(hc)
    return tuple(steps)


class CondensedMpcQp:
    """Builds the QP of every MPC step; the large prediction matrices are built once.

    Parameters
    ----------
    model : PredictionModel
    definition : SimulatorDefinition
        DoF limits (Table 2.2), actuator geometry and limits.
    horizons : Horizons
    weights : MpcWeights
    settings : ConstraintSettings

    Attributes
    ----------
    n_u, n_slack, n, m : int
        Input-change variables (9 Hu), slack variables, all variables, constraint rows.
    families : tuple of RowFamily
        The row blocks of A, in order.
    """

    def __init__(
        self,
        model: PredictionModel,
        definition: SimulatorDefinition,
        horizons: Horizons,
        weights: MpcWeights,
        settings: ConstraintSettings,
    ) -> None:
        self.model, self.definition = model, definition
        self.horizons, self.weights, self.settings = horizons, weights, settings
        hp, hu = horizons.prediction, horizons.control
        self.n_u = N_INPUT * hu
        psi, theta_0, theta_delta = _prediction_maps(model, hp, hu)
        self.psi, self.theta_0, self.theta_delta = psi, theta_0, theta_delta
        output_weights = np.tile(np.concatenate((weights.q, weights.r)), hp)
        weighted = theta_delta.T * output_weights  # Θ_Δᵀ W
        self._gram = weighted @ theta_delta  # G (15 Hu, 15 Hu)
        psi_v, gamma_v = vehicle_maps(model, hp)
        perceived = (np.arange(hp * N_OUTPUT) % N_OUTPUT) < N_PERCEIVED
        f_ref = weighted[:, perceived]  # Θ_Δᵀ W restricted to the ŷ rows: (15 Hu, 6 Hp)
        # Θ_Δᵀ W (Y_free − Y_ref) = map @ [x_S; v_0; −U_V; −x_V]
        self._gradient_map = np.hstack(
            (weighted @ psi, weighted @ theta_0, f_ref @ gamma_v, f_ref @ psi_v)
        )
        kappa = np.kron(np.tril(np.ones((hu, hu))), np.eye(N_INPUT))  # κ of eq. 5.46
        s_kappa = np.tile(weights.s, hu)[:, None] * kappa
        self._hessian_const = 2.0 * (kappa.T @ s_kappa + np.diag(np.tile(weights.t, hu)))
        self._gradient_u_prev = 2.0 * kappa.T @ np.tile(np.diag(weights.s), (hu, 1))
        self._setup_constraints()

    # --- constraint set-up (once) ------------------------------------------------------------

    def _setup_constraints(self) -> None:
        hu, hc = self.horizons.control, self.horizons.constraint
        definition, settings, dt = self.definition, self.settings, self.model.dt
        limits = definition.dof_limits
        n_u = self.n_u
        a_kin, b_kin = self.model.a_d[KIN, KIN], self.model.b_d[KIN, 6:]
        z_kin = np.zeros((_N_KIN, _N_KIN + N_INPUT))
        z_kin[:, :_N_KIN] = np.eye(_N_KIN)
        kin = [(np.zeros((_N_KIN, n_u)), z_kin)]  # d_S[1] = d_0
        for step in range(1, hc):  # d_S[i+1] = A d_S[i] + B u_i
            coef, free = kin[-1]
            u_coef, u_free = _input(step, hu)
            kin.append((a_kin @ coef + b_kin @ u_coef, a_kin @ free + b_kin @ u_free))

        def position(step):
            coef, free = kin[step - 1]
            return DOF_POSITION_FROM_STATE @ coef, DOF_POSITION_FROM_STATE @ free

        def velocity(step):
            (coef, free), (u_coef, u_free) = kin[step - 1], _input(step, hu)
            return (DOF_VELOCITY_FROM_STATE @ coef + DOF_VELOCITY_FROM_INPUT @ u_coef,
                    DOF_VELOCITY_FROM_STATE @ free + DOF_VELOCITY_FROM_INPUT @ u_free)

        def acceleration(step):
            u_coef, u_free = _input(step, hu)
            angular = (DOF_VELOCITY_FROM_INPUT / dt) @ _change(step, hu)
            return (DOF_ACCELERATION_FROM_INPUT @ u_coef + angular,
                    DOF_ACCELERATION_FROM_INPUT @ u_free)

        translational, angular, all_dofs = TRANSLATIONAL_DOFS, ANGULAR_DOFS, tuple(range(9))
        # family: (subjects, [(step, chosen DoF/input indices)], quantity, soft)
        plan = {
            "input": (INPUT_NAMES, [(s, all_dofs) for s in range(1, hu + 1)],
                      lambda step: _input(step, hu), False),
            "dof_position": (
                DOF_NAMES,
                [(s, translational) for s in range(3, hc + 1)]
                + [(s, angular) for s in _affine_steps(2, hu, hc)],
                position, True,
            ),
            "dof_velocity": (
                tuple(DOF_NAMES[j] for j in translational),
                [(s, translational) for s in _affine_steps(2, hu, hc)], velocity, True,
            ),
            "stroke": (definition.actuator_labels,
                       [(s, all_dofs) for s in range(2, hc + 1)], position, True),
            "actuator_velocity": (definition.actuator_labels,
                                  [(s, all_dofs) for s in _affine_steps(1, hu, hc)],
                                  velocity, True),
            "actuator_acceleration": (definition.actuator_labels,
                                      [(s, all_dofs) for s in range(1, min(hu + 1, hc) + 1)],
                                      acceleration, True),
        }
        mechanisms = (definition.tripod, definition.hexapod)
        per_actuator = {
            key: np.array([getattr(m, key) for m in mechanisms for _ in range(m.n)])
            for key in ("half_stroke", "mid_stroke", "velocity_max", "acceleration_max")
        }
        u_max = DOF_VELOCITY_FROM_INPUT.T @ limits.velocity \
            + DOF_ACCELERATION_FROM_INPUT.T @ limits.acceleration
        if settings.tilt_rate_max is not None:  # φ̇_TH, θ̇_TH are inputs 0, 1 (eq. 5.3)
            u_max[0:2] = np.minimum(u_max[0:2], settings.tilt_rate_max)
        limit_of = {
            "input": (u_max, 1.0),
            "dof_position": (limits.position, 1.0 - settings.dof_margin),
            "dof_velocity": (limits.velocity, 1.0 - settings.dof_margin),
            "stroke": (per_actuator["half_stroke"], 1.0 - settings.stroke_margin),
            "actuator_velocity": (per_actuator["velocity_max"], 1.0 - settings.velocity_margin),
            "actuator_acceleration": (per_actuator["acceleration_max"],
                                      1.0 - settings.acceleration_margin),
        }
        families, coefs, frees, scales, bounds, slack_cols = [], [], [], [], [], []
        row, slack = 0, n_u
        actuator_quantities = []  # (coef (9, n_u), free (9, 23), is_stroke) per 9-row block
        for name, (subjects, blocks, quantity, soft) in plan.items():
            limit, keep = limit_of[name]
            start = row
            for step, chosen in blocks:
                coef, free = quantity(step)
                positions = [subjects.index(DOF_NAMES[j]) for j in chosen] \
                    if name.startswith("dof") else list(chosen)
                if name in _ACTUATOR_FAMILIES:
                    actuator_quantities.append((coef, free, name == "stroke"))
                    coefs.append(np.zeros((9, n_u)))  # filled per step: J @ coef
                    frees.append(np.zeros((9, free.shape[1])))
                else:
                    coefs.append(coef[list(chosen)])
                    frees.append(free[list(chosen)])
                scales.append(1.0 / limit[list(chosen)])
                bounds.append(np.full(len(chosen), keep))
                slack_cols.append(slack + np.array(positions) if soft else
                                  np.full(len(chosen), -1))
                row += len(chosen)
            n_slack = len(subjects) if soft else 0
            families.append(RowFamily(name, slice(start, row), tuple(s for s, _ in blocks),
                                      tuple(subjects), slice(slack, slack + n_slack) if soft
                                      else None))
            slack += n_slack
        self.families = tuple(families)
        self.m, self.n = row, slack
        self.n_slack = slack - n_u
        self._scale = np.concatenate(scales)
        bound = np.concatenate(bounds)
        self._bound = bound
        self._free = np.vstack(frees) * self._scale[:, None]  # scaled, constant rows only
        self._act_start = self.families[3].rows.start  # stroke, velocity, acceleration last
        self._act_coef = np.stack([c for c, _, _ in actuator_quantities])  # (B, 9, n_u)
        self._act_free = np.stack([f for _, f, _ in actuator_quantities])  # (B, 9, 23)
        self._act_is_stroke = np.array([s for _, _, s in actuator_quantities])
        self._act_scale = self._scale[self._act_start :].reshape(-1, 9)
        self._mid_stroke = per_actuator["mid_stroke"]
        # A: constant rows once; slack columns once; actuator rows per step.
        self._a = np.zeros((self.m, self.n))
        self._a[:, :n_u] = np.vstack(coefs) * self._scale[:, None]
        columns = np.concatenate(slack_cols)
        soft_rows = np.flatnonzero(columns >= 0)
        self._a[soft_rows, columns[soft_rows]] = -1.0
        self.a_pattern = self._a != 0
        tripod = np.abs(self._act_coef[:, 0:3]).sum(axis=1) > 0  # (B, n_u)
        hexapod = np.abs(self._act_coef[:, 3:9]).sum(axis=1) > 0
        act_pattern = self.a_pattern[self._act_start :, :n_u].reshape(-1, 9, n_u)
        act_pattern[:, 0:3] = tripod[:, None, :]
        act_pattern[:, 3:9] = hexapod[:, None, :]
        if not np.all(self.a_pattern[:, :n_u].any(axis=1)):
            raise AssertionError("a constraint row does not depend on ΔU")  # construction bug
        angular_acceleration = (DOF_VELOCITY_FROM_INPUT.T @ limits.acceleration)[:4]
        if settings.angular_acceleration_max is not None:
            angular_acceleration = np.minimum(angular_acceleration,
                                              settings.angular_acceleration_max)
        change_bound = np.concatenate((dt * angular_acceleration, settings.translational_change))
        self._lb = np.concatenate((-np.tile(change_bound, hu),
                                   np.full(self.n_slack, -settings.slack_max)))
        self._ub = -self._lb
        self._h = np.zeros((self.n, self.n))
        neutral = np.kron(np.eye(hu), virtual_input_matrix(np.zeros(4)))
        h_max = float(np.max(np.diag(2.0 * neutral.T @ self._gram @ neutral
                                     + self._hessian_const)))
        self.slack_penalty = settings.slack_weight * h_max  # P of eq. 7.3
        self._h[n_u:, n_u:] = 2.0 * self.slack_penalty * np.eye(self.n_slack)
        self._g = np.zeros(self.n)
        self._lower = np.empty(self.m)
        self._upper = np.empty(self.m)

    # --- per step ----------------------------------------------------------------------------

    def linearise(self, x: np.ndarray) -> Linearisation:
        """Update the prediction model for one step: everything that depends on the pose.

        ``M(β)`` and the gravity offset ``c(β)`` (eq. 5.21-5.24 at the current angles), the
        DoF Jacobian ``J(w)`` (eq. 5.58) and the exact actuator lengths at the current pose.
        """
        d = x[KIN]
        position = dof_position(d)
        return Linearisation(
            m=virtual_input_matrix(d[:4]),
            offset=gravity_offset(d[:4], self.model.gravity),
            jacobian=dof_jacobian_sample(self.definition, position),
            lengths=actuator_lengths(self.definition, position),
            position=position,
        )

    def build(
        self,
        lin: Linearisation,
        x: np.ndarray,
        u_prev: np.ndarray,
        x_vehicle: np.ndarray,
        u_vehicle: np.ndarray,
    ) -> QpProblem:
        """Assemble the QP of one step (eq. 5.53-5.55, 7.2-7.3).

        Parameters
        ----------
        lin : Linearisation
            :meth:`linearise` of ``x``.
        x : numpy.ndarray
            (26,) model state ``x_S`` at the current step.
        u_prev : numpy.ndarray
            (9,) the input sent in the previous step ``u_S[k−1]``.
        x_vehicle : numpy.ndarray
            (12,) the vehicle's vestibular state.
        u_vehicle : numpy.ndarray
            (Hp, 6) predicted vehicle inputs ``[ω_V; f_V]`` for steps 1..Hp.

        Returns
        -------
        QpProblem
            Arrays owned by this builder and overwritten by the next call.
        """
        hu, n_u = self.horizons.control, self.n_u
        m = lin.m
        v_0 = m @ u_prev
        v_0[3:6] += lin.offset
        # H = 2 (Nᵀ G N + κᵀSκ + T) with N = I ⊗ M, via two reshaped products.
        gram_n = (self._gram.reshape(-1, hu, N_VIRTUAL) @ m).reshape(-1, n_u)  # G N
        nt_g_n = (gram_n.T.reshape(n_u, hu, N_VIRTUAL) @ m).reshape(n_u, n_u)
        hessian = 2.0 * nt_g_n + self._hessian_const
        self._h[:n_u, :n_u] = 0.5 * (hessian + hessian.T)
        w = self._gradient_map @ np.concatenate((x, v_0, -u_vehicle.ravel(), -x_vehicle))
        self._g[:n_u] = 2.0 * (w.reshape(hu, N_VIRTUAL) @ m).ravel() \
            + self._gradient_u_prev @ u_prev
        # Constraint rows: constant ones have their coefficients already; actuator rows J·(·).
        z = np.concatenate((x[KIN], u_prev))
        free = self._free @ z
        j = lin.jacobian
        act = self._act_start
        coefficient = (j @ self._act_coef) * self._act_scale[:, :, None]
        self._a[act:, :n_u] = coefficient.reshape(-1, n_u)
        act_free = (self._act_free @ z) @ j.T
        act_free[self._act_is_stroke] += lin.lengths - self._mid_stroke - j @ lin.position
        free[act:] = (act_free * self._act_scale).ravel()
        np.subtract(-self._bound, free, out=self._lower)
        np.subtract(self._bound, free, out=self._upper)
        return QpProblem(
            h=self._h, g=self._g, a=self._a, lower=self._lower, upper=self._upper,
            lb=self._lb, ub=self._ub, diagonal_tail=self.n_slack, a_pattern=self.a_pattern,
        )

    def inputs(self, u_prev: np.ndarray, solution: np.ndarray) -> np.ndarray:
        """Return the planned inputs ``u_S[k, 1..Hu]`` (Hu, 9) of a solution ``[ΔU; η]``."""
        changes = solution[: self.n_u].reshape(self.horizons.control, N_INPUT)
        return u_prev + np.cumsum(changes, axis=0)

    def predict(
        self, lin: Linearisation, x: np.ndarray, u_prev: np.ndarray, changes: np.ndarray
    ) -> np.ndarray:
        """Predicted outputs ``Y_S[k, 1..Hp]`` (Hp, 20) for input changes ΔU (eq. 5.44)."""
        v_0 = lin.m @ u_prev
        v_0[3:6] += lin.offset
        delta_v = changes[: self.n_u].reshape(self.horizons.control, N_INPUT) @ lin.m.T
        y = self.psi @ x + self.theta_0 @ v_0 + self.theta_delta @ delta_v.ravel()
        return y.reshape(self.horizons.prediction, N_OUTPUT)

    def slack_usage(self, solution: np.ndarray) -> dict[str, float]:
        """Largest |η| per soft family (fraction of the limit) of a solution."""
        return {
            family.name: float(np.max(np.abs(solution[family.slack]), initial=0.0))
            for family in self.families
            if family.slack is not None
        }


@dataclass(frozen=True, eq=False)
class Linearisation:
    """What changes with the pose at each step (held over the horizon).

    Attributes
    ----------
    m : numpy.ndarray
        (15, 9) virtual-input matrix ``M(β)``.
    offset : numpy.ndarray
        (3,) gravity linearisation offset ``c(β)`` [m/s²].
    jacobian : numpy.ndarray
        (9, 9) ``∂q/∂w`` at the current pose (eq. 5.58).
    lengths : numpy.ndarray
        (9,) actuator lengths at the current pose [m].
    position : numpy.ndarray
        (9,) the current DoF positions ``w_S`` [m, rad].
    """

    m: np.ndarray
    offset: np.ndarray
    jacobian: np.ndarray
    lengths: np.ndarray
    position: np.ndarray


def _input(step: int, hu: int) -> tuple[np.ndarray, np.ndarray]:
    """``u_step = u_prev + Σ_{l ≤ min(step, Hu)} Δu_l``: (9, 9 Hu) on ΔU, (9, 23) free."""
    coef = np.zeros((N_INPUT, N_INPUT * hu))
    for block in range(min(step, hu)):
        coef[:, block * N_INPUT : (block + 1) * N_INPUT] = np.eye(N_INPUT)
    free = np.zeros((N_INPUT, _N_KIN + N_INPUT))
    free[:, _N_KIN:] = np.eye(N_INPUT)
    return coef, free


def _change(step: int, hu: int) -> np.ndarray:
    """``Δu_step`` (zero beyond Hu) as a map of ΔU (9, 9 Hu)."""
    coef = np.zeros((N_INPUT, N_INPUT * hu))
    if step <= hu:
        coef[:, (step - 1) * N_INPUT : step * N_INPUT] = np.eye(N_INPUT)
    return coef


def _prediction_maps(
    model: PredictionModel, hp: int, hu: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Ψ`` (20 Hp, 26), ``Θ_0`` (20 Hp, 15), ``Θ_Δ`` (20 Hp, 15 Hu) of the virtual model.

    ``Y_S[i] = C x_i + D̄ v_i``, ``x_{i+1} = A_d x_i + B̄_d v_i`` with
    ``v_i = v_0 + Σ_{l ≤ min(i, Hu)} Δv_l`` (eq. 5.42-5.44 in virtual inputs).
    """
    a, b, c, d = model.a_d, model.b_d, model.c_pred, model.d_virtual
    psi = np.empty((hp, N_OUTPUT, N_STATE))
    theta_0 = np.empty((hp, N_OUTPUT, N_VIRTUAL))
    theta_delta = np.empty((hp, N_OUTPUT, N_VIRTUAL * hu))
    x_x, x_0, x_delta = np.eye(N_STATE), np.zeros((N_STATE, N_VIRTUAL)), \
        np.zeros((N_STATE, N_VIRTUAL * hu))
    selected = np.zeros((N_VIRTUAL, N_VIRTUAL * hu))
    for i in range(hp):
        if i < hu:
            selected[:, i * N_VIRTUAL : (i + 1) * N_VIRTUAL] = np.eye(N_VIRTUAL)
        psi[i] = c @ x_x
        theta_0[i] = c @ x_0 + d
        theta_delta[i] = c @ x_delta + d @ selected
        x_x, x_0, x_delta = a @ x_x, a @ x_0 + b, a @ x_delta + b @ selected
    return (psi.reshape(-1, N_STATE), theta_0.reshape(-1, N_VIRTUAL),
            theta_delta.reshape(-1, N_VIRTUAL * hu))


def vehicle_maps(model: PredictionModel, hp: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``Ψ_V`` (6 Hp, 12), ``Γ_V`` (6 Hp, 6 Hp): the reference ``ŷ_V = Ψ_V x_V + Γ_V U_V``.

    The vehicle's percepts over Hp from its vestibular state ``x_V`` and inputs ``U_V`` (the
    rows ``[ω_V; f_V]`` of steps 1..Hp), with the Euler-discretised models of eq. 5.11, 5.32.
    """
    a, b = model.vehicle_a_d, model.vehicle_b_d
    c, d = model.vehicle_c, model.vehicle_d
    n = a.shape[0]
    psi = np.empty((hp, N_PERCEIVED, n))
    gamma = np.zeros((hp, N_PERCEIVED, N_PERCEIVED * hp))
    x_x, x_u = np.eye(n), np.zeros((n, N_PERCEIVED * hp))
    for i in range(hp):
        psi[i] = c @ x_x
        gamma[i] = c @ x_u
        gamma[i][:, i * N_PERCEIVED : (i + 1) * N_PERCEIVED] += d
        x_x = a @ x_x
        x_u = a @ x_u
        x_u[:, i * N_PERCEIVED : (i + 1) * N_PERCEIVED] += b
    return psi.reshape(-1, n), gamma.reshape(-1, N_PERCEIVED * hp)
