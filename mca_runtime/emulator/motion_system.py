"""The emulated motion system: follows commands within the simulator limits, else holds.

:class:`MotionSystem` is the simulator half of :mod:`mca_runtime.emulator.server` without the
network: the state machine IDLE → FOLLOWING → HOLD / ESTOP of
:class:`~mca_runtime.link.protocol.SimulatorState` and the actual pose.

* While FOLLOWING, each command is checked with
  :func:`~mca_runtime.simulator.workspace.check_sample`
  against every DoF limit (Table 2.2) and every actuator stroke, velocity and acceleration
  limit (nonlinear inverse kinematics, :func:`~mca_runtime.simulator.actuators.actuator_sample`). A
  command within the limits becomes the actual pose: ideal tracking, no servo dynamics are
  modelled. A block of commands (lockstep, :meth:`MotionSystem.execute_block`) is checked at
  once with the vectorised :func:`~mca_runtime.simulator.workspace.check_workspace` (same rules) and
  followed up to the first command beyond a limit.
* A command beyond a limit — or with a NaN or infinite value, reported like a violation of
  that DoF — is not executed and the system goes to the safe state HOLD: it stays where it
  is, with velocity and acceleration zero. This is the stop of the thesis' workspace
  supervision (ch. 3.5) without its braking phase; it is latched until :meth:`reset` (or a
  new :meth:`start`), after which the next valid command is followed directly (a real
  system would fade in, ch. 3.5).
* :meth:`emergency_stop` latches ESTOP: pose held, commands ignored, :meth:`start` refused
  by the emulator until :meth:`reset`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mca_runtime.link.protocol import LEVEL_NAMES, SimulatorState
from mca_runtime.motion import DOF_NAMES, N_DOF, SimCommand
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.workspace import Violation, check_sample, check_workspace

__all__ = ["MotionSystem", "NonFiniteValue"]

_NEUTRAL = (0.0,) * N_DOF


@dataclass(frozen=True)
class NonFiniteValue:
    """A command value that is NaN or infinite (reported like a :class:`Violation`)."""

    sample: int
    subject: str
    level: str
    value: float
    limit: float = math.nan
    usage: float = math.inf

    def __str__(self) -> str:
        return f"sample {self.sample}: {self.subject} {self.level} is {self.value} (not finite)"


class MotionSystem:
    """State and actual pose of the emulated simulator (lifecycle: one emulator).

    Parameters
    ----------
    simulator : SimulatorDefinition
        Whose limits are enforced.
    """

    def __init__(self, simulator: SimulatorDefinition) -> None:
        self.simulator = simulator
        self.state = SimulatorState.IDLE
        self.pose: tuple[float, ...] = _NEUTRAL
        """Actual pose, order ``DOF_NAMES`` [m, rad]."""
        self.t = 0.0
        """Time of the command that set the pose [s]."""

    def start(self, t: float) -> None:
        """Begin a drive at time ``t`` [s]: neutral pose, FOLLOWING (unless ESTOP)."""
        self.pose, self.t = _NEUTRAL, t
        if self.state != SimulatorState.ESTOP:
            self.state = SimulatorState.FOLLOWING

    def stop(self) -> None:
        """End the drive: IDLE (an ESTOP stays latched)."""
        if self.state != SimulatorState.ESTOP:
            self.state = SimulatorState.IDLE

    def reset(self, driving: bool) -> None:
        """Clear HOLD or ESTOP: FOLLOWING while a drive runs, else IDLE."""
        if self.state in (SimulatorState.HOLD, SimulatorState.ESTOP):
            self.state = SimulatorState.FOLLOWING if driving else SimulatorState.IDLE

    def emergency_stop(self) -> None:
        """Latch ESTOP: the pose is held until :meth:`reset`."""
        self.state = SimulatorState.ESTOP

    def execute(
        self, command: SimCommand, sample: int
    ) -> tuple[bool, Violation | NonFiniteValue | None]:
        """Follow ``command`` if FOLLOWING and within every limit.

        Parameters
        ----------
        command : SimCommand
        sample : int
            Index reported in the violation (the vehicle sample the command answers).

        Returns
        -------
        executed : bool
        violation : Violation or NonFiniteValue or None
            The limit used most if the command is beyond one (the system is then in HOLD);
            ``None`` if executed or not following.
        """
        if self.state != SimulatorState.FOLLOWING:
            return False, None
        pos, vel, acc = command.pos.tolist(), command.vel.tolist(), command.acc.tolist()
        values = pos + vel + acc
        if all(math.isfinite(v) for v in values):
            states = actuator_sample(self.simulator, pos, vel, acc)
            violation = check_sample(self.simulator, pos, vel, acc, states).violation
            if violation is not None:
                violation = dataclasses.replace(violation, sample=sample)
        else:
            index = next(i for i, v in enumerate(values) if not math.isfinite(v))
            level, dof = divmod(index, N_DOF)
            violation = NonFiniteValue(sample, DOF_NAMES[dof], LEVEL_NAMES[level], values[index])
        if violation is None:
            self.pose, self.t = tuple(pos), command.t
            return True, None
        self.state = SimulatorState.HOLD
        return False, violation

    def execute_block(
        self, t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, first_sample: int
    ) -> tuple[int, Violation | NonFiniteValue | None]:
        """Follow a block of commands, in order, up to the first beyond a limit.

        Parameters
        ----------
        t : numpy.ndarray
            Shape (n,): command times [s].
        pos, vel, acc : numpy.ndarray
            Shape (n, 9): the commands [m, rad; m/s, rad/s; m/s², rad/s²].
        first_sample : int
            Vehicle sample the first command answers (command i answers ``first_sample + i``;
            reported in the violation).

        Returns
        -------
        executed : int
            How many commands were followed (the first ones); the pose is the last of them.
        violation : Violation or NonFiniteValue or None
            Of command ``executed``, the first one beyond a limit (the system is then in
            HOLD); ``None`` if all were executed or the system is not following.
        """
        if self.state != SimulatorState.FOLLOWING:
            return 0, None
        values = np.concatenate((pos, vel, acc), axis=1)
        finite = np.isfinite(values).all(axis=1)
        stop = t.shape[0] if finite.all() else int(np.argmin(finite))
        violation: Violation | NonFiniteValue | None = None
        if stop:
            check = check_workspace(self.simulator, pos[:stop], vel[:stop], acc[:stop])
            if check.first_violation is not None:
                stop = check.first_violation.sample
                violation = dataclasses.replace(check.first_violation,
                                                sample=first_sample + stop)
        if violation is None and stop < t.shape[0]:
            index = int(np.argmin(np.isfinite(values[stop])))
            level, dof = divmod(index, N_DOF)
            violation = NonFiniteValue(first_sample + stop, DOF_NAMES[dof], LEVEL_NAMES[level],
                                       float(values[stop, index]))
        if stop:
            self.pose, self.t = tuple(pos[stop - 1].tolist()), float(t[stop - 1])
        if violation is not None:
            self.state = SimulatorState.HOLD
        return stop, violation
