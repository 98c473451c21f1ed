"""Workspace supervision: the commanded motion never leaves the simulator's limits (ch. 3.7.1).

The filter MCA computes a *desired* trajectory ``w_d, ẇ_d, ẅ_d`` for the nine DoFs; the
supervisor turns it into the command. It is the cascade control of ch. 3.7.1 / Fig. 3.9,
run separately for the two subsystems (tripod: DoFs 0-2 and actuators 0-2; hexapod: DoFs
3-8 and legs 0-5 — their limits are independent, the hexapod's legs live in T):

``normal``
    The command tracks the desired trajectory: ``a = ẅ_d + k_p e + k_v ė`` (errors of the
    previous sample) integrated with :func:`~mca_runtime.filter.sections.integrate`, so position,
    velocity and acceleration stay consistent. Without an intervention ``e = 0`` and the
    command *is* the desired trajectory.
``stop``
    A stop trajectory brings the subsystem to rest: constant deceleration ``-v₀ / t_s`` on
    every DoF (a straight line in DoF space), ``t_s`` a whole number of samples.
``hold``
    At rest for ``t_hold``.
``fade``
    Back into the desired motion along the blend ``w_h + λ(t) (w_d(t) - w_h)`` with a
    quintic ``λ`` from 0 to 1 over ``t_fade`` (zero slope and curvature at both ends), tracked
    like the desired trajectory with the feed-forward ``(ẇ_ref,k - ẇ_ref,k-1) / T``; then
    ``normal``.

Every sample, in ``normal`` and ``fade``, the *candidate* command is accepted only if

1. it is within every DoF limit (Table 2.2) and, by the inverse kinematics
   (:func:`~mca_runtime.simulator.actuators.actuator_sample`), every actuator's stroke, velocity and
   acceleration limit, each reduced by a planning margin; and
2. a stop from it is possible: the stop time ``t_s`` is the shortest that keeps the DoF and
   actuator accelerations of the stop within their limits, and the whole stop — not only its
   end — must stay within every stroke and velocity limit.

Otherwise the subsystem stops from its *current* command, whose stop was verified when it
was accepted; so the command can always be brought to rest within the limits, and it never
exceeds a limit. The stop is verified with bounds that hold along the whole stop, not with
samples of it: along the line ``w(σ) = w₀ + v₀ σ``, ``σ ∈ [0, t_s / 2]``, every actuator
length ``Q(σ)`` has ``|Q''| ≤ c(v₀)`` with (for a leg ``d = r + R u - l``, ``q = |d|``)::

    Q'' = nᵀ (ω' × a + ω × (ω × a)) + (|d'|² - Q'²) / q
    c   = |a| (|ω'| + |ω|²) + (|ṙ| + |ω| |a|)² / q_min

where ``|ω| ≤ Σ|β̇|`` (the columns of the Cardan-rate Jacobian, eq. A.18, are unit vectors),
``|ω'| ≤ |φ̇| (|θ̇| + |ψ̇|) + |θ̇| |ψ̇|`` (``ω' = J̇_ω β̇``; 0 for the tripod's single axis),
``|a| = |u|`` the arm of the upper joint and ``q_min`` the stroke's lower end. With
``σ = t_s (τ - τ²/2)``, ``τ = t / t_s``, the actuator's length, velocity and acceleration
over the stop satisfy::

    Q ∈ [q₀ + min(0, q̇₀ t_s/2) - c t_s²/8,  q₀ + max(0, q̇₀ t_s/2) + c t_s²/8]
    |q̇| = |(1 - τ) Q'| ≤ |q̇₀| + 0.1925 c t_s
    |q̈| = |(1 - τ)² Q'' - Q' / t_s| ≤ |q̇₀| / t_s + 1.5 c

This accounts for the coupling of the DoFs in actuator space (the stop is straight in DoF
coordinates, curved in actuator space); the DoFs themselves move monotonically during the
stop, so their end point and initial velocity bound them. The margins (default 1 %) only
absorb round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mca_runtime.filter.sections import integrate
from mca_runtime.mca import McaEvent
from mca_runtime.motion import DOF_NAMES
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.workspace import LEVELS

__all__ = ["MODES", "LimitHit", "SupervisionConfig", "WorkspaceSupervisor"]

MODES = ("normal", "stop", "hold", "fade")
"""Supervision modes of each subsystem (Fig. 3.9)."""

_STOP_VELOCITY_FACTOR = 0.1925  # max over τ of (1 - τ)(τ - τ²/2), rounded up
_SUBSYSTEMS = (("tripod", 0, 3), ("hexapod", 3, 9))


@dataclass(frozen=True)
class SupervisionConfig:
    """Parameters of the workspace supervision.

    Attributes
    ----------
    hold_time : float
        ``t_hold``: time at rest after a stop before fading back [s].
    fade_time : float
        Duration of the blend back into the desired motion [s].
    position_margin : float
        Fraction of each position limit (DoF position, half-stroke) kept free.
    velocity_margin : float
        Fraction of each velocity limit kept free.
    acceleration_margin : float
        Fraction of each acceleration limit kept free.
    tracking_frequency : float
        Natural frequency of the critically damped tracking loop [rad/s]
        (``k_p = ω²``, ``k_v = 2ω``).
    """

    hold_time: float
    fade_time: float
    position_margin: float
    velocity_margin: float
    acceleration_margin: float
    tracking_frequency: float


@dataclass(frozen=True)
class LimitHit:
    """The check that refused a candidate command (detail of a ``supervision_stop`` event).

    Attributes
    ----------
    subject : str
        DoF name or actuator label.
    level : str
        ``position`` (actuator: length), ``velocity`` or ``acceleration``.
    value : float
        The value found or predicted for the stop [SI].
    limit : float
        The limit it would cross, with its sign (actuators: ``q_min`` / ``q_max``) [SI].
    predicted : bool
        Whether ``value`` is a bound over the stop trajectory (the candidate itself is within
        the limits) rather than a value of the candidate.
    """

    subject: str
    level: str
    value: float
    limit: float
    predicted: bool


class _Mechanism:
    """Limits (with planning margins) and geometry of one subsystem, as Python floats.

    The candidate check runs over flat tables of all its values — DoF position, velocity,
    acceleration, then actuator length, velocity, acceleration — so that one list
    comprehension finds the largest usage of a planning limit.
    """

    def __init__(
        self, definition: SimulatorDefinition, name: str, start: int, stop: int,
        config: SupervisionConfig,
    ) -> None:
        actuators = getattr(definition, name)
        limits = definition.dof_limits
        keep = (1.0 - config.position_margin, 1.0 - config.velocity_margin,
                1.0 - config.acceleration_margin)
        self.name, self.start, self.stop = name, start, stop
        dof_names = DOF_NAMES[start:stop]
        dof_limits = [[float(x) for x in limits.level(level)[start:stop]] for level in range(3)]
        self.p_max = dof_limits[0]
        self.p_plan, self.a_plan = (
            [keep[level] * x for x in dof_limits[level]] for level in (0, 2)
        )
        self.q_mid, self.q_min, self.q_max = (
            actuators.mid_stroke, actuators.length_min, actuators.length_max)
        self.q_half_plan = keep[0] * actuators.half_stroke
        self.qd_max, self.qdd_max = actuators.velocity_max, actuators.acceleration_max
        self.qd_plan = keep[1] * actuators.velocity_max
        self.qdd_plan = keep[2] * actuators.acceleration_max
        self.arms = [float(math.sqrt(x * x + y * y + z * z)) for x, y, z in actuators.upper]
        self.labels = actuators.labels
        n = actuators.n
        actuator_limits = (actuators.half_stroke, actuators.velocity_max,
                           actuators.acceleration_max)
        # flat tables of the candidate check
        self._centres = [0.0] * (3 * len(dof_names)) + [self.q_mid] * n + [0.0] * (2 * n)
        self._scales = [1.0 / (keep[level] * x) for level in range(3) for x in dof_limits[level]]
        self._scales += [1.0 / (keep[level] * actuator_limits[level])
                         for level in range(3) for _ in range(n)]
        self._bounds = [x for level in range(3) for x in dof_limits[level]]
        self._bounds += [actuator_limits[level] for level in range(3) for _ in range(n)]
        self._subjects = list(dof_names) * 3 + list(actuators.labels) * 3
        self._levels = [level for level in LEVELS for _ in dof_names]
        self._levels += [level for level in LEVELS for _ in range(n)]

    def curvature_bounds(self, v: list[float]) -> list[float]:
        """``c(v)`` of the module docstring for every actuator [m/s²]."""
        if self.name == "tripod":
            r_dot = math.hypot(v[0], v[1])
            w, w_dot = abs(v[2]), 0.0
        else:
            r_dot = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            roll, pitch, yaw = abs(v[3]), abs(v[4]), abs(v[5])
            w = roll + pitch + yaw
            w_dot = roll * (pitch + yaw) + pitch * yaw
        inv_q = 1.0 / self.q_min
        return [arm * (w_dot + w * w) + (r_dot + w * arm) ** 2 * inv_q for arm in self.arms]

    def verify(self, p, v, a, q, qd, qdd, dt: float) -> tuple[LimitHit | None, int]:
        """Check a candidate and plan its stop; return (first failed check or None, stop steps)."""
        values = [*p, *v, *a, *q, *qd, *qdd]
        usage = [abs(x - c) * k for x, c, k in zip(values, self._centres, self._scales,
                                                   strict=True)]
        peak = max(usage)
        if not peak <= 1.0 or math.isnan(sum(usage)):
            index = next(i for i, u in enumerate(usage) if not u <= 1.0)
            value = values[index]
            centre = self._centres[index]
            limit = centre + math.copysign(self._bounds[index], value - centre)
            return LimitHit(self._subjects[index], self._levels[index], value, limit, False), 0
        return self._plan_stop(p, v, q, qd, dt)

    def _stroke_hit(self, i: int, length: float) -> LimitHit:
        limit = self.q_max if length > self.q_mid else self.q_min
        return LimitHit(self.labels[i], "position", length, limit, True)

    def _plan_stop(self, p, v, q, qd, dt: float) -> tuple[LimitHit | None, int]:
        if not any(v):
            return None, 0
        c = self.curvature_bounds(v)
        t_stop = max([abs(x) / limit for x, limit in zip(v, self.a_plan, strict=True)])
        for i, rate in enumerate(qd):
            available = self.qdd_plan - 1.5 * c[i]
            if available <= 0.0:
                value = abs(rate) / dt + 1.5 * c[i]  # even a one-sample stop's bound
                return LimitHit(self.labels[i], "acceleration", value, self.qdd_max, True), 0
            t_stop = max(t_stop, abs(rate) / available)
        n = max(1, math.ceil(t_stop / dt - 1e-9))
        t_stop = n * dt
        half = 0.5 * t_stop
        for j, x in enumerate(v):
            end = p[j] + half * x
            if not abs(end) <= self.p_plan[j]:
                limit = math.copysign(self.p_max[j], end)
                return LimitHit(self._subjects[j], "position", end, limit, True), 0
        bulge = 0.125 * t_stop * t_stop
        rise = _STOP_VELOCITY_FACTOR * t_stop
        for i, length in enumerate(q):
            travel = half * qd[i]
            if travel > 0.0:
                high, low = length + travel + c[i] * bulge, length - c[i] * bulge
            else:
                high, low = length + c[i] * bulge, length + travel - c[i] * bulge
            if high - self.q_mid > self.q_half_plan:
                return self._stroke_hit(i, high), 0
            if self.q_mid - low > self.q_half_plan:
                return self._stroke_hit(i, low), 0
            peak_rate = abs(qd[i]) + c[i] * rise
            if peak_rate > self.qd_plan:
                label = self.labels[i]
                return LimitHit(label, "velocity", math.copysign(peak_rate, qd[i]),
                                math.copysign(self.qd_max, qd[i]), True), 0
        return None, n


class _Subsystem:
    """Mode and command state of one subsystem."""

    def __init__(self, mechanism: _Mechanism) -> None:
        self.mechanism = mechanism
        self.reset()

    def reset(self) -> None:
        size = self.mechanism.stop - self.mechanism.start
        self.mode = "normal"
        self.p, self.v, self.a = [0.0] * size, [0.0] * size, [0.0] * size
        self.ref_p, self.ref_v = [0.0] * size, [0.0] * size
        self.stop_steps = 0  # verified stop of the current command [samples]
        self.decel: list[float] = []
        self.left = 0  # samples left in stop / hold
        self.fade_k = 0
        self.hold_pose: list[float] = []
        self.saved: tuple = ()
        self.cause: dict[str, object] = {}  # the limit of the last stop (event details)


class WorkspaceSupervisor:
    """Turns the MCA's desired trajectory into a command within every limit (module docstring).

    Parameters
    ----------
    definition : SimulatorDefinition
    config : SupervisionConfig
    dt : float
        Sample time [s].
    """

    def __init__(
        self, definition: SimulatorDefinition, config: SupervisionConfig, dt: float
    ) -> None:
        self.definition, self.config, self.dt = definition, config, dt
        self._subsystems = [
            _Subsystem(_Mechanism(definition, name, start, stop, config))
            for name, start, stop in _SUBSYSTEMS
        ]
        self._kp = config.tracking_frequency**2
        self._kv = 2.0 * config.tracking_frequency
        self._hold_steps = max(1, round(config.hold_time / dt))
        self._fade_steps = max(1, round(config.fade_time / dt))

    def reset(self) -> None:
        """Neutral pose at rest, every subsystem in ``normal``."""
        for subsystem in self._subsystems:
            subsystem.reset()

    @property
    def modes(self) -> dict[str, str]:
        """Current mode of each subsystem (``tripod``, ``hexapod``)."""
        return {s.mechanism.name: s.mode for s in self._subsystems}

    def step(
        self, t: float, pos: list[float], vel: list[float], acc: list[float]
    ) -> tuple[list[float], list[float], list[float], list[McaEvent]]:
        """Advance one sample with the desired 9-DoF trajectory.

        Parameters
        ----------
        t : float
            Time of this sample [s] (for events).
        pos, vel, acc : list of 9 floats
            Desired DoF position, velocity, acceleration (order ``DOF_NAMES``).

        Returns
        -------
        pos, vel, acc : list of 9 floats
            The command.
        events : list of McaEvent
            ``supervision_stop`` / ``supervision_hold`` / ``supervision_fade``.
        """
        events: list[McaEvent] = []
        checked = []
        for subsystem in self._subsystems:
            if subsystem.mode in ("normal", "fade"):
                self._propose(subsystem, pos, vel, acc)
                checked.append(subsystem)
            else:
                self._advance(subsystem, t, events)
        if checked:
            p = self._subsystems[0].p + self._subsystems[1].p
            v = self._subsystems[0].v + self._subsystems[1].v
            a = self._subsystems[0].a + self._subsystems[1].a
            states = actuator_sample(self.definition, p, v, a)
            for subsystem in checked:
                if subsystem.mechanism.name == "tripod":
                    q, qd, qdd = states.tripod_length, states.tripod_vel, states.tripod_acc
                else:
                    q, qd, qdd = states.hexapod_length, states.hexapod_vel, states.hexapod_acc
                hit, steps = subsystem.mechanism.verify(
                    subsystem.p, subsystem.v, subsystem.a, q, qd, qdd, self.dt
                )
                if hit is None:
                    subsystem.stop_steps = steps
                else:
                    self._begin_stop(subsystem, t, hit, events)
        command = self._subsystems[0], self._subsystems[1]
        return (
            command[0].p + command[1].p,
            command[0].v + command[1].v,
            command[0].a + command[1].a,
            events,
        )

    # --- modes ----------------------------------------------------------------------------

    def _propose(self, subsystem: _Subsystem, pos, vel, acc) -> None:
        """Candidate command of a ``normal`` / ``fade`` subsystem (state kept to undo)."""
        m = subsystem.mechanism
        desired = pos[m.start:m.stop], vel[m.start:m.stop], acc[m.start:m.stop]
        subsystem.saved = (subsystem.p, subsystem.v, subsystem.a, subsystem.ref_p,
                           subsystem.ref_v, subsystem.fade_k, subsystem.mode)
        kp, kv, dt = self._kp, self._kv, self.dt
        if subsystem.mode == "fade":
            subsystem.fade_k += 1
            ref_p, ref_v = self._blend(subsystem, desired[0], desired[1])
            # the acceleration that changes the reference velocity exactly
            feed = [(new - old) / dt for new, old in zip(ref_v, subsystem.ref_v, strict=True)]
            if subsystem.fade_k >= self._fade_steps:
                subsystem.mode = "normal"
        else:
            ref_p, ref_v, feed = desired
        new_p, new_v, new_a = [], [], []
        for j in range(len(ref_p)):
            a = feed[j] + kp * (subsystem.ref_p[j] - subsystem.p[j]) + kv * (
                subsystem.ref_v[j] - subsystem.v[j])
            p, v = integrate(subsystem.p[j], subsystem.v[j], a, dt)
            new_p.append(p)
            new_v.append(v)
            new_a.append(a)
        subsystem.p, subsystem.v, subsystem.a = new_p, new_v, new_a
        subsystem.ref_p, subsystem.ref_v = list(ref_p), list(ref_v)

    def _blend(self, subsystem: _Subsystem, pos, vel) -> tuple[list[float], list[float]]:
        """Fade reference ``w_h + λ (w_d - w_h)`` with a quintic λ, and its velocity."""
        s = min(1.0, subsystem.fade_k / self._fade_steps)
        lam = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        lam_d = 30.0 * s * s * (1.0 - s) ** 2 / (self._fade_steps * self.dt)
        ref_p, ref_v = [], []
        for j, held in enumerate(subsystem.hold_pose):
            gap = pos[j] - held
            ref_p.append(held + lam * gap)
            ref_v.append(lam * vel[j] + lam_d * gap)
        return ref_p, ref_v

    def _begin_stop(
        self, subsystem: _Subsystem, t: float, hit: LimitHit, events: list[McaEvent]
    ) -> None:
        """Refuse the candidate: stop from the current (verified) command."""
        (subsystem.p, subsystem.v, subsystem.a, subsystem.ref_p, subsystem.ref_v,
         subsystem.fade_k, interrupted) = subsystem.saved
        steps = subsystem.stop_steps
        detail = {
            "subsystem": subsystem.mechanism.name,
            "subject": hit.subject,
            "level": hit.level,
            "value": float(hit.value),
            "limit": float(hit.limit),
            "predicted": hit.predicted,
            "interrupted": interrupted,
            "stop_time": steps * self.dt,
        }
        events.append(McaEvent(t, "supervision_stop", detail))
        subsystem.cause = {key: detail[key] for key in ("subsystem", "subject", "level", "limit")}
        subsystem.mode = "stop"
        subsystem.left = steps
        subsystem.decel = [-x / (steps * self.dt) for x in subsystem.v] if steps else []
        self._advance(subsystem, t, events)

    def _advance(self, subsystem: _Subsystem, t: float, events: list[McaEvent]) -> None:
        """One sample of ``stop`` or ``hold``."""
        if subsystem.mode == "stop":
            if subsystem.left > 0:
                new = [integrate(p, v, a, self.dt) for p, v, a in
                       zip(subsystem.p, subsystem.v, subsystem.decel, strict=True)]
                subsystem.p = [p for p, _ in new]
                subsystem.a = list(subsystem.decel)
                subsystem.left -= 1
                subsystem.v = [v for _, v in new] if subsystem.left else [0.0] * len(new)
            else:  # stopped from rest
                subsystem.a = [0.0] * len(subsystem.p)
            if subsystem.left == 0:
                subsystem.mode, subsystem.left = "hold", self._hold_steps
                subsystem.hold_pose = list(subsystem.p)
                subsystem.stop_steps = 0
                events.append(McaEvent(t, "supervision_hold", {
                    **subsystem.cause, "pose": [float(x) for x in subsystem.p],
                    "hold_time": self._hold_steps * self.dt,
                }))
            return
        # hold
        subsystem.v = [0.0] * len(subsystem.p)
        subsystem.a = [0.0] * len(subsystem.p)
        subsystem.left -= 1
        if subsystem.left == 0:
            subsystem.mode, subsystem.fade_k = "fade", 0
            subsystem.ref_p, subsystem.ref_v = list(subsystem.p), list(subsystem.v)
            events.append(McaEvent(t, "supervision_fade", {
                **subsystem.cause, "fade_time": self._fade_steps * self.dt,
            }))
