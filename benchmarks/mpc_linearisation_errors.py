"""Errors of the MPC's linearised actuator predictions against the inverse kinematics.

The measurement behind the safety margins of ``protocols/mca/mpc.toml`` (cf. thesis Table 5.1,
eq. 5.72-5.73). MCA_MPC runs over a manoeuvre; at every ``--every``-th step the planned
inputs are integrated over the constraint horizon (the kinematic states are exact
integrators), and the actuator strokes, velocities and accelerations the QP predicts
(``q_1 + J (w_i − w_1)``, ``J ẇ_i``, ``J ẅ_i`` with J at the current pose) are compared with
the nonlinear inverse kinematics of the same DoF trajectory. Printed per mechanism and
level: the maximum error ε_max (eq. 5.72) and the mean over steps of the per-step maximum
ε_avg (eq. 5.73), relative to the half-stroke, the velocity limit and the acceleration limit
(the units of the margins), for several horizon lengths.

Run: ``.venv/bin/python benchmarks/mpc_linearisation_errors.py [--manoeuvre thesis-urban]
[--every 5] [--horizons 10,30,50]``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from tqdm import tqdm

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca
from mca_runtime.mpc.model import KIN, dof_acceleration, dof_position, dof_velocity
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--manoeuvre", default="thesis-urban")
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--horizons", default="10,30,50")
    args = parser.parse_args()
    horizons = [int(h) for h in args.horizons.split(",")]
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(args.manoeuvre)
    mca = make_mca("mpc", definition, {}, vehicle)
    qp = mca.qp
    mechanisms = (definition.tripod, definition.hexapod)
    limits = np.array([[m.half_stroke, m.velocity_max, m.acceleration_max]
                       for m in mechanisms for _ in range(m.n)]).T  # (3, 9)
    a_kin, b_kin = qp.model.a_d[KIN, KIN], qp.model.b_d[KIN, 6:]
    longest = max(horizons)
    per_step = []  # (steps, 3 levels, 9 actuators, horizons): max error over i <= Hc
    mca.reset()
    for k in tqdm(range(vehicle.n), file=sys.stderr, mininterval=0.5):
        mca.step(vehicle.sample(k))
        if k % args.every:
            continue
        x, u_prev = mca._x.copy(), mca._u_prev.copy()
        plan = mca.planned_inputs[1:]
        lin = qp.linearise(x)
        d = x[KIN].copy()
        pos, vel, acc = [], [], []
        for i in range(longest):
            u = plan[min(i, len(plan) - 1)]
            pos.append(dof_position(d))
            vel.append(dof_velocity(d, u))
            acc.append(dof_acceleration(u, u_prev))
            d, u_prev = a_kin @ d + b_kin @ u, u
        pos, vel, acc = np.array(pos), np.array(vel), np.array(acc)
        true = actuator_states(definition, pos, vel, acc)
        j = lin.jacobian
        errors = np.stack((
            np.abs(lin.lengths + (pos - pos[0]) @ j.T - true.length),
            np.abs(vel @ j.T - true.vel),
            np.abs(acc @ j.T - true.acc),
        ))  # (3, Hc, 9)
        per_step.append([errors[:, :h].max(axis=1) for h in horizons])
    table = np.array(per_step)  # (steps, horizons, 3, 9)
    relative = table / limits[None, None]
    print(f"{args.manoeuvre}: {table.shape[0]} planned trajectories; errors relative to "
          "half-stroke / velocity limit / acceleration limit [%]")
    print(f"{'Hc':>4} {'mechanism':<9} {'level':<13} {'eps_max':>8} {'eps_avg':>8}")
    for h, horizon in enumerate(horizons):
        for name, cols in (("tripod", slice(0, 3)), ("hexapod", slice(3, 9))):
            for level, label in enumerate(("stroke", "velocity", "acceleration")):
                values = relative[:, h, level, cols].max(axis=1)
                print(f"{horizon:>4} {name:<9} {label:<13} {100 * values.max():8.3f} "
                      f"{100 * values.mean():8.3f}")


if __name__ == "__main__":
    main()
