"""A readable report on a simulator definition: limits, strokes, excursions, conditioning.

What ``cuelab sim check`` prints. It shows that the definition behaves as a simulator
should: the neutral pose inside (ideally in the middle of) every stroke, every single-DoF
excursion to its Table 2.2 limit within the actuator limits, which combined excursions are
not, and how well conditioned the Jacobian is (no internal singularity, eq. 2.40).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from mca_runtime.exceptions import SimulatorDefinitionError
from mca_runtime.motion import DOF_NAMES
from mca_runtime.simulator.actuators import actuator_lengths, twist_jacobians
from mca_runtime.simulator.definition import ANGULAR_DOFS, SimulatorDefinition
from mca_runtime.simulator.workspace import LEVELS, check_workspace

__all__ = ["simulator_report"]

N_POSES = 20000
"""Random poses in the Table 2.2 box for the condition-number range (seed 0)."""

SINGULAR_CONDITION = 1e6
"""A reachable pose whose Jacobian condition number exceeds this is reported singular."""


def simulator_report(definition: SimulatorDefinition) -> list[str]:
    """Return the report as lines of text (units in every line).

    Raises
    ------
    SimulatorDefinitionError
        If the Jacobian of a mechanism is singular at a reachable random pose.
    """
    lines = [
        f"simulator {definition.name!r}: {definition.description}",
        f"  file {definition.source}",
        f"  sha256 {definition.sha256}",
        f"  gravity {definition.gravity} m/s²; CRP H r_H,CRP = "
        f"[{', '.join(f'{v:g}' for v in definition.crp)}] m",
        "",
        "DoF limits (Table 2.2)      position      velocity   acceleration",
    ]
    limits = definition.dof_limits
    for k, name in enumerate(DOF_NAMES):
        angular = name in ANGULAR_DOFS
        scale = 180 / math.pi if angular else 1.0
        units = ("°", "°/s", "°/s²") if angular else ("m", "m/s", "m/s²")
        values = (limits.position[k], limits.velocity[k], limits.acceleration[k])
        cells = [f"{v * scale:g} {u}" for v, u in zip(values, units, strict=True)]
        lines.append(f"  {name:<22} {'±' + cells[0]:>10}  {cells[1]:>12}  {cells[2]:>13}")
    lines += ["", *_actuator_lines(definition), "", *_single_dof_lines(definition)]
    lines += ["", *_combined_lines(definition), "", *_condition_lines(definition)]
    lines += ["", f"OK: {definition.source.name} is a valid simulator definition"]
    return lines


def _actuator_lines(definition) -> list[str]:
    lines = ["actuators at the neutral pose"]
    for actuators in (definition.tripod, definition.hexapod):
        lines.append(
            f"  {actuators.mechanism}: stroke [{actuators.length_min:.4f}, "
            f"{actuators.length_max:.4f}] m, |velocity| ≤ {actuators.velocity_max} m/s, "
            f"|acceleration| ≤ {actuators.acceleration_max} m/s²"
        )
        for label, length in zip(actuators.labels, actuators.neutral_lengths, strict=True):
            offset_mm = 1000 * (length - actuators.mid_stroke)
            lines.append(
                f"    {label:<24}  {length:8.4f} m       "
                f"{100 * (length - actuators.length_min) / (2 * actuators.half_stroke):5.1f} % "
                f"of stroke   {offset_mm:+7.2f} mm from mid-stroke"
            )
    return lines


def _single_dof_lines(definition) -> list[str]:
    limits = definition.dof_limits
    cases = []  # (pos, vel, acc) rows: +pos, -pos, +vel, +acc per DoF
    for k in range(9):
        for level, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (2, 1.0)):
            row = np.zeros((3, 9))
            row[level, k] = sign * limits.level(level)[k]
            cases.append(row)
    cases = np.array(cases)
    check = check_workspace(definition, cases[:, 0], cases[:, 1], cases[:, 2])
    usage = check.actuator_usage.max(axis=(1, 2)).reshape(9, 4)
    lines = [
        "single-DoF excursions to the Table 2.2 limit (others neutral): peak fraction of the",
        "actuator limits used (position excursion: stroke; velocity/acceleration from neutral)",
        "  DoF              +position  -position   velocity  acceleration",
    ]
    for name, row in zip(DOF_NAMES, usage, strict=True):
        verdict = "ok" if np.all(row <= 1.0) else "EXCEEDS an actuator limit"
        cells = "".join(f"{100 * u:9.1f} %" for u in row)
        lines.append(f"  {name:<15}{cells}   {verdict}")
    return lines


def _combined_lines(definition) -> list[str]:
    lines = ["combined excursions: worst corner of the Table 2.2 box (all DoFs of a mechanism"]
    lines.append("at ± their limit together, others neutral), per level")
    for mechanism, dofs in (("tripod", slice(0, 3)), ("hexapod", slice(3, 9))):
        corners = np.array(list(itertools.product([1.0, -1.0], repeat=dofs.stop - dofs.start)))
        for level, level_name in enumerate(LEVELS):
            states = np.zeros((3, len(corners), 9))
            states[level, :, dofs] = corners * definition.dof_limits.level(level)[dofs]
            check = check_workspace(definition, *states)
            worst = int(np.argmax(check.actuator_usage.max(axis=(1, 2))))
            signs = "".join("+" if s > 0 else "-" for s in corners[worst])
            if check.in_limits[worst]:
                lines.append(f"  {mechanism} {level_name} {signs}: within all actuator limits")
                continue
            one = check_workspace(definition, *(s[worst : worst + 1] for s in states))
            violation = str(one.first_violation).split(": ", 1)[1]
            lines.append(f"  {mechanism} {level_name} {signs}: {violation}")
    return lines


def _condition_lines(definition) -> list[str]:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.0, 1.0, (N_POSES, 9)) * definition.dof_limits.position
    lengths = actuator_lengths(definition, pos)
    tripod, hexapod = twist_jacobians(definition, pos)
    lines = [
        f"Jacobian condition number over {N_POSES} random poses in the Table 2.2 box",
        "(twist Jacobian, eq. 2.28; angular columns divided by the mean upper-joint radius)",
    ]
    for actuators, jacobian, columns, angular in (
        (definition.tripod, tripod, [0, 1, 5], [False, False, True]),  # planar: ṙx, ṙy, ωz
        (definition.hexapod, hexapod, slice(None), [False] * 3 + [True] * 3),
    ):
        radius = np.linalg.norm(actuators.upper[:, :2], axis=1).mean() or 1.0  # [m]
        condition = np.linalg.cond(jacobian[:, :, columns] * np.where(angular, 1 / radius, 1.0))
        rows = slice(0, 3) if actuators.mechanism == "tripod" else slice(3, 9)
        reachable = np.all(
            (lengths[:, rows] >= actuators.length_min) & (lengths[:, rows] <= actuators.length_max),
            axis=1,
        )
        if not np.all(
            np.isfinite(condition[reachable]) & (condition[reachable] < SINGULAR_CONDITION)
        ):
            worst = int(
                np.flatnonzero(reachable)[
                    np.argmax(np.nan_to_num(condition[reachable], nan=np.inf))
                ]
            )
            raise SimulatorDefinitionError(
                f"{definition.source.name}: {actuators.mechanism}: the Jacobian is singular "
                f"(condition number {condition[worst]:.3g}) at the reachable pose "
                f"{np.array2string(pos[worst], precision=3)} [m, rad] (eq. 2.40)"
            )
        if reachable.any():
            inside = condition[reachable]
            span = f"{inside.min():.2f}-{inside.max():.2f} within the strokes "
            span += f"({reachable.sum()} poses)"
        else:
            span = "no random pose is within the strokes"
        lines.append(
            f"  {actuators.mechanism}: {span}; at most {condition.max():.2f} over the whole box"
        )
    return lines
