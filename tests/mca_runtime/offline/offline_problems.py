"""Small MCA_OFF problems and an independent reference solver (not a test module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

import protocols
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import SimulatorDefinition, load_simulator
from mca_runtime.simulator.kinematics import angular_velocity, specific_force

T = 0.01
_TRIPOD_Y = "tripod_y      = { position = 0.75, velocity = 1.5, acceleration = 10 }"
_HEXAPOD_LIMITS = (
    "limits = { length_min = 1.1064, length_max = 1.7464, velocity_max = 2.0, "
    "acceleration_max = 42.0 }"
)


def tight_definition(folder: Path, tripod_y_acc: float = 1.0, leg_acc: float = 1.5,
                     name: str = "tight") -> SimulatorDefinition:
    """The DiM with a low tripod-y acceleration limit and low leg acceleration limits."""
    text = protocols.data_path("simulators", "dim.toml").read_text()
    assert _TRIPOD_Y in text and _HEXAPOD_LIMITS in text
    text = text.replace(_TRIPOD_Y, _TRIPOD_Y.replace("acceleration = 10",
                                                     f"acceleration = {tripod_y_acc}"))
    text = text.replace(_HEXAPOD_LIMITS, _HEXAPOD_LIMITS.replace("acceleration_max = 42.0",
                                                                 f"acceleration_max = {leg_acc}"))
    path = folder / f"{name}.toml"
    path.write_text(text)
    return load_simulator(path)


def step_reference(n: int, start: int = 2) -> np.ndarray:
    """y_V (n, 6): at rest, then a 3 m/s² lateral specific force and a 0.3 rad/s yaw rate."""
    reference = np.zeros((n, 6))
    reference[:, 2] = 9.81
    reference[start:, 1] = 3.0
    reference[start + 2 :, 5] = 0.3
    return reference


def _bounds(definition: SimulatorDefinition, margin: float) -> tuple[np.ndarray, np.ndarray]:
    keep = 1.0 - margin
    dof = definition.dof_limits
    low = [-keep * dof.position, -keep * dof.velocity, -keep * dof.acceleration]
    high = [keep * dof.position, keep * dof.velocity, keep * dof.acceleration]
    for mechanism in (definition.tripod, definition.hexapod):
        half = keep * mechanism.half_stroke
        for lo, hi in ((mechanism.mid_stroke - half, mechanism.mid_stroke + half),
                       (-keep * mechanism.velocity_max, keep * mechanism.velocity_max),
                       (-keep * mechanism.acceleration_max, keep * mechanism.acceleration_max)):
            low.append(np.full(mechanism.n, lo))
            high.append(np.full(mechanism.n, hi))
    return np.concatenate(low), np.concatenate(high)


def reference_solve(definition: SimulatorDefinition, reference: np.ndarray, q: np.ndarray,
                    r: np.ndarray, margin: float = 1e-3) -> tuple[np.ndarray, ...]:
    """Eq. 4.6 on the same grid, solved independently of MCA_OFF's code.

    Variables: the accelerations ``a[1..N-1]`` (a[0] = 0); positions and velocities by the
    discrete integration ``v[i] = v[i-1] + T a[i]``, ``p[i] = p[i-1] + T (v[i] + v[i-1])/2``
    from the neutral pose at rest; ``v[N-1] = 0`` as an equality. Cues and actuator states by
    the public kinematics functions, derivatives by central differences, SciPy's SLSQP;
    inequality constraints are added in rounds as they are violated (a cutting-plane loop
    until the solution satisfies all of them).

    Returns
    -------
    objective, pos, vel, acc
    """
    n = reference.shape[0]
    low, high = _bounds(definition, margin)
    accel_limit = np.tile((1.0 - margin) * definition.dof_limits.acceleration, n - 1)

    def integrate(x):  # x: (B, 9 (n - 1))
        a = np.concatenate([np.zeros((x.shape[0], 1, 9)), x.reshape(-1, n - 1, 9)], axis=1)
        v = np.cumsum(T * a, axis=1)
        p = np.concatenate([np.zeros((x.shape[0], 1, 9)),
                            np.cumsum(0.5 * T * (v[:, 1:] + v[:, :-1]), axis=1)], axis=1)
        return p, v, a

    def flat(x):
        return (z.reshape(-1, 9) for z in integrate(x))

    def objective(x):
        p, v, a = flat(x)
        y = np.column_stack([specific_force(definition, p, v, a), angular_velocity(p, v)])
        states = np.concatenate([p, v, a], axis=1)
        per_sample = np.sum(q * (y - np.tile(reference, (x.shape[0], 1))) ** 2, axis=1)
        per_sample += np.sum(r.reshape(-1) * states**2, axis=1)
        return per_sample.reshape(x.shape[0], n).sum(axis=1)

    def margins(x):
        p, v, a = flat(x)
        s = actuator_states(definition, p, v, a)
        values = np.concatenate([p, v, a, s.tripod_length, s.tripod_vel, s.tripod_acc,
                                 s.hexapod_length, s.hexapod_vel, s.hexapod_acc], axis=1)
        values = values.reshape(x.shape[0], n, -1)[:, 1:]
        return np.concatenate([high - values, values - low], axis=2).reshape(x.shape[0], -1)

    def at_rest(x):
        return integrate(x)[1][:, -1]

    def gradient(function, x, h=1e-6):
        step = np.eye(x.size) * h
        return ((function(x + step) - function(x - step)) / (2 * h)).T

    x = np.zeros(9 * (n - 1))
    active = np.zeros(0, dtype=int)
    bounds = list(zip(-accel_limit, accel_limit, strict=True))
    for _ in range(10):
        constraints = [{"type": "eq", "fun": lambda x: at_rest(x[None])[0],
                        "jac": lambda x: gradient(at_rest, x)}]
        if active.size:
            constraints.append({
                "type": "ineq",
                "fun": lambda x, rows=active: margins(x[None])[0][rows],
                "jac": lambda x, rows=active: gradient(lambda y: margins(y)[:, rows], x),
            })
        with threadpool_limits(limits=1, user_api="blas"):  # SLSQP's many small LAPACK calls
            result = minimize(lambda x: objective(x[None])[0], x,
                              jac=lambda x: gradient(objective, x), method="SLSQP",
                              bounds=bounds, constraints=constraints,
                              options={"ftol": 1e-13, "maxiter": 1000})
        assert result.success, result.message
        x = result.x
        violated = np.flatnonzero(margins(x[None])[0] < -1e-9)
        if violated.size == 0:
            p, v, a = integrate(x[None])
            return float(result.fun), p[0], v[0], a[0]
        active = np.union1d(active, violated)
    raise AssertionError("the cutting-plane loop did not end")


def excerpt(motion, start: float, stop: float, name: str = "excerpt"):
    """Samples ``start <= t < stop`` of a VehicleMotion as a drive of its own (t from 0)."""
    from dataclasses import replace

    part = slice(round(start / T), round(stop / T))
    return replace(
        motion, t=motion.t[part] - motion.t[part][0], f=motion.f[part],
        omega=motion.omega[part], p=motion.p[part], heading=motion.heading[part],
        speed=motion.speed[part], s=motion.s[part], section=motion.section[part], name=name,
    )
