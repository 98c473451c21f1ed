"""Builders of the simulator, event and diagnostics messages of the recording format.

Each ``*_message`` function returns the JSON object of one message of a topic in
:mod:`ratings.recording.topics` (field names and units there), with Python floats so that the
encoded numbers round-trip exactly; each ``*_columns`` function the columns of n messages of a
sampled topic, for :meth:`ratings.recording.recorder.Recorder.write_block`. Rating messages are
built by :mod:`ratings.inputs.knob` and :mod:`ratings.inputs.leader_ratings`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mca_runtime.motion import SimCommand, VehicleSample
from ratings.exceptions import MessageError

__all__ = [
    "TrialEvent",
    "actuators_columns",
    "actuators_message",
    "command_columns",
    "command_message",
    "cues_columns",
    "cues_message",
    "diagnostics_message",
    "event_message",
    "vehicle_columns",
    "vehicle_message",
]


def _floats(name: str, value: Any, n: int) -> list[float]:
    array = np.asarray(value, dtype=float)
    if array.shape != (n,):
        raise MessageError(f"{name}: expected {n} values, got shape {array.shape}")
    return array.tolist()


def vehicle_message(sample: VehicleSample) -> dict[str, Any]:
    """Return the ``/vehicle/motion`` message of one vehicle sample."""
    return {
        "t": float(sample.t),
        "f": _floats("f", sample.f, 3),
        "omega": _floats("omega", sample.omega, 3),
        "p": _floats("p", sample.p, 3),
        "heading": float(sample.heading),
        "speed": float(sample.speed),
        "s": float(sample.s),
        "section": int(sample.section),
    }


def command_message(command: SimCommand) -> dict[str, Any]:
    """Return the ``/sim/command`` message of a 9-DoF command (order ``DOF_NAMES``)."""
    pos, vel, acc = (_floats(n, getattr(command, n), 9) for n in ("pos", "vel", "acc"))
    return {
        "t": float(command.t),
        "tripod": {"pos": pos[:3], "vel": vel[:3], "acc": acc[:3]},
        "hexapod": {"pos": pos[3:], "vel": vel[3:], "acc": acc[3:]},
    }


def cues_message(t: float, f: Any, omega: Any) -> dict[str, Any]:
    """Return the ``/sim/cues`` message: f [m/s²] and ω [rad/s] at the CRP in frame H."""
    return {"t": float(t), "f": _floats("f", f, 3), "omega": _floats("omega", omega, 3)}


def actuators_message(
    t: float,
    tripod_length: Any,
    tripod_vel: Any,
    tripod_acc: Any,
    hexapod_length: Any,
    hexapod_vel: Any,
    hexapod_acc: Any,
    in_limits: bool,
) -> dict[str, Any]:
    """Return the ``/sim/actuators`` message: 3 tripod, 6 hexapod actuators [m, m/s, m/s²]."""
    return {
        "t": float(t),
        "tripod": {
            "length": _floats("tripod_length", tripod_length, 3),
            "vel": _floats("tripod_vel", tripod_vel, 3),
            "acc": _floats("tripod_acc", tripod_acc, 3),
        },
        "hexapod": {
            "length": _floats("hexapod_length", hexapod_length, 6),
            "vel": _floats("hexapod_vel", hexapod_vel, 6),
            "acc": _floats("hexapod_acc", hexapod_acc, 6),
        },
        "in_limits": bool(in_limits),
    }


def event_message(t: float, kind: str, detail: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Return a ``/trial/events`` message (kinds: ``ratings.recording.topics.EVENT_KINDS``)."""
    return {"t": float(t), "kind": str(kind), "detail": dict(detail or {})}


@dataclass(frozen=True)
class TrialEvent:
    """Something that happened during a trial (``/trial/events``).

    Attributes
    ----------
    t : float
        Time since trial start [s].
    kind : str
        Event kind, snake_case (``ratings.recording.topics.EVENT_KINDS`` lists the documented ones).
    detail : Mapping
        Kind-specific JSON-serialisable details.
    """

    t: float
    kind: str
    detail: Mapping[str, Any] = field(default_factory=dict)

    def message(self) -> dict[str, Any]:
        """Return the ``/trial/events`` message."""
        return event_message(self.t, self.kind, self.detail)


def diagnostics_message(t: float, step_ms: float, **extra: Any) -> dict[str, Any]:
    """Return a ``/mca/diagnostics`` message: step time [ms] plus scalar extras.

    Extras are scalars (number, string, boolean, None), e.g. ``solve_ms`` [ms],
    ``iterations``, ``status``, ``slack``, ``objective``, ``violation``; numpy scalars are
    converted to Python scalars.
    """
    scalars = {k: v.item() if isinstance(v, np.generic) else v for k, v in extra.items()}
    return {"t": float(t), "step_ms": float(step_ms), **scalars}


# --- columns of n samples (Recorder.write_block) -------------------------------------------


def vehicle_columns(t: Any, f: Any, omega: Any, p: Any, heading: Any, speed: Any, s: Any,
                    section: Any) -> dict[str, Any]:
    """Return the ``/vehicle/motion`` columns of n samples (arrays (n,) and (n, 3))."""
    return {"t": t, "f": f, "omega": omega, "p": p, "heading": heading, "speed": speed, "s": s,
            "section": section}


def command_columns(t: Any, pos: Any, vel: Any, acc: Any) -> dict[str, Any]:
    """Return the ``/sim/command`` columns of n commands (``pos`` etc. (n, 9), DOF_NAMES)."""
    pos, vel, acc = (np.asarray(x) for x in (pos, vel, acc))
    return {"t": t, "tripod.pos": pos[:, :3], "tripod.vel": vel[:, :3],
            "tripod.acc": acc[:, :3], "hexapod.pos": pos[:, 3:], "hexapod.vel": vel[:, 3:],
            "hexapod.acc": acc[:, 3:]}


def cues_columns(t: Any, f: Any, omega: Any) -> dict[str, Any]:
    """Return the ``/sim/cues`` columns of n samples: f [m/s²], ω [rad/s], (n, 3) each."""
    return {"t": t, "f": f, "omega": omega}


def actuators_columns(t: Any, tripod_length: Any, tripod_vel: Any, tripod_acc: Any,
                      hexapod_length: Any, hexapod_vel: Any, hexapod_acc: Any,
                      in_limits: Any) -> dict[str, Any]:
    """Return the ``/sim/actuators`` columns of n samples (tripod (n, 3), hexapod (n, 6))."""
    return {"t": t, "tripod.length": tripod_length, "tripod.vel": tripod_vel,
            "tripod.acc": tripod_acc, "hexapod.length": hexapod_length,
            "hexapod.vel": hexapod_vel, "hexapod.acc": hexapod_acc, "in_limits": in_limits}
