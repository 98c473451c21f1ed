"""The interface every motion cueing algorithm implements, and the registry of MCA kinds.

An MCA is a lifecycle object: constructed from its configuration (and, for MCAs that
know the future, the whole pre-recorded manoeuvre), then :meth:`StreamingMca.step` is called
once per 10 ms cycle with the newest vehicle sample and returns the simulator command. The
real-time runner, ``cuelab mca run`` and the session runner all drive MCAs only through this
interface; :func:`run_streaming` is the batch run over a whole manoeuvre and gives exactly the
results of stepping sample by sample.

MCA kinds (DESIGN.md): ``filt`` (MCA_FILT, ch. 3), ``mpc`` (MCA_MPC, ch. 5/7, constant
prediction), ``opt`` (MCA_OPT, ch. 6, ideal prediction), ``off`` (MCA_OFF, ch. 4, full-horizon
optimal control solved offline, then played back), ``hyb`` (MCA_HYB, ch. 8).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Protocol

import numpy as np

import protocols
from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.motion import SimCommand, SimMotion, VehicleMotion, VehicleSample
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "MCA_CHECKS",
    "MCA_FACTORIES",
    "McaEvent",
    "McaRun",
    "McaStep",
    "StreamingMca",
    "check_params",
    "json_ready",
    "make_mca",
    "protocol_file_sha256",
    "run_streaming",
]


@dataclass(frozen=True)
class McaEvent:
    """Something an MCA did that a recording must show (``/trial/events``).

    Attributes
    ----------
    t : float
        Simulation time [s].
    kind : str
        E.g. ``supervision_stop``, ``supervision_hold``, ``supervision_fade``,
        ``deadline_miss``, ``solver_fallback``.
    detail : dict
        JSON-serialisable details (which actuator/DoF, value vs limit, ...).
    """

    t: float
    kind: str
    detail: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class McaStep:
    """Result of one MCA cycle.

    Attributes
    ----------
    command : SimCommand
        The 9-DoF command to send.
    diagnostics : dict
        Per-step numbers for ``/mca/diagnostics`` (JSON-serialisable; e.g. solve time [ms],
        iterations, solver status, slack used). ``step_ms`` is added by the caller that
        timed the step.
    events : tuple of McaEvent
        Events raised during this step.
    """

    command: SimCommand
    diagnostics: Mapping[str, object] = field(default_factory=dict)
    events: tuple[McaEvent, ...] = ()


class StreamingMca(Protocol):
    """Per-sample MCA: vehicle sample in, command out (one call per 10 ms cycle)."""

    kind: str
    """The MCA kind (``filt``, ``mpc``, ...)."""

    def reset(self) -> None:
        """Return to the initial state (neutral pose, filters at rest)."""

    def step(self, sample: VehicleSample) -> McaStep:
        """Advance one cycle with the newest vehicle sample."""

    def resolved_config(self) -> dict[str, object]:
        """Everything the MCA was built from, resolved (the provenance of a recording).

        JSON-ready: the kind, the preset name(s), every number the MCA uses after defaults,
        presets and parameters were merged (weights, horizons, filter frequencies, ...), the
        solver and its settings, and under ``files`` the sha256 of each parameter file read
        (file name → hex digest). Recordings store it (``mca_config``).
        """


@dataclass(frozen=True, eq=False)
class McaRun:
    """A whole manoeuvre through an MCA: the commands plus per-step diagnostics and events."""

    motion: SimMotion
    diagnostics: list[Mapping[str, object]]
    events: list[McaEvent]


def run_streaming(
    mca: StreamingMca,
    vehicle: VehicleMotion,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
) -> McaRun:
    """Step ``mca`` through every sample of ``vehicle`` (after :meth:`~StreamingMca.reset`).

    Parameters
    ----------
    mca : StreamingMca
        The algorithm.
    vehicle : VehicleMotion
        The manoeuvre (sample time must be the MCA's).
    progress : callable, optional
        Wraps the sample-index iterator, e.g. ``lambda it: tqdm(it, total=vehicle.n)``.
    """
    mca.reset()
    indices: Iterator[int] = iter(range(vehicle.n))
    if progress is not None:
        indices = progress(indices)
    commands: list[SimCommand] = []
    diagnostics: list[Mapping[str, object]] = []
    events: list[McaEvent] = []
    for k in indices:
        result = mca.step(vehicle.sample(k))
        commands.append(result.command)
        diagnostics.append(result.diagnostics)
        events.extend(result.events)
    return McaRun(SimMotion.from_commands(commands), diagnostics, events)


def json_ready(value: object) -> object:
    """Turn a configuration (dataclasses, arrays, tuples, paths) into JSON types."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: json_ready(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def protocol_file_sha256(kind: str, name: str) -> str:
    """sha256 (hex) of the shipped data file ``protocols/<kind>/<name>`` (for provenance)."""
    return hashlib.sha256(protocols.data_path(kind, name).read_bytes()).hexdigest()


MCA_FACTORIES: dict[str, str] = {
    "filt": "mca_runtime.filter.mca:make_filter_mca",
    "hyb": "mca_runtime.hybrid.mca:make_hybrid_mca",
    "mpc": "mca_runtime.mpc.mca:make_mpc_mca",
    "opt": "mca_runtime.mpc.mca:make_opt_mca",
    "off": "mca_runtime.offline.mca:make_offline_mca",
}
"""MCA kind → ``"module:function"`` of its factory.

A factory has the signature ``factory(definition, params, manoeuvre) -> StreamingMca`` where
``params`` maps parameter names to strings (``--param k=v`` on the command line, protocol
``params`` tables) and ``manoeuvre`` is the pre-recorded drive for MCAs that use its future
(``opt``, ``off``; ``None`` otherwise). Factories validate ``params`` and raise
:class:`~mca_runtime.exceptions.McaConfigError` naming the parameter.
"""


def make_mca(
    kind: str,
    definition: SimulatorDefinition,
    params: Mapping[str, str] | None = None,
    manoeuvre: VehicleMotion | None = None,
) -> StreamingMca:
    """Construct the MCA of ``kind`` (see :data:`MCA_FACTORIES`)."""
    if kind not in MCA_FACTORIES:
        known = ", ".join(sorted(MCA_FACTORIES)) or "none"
        raise McaRuntimeError(f"unknown MCA kind {kind!r}; known kinds: {known}")
    module_name, function_name = MCA_FACTORIES[kind].split(":")
    factory = getattr(import_module(module_name), function_name)
    return factory(definition, dict(params or {}), manoeuvre)


MCA_CHECKS: dict[str, str] = {
    "filt": "mca_runtime.filter.mca:make_filter_mca",
    "hyb": "mca_runtime.hybrid.mca:check_hybrid_params",
    "mpc": "mca_runtime.mpc.config:check_mpc_params",
    "opt": "mca_runtime.mpc.config:check_opt_params",
    "off": "mca_runtime.offline.mca:check_offline_params",
}
"""Per kind, ``"module:function"`` of ``function(definition, params)`` that raises what its
factory raises for bad parameters, without the costly part (see :func:`check_params`)."""


def check_params(kind: str, definition: SimulatorDefinition,
                 params: Mapping[str, str]) -> None:
    """Check an MCA's parameters as its factory does, without its costly part.

    MCA_FILT is built (a filter design, milliseconds); of MCA_MPC/MCA_OPT the configuration is
    read (the QP is built per drive), of MCA_OFF the parameters (not the solve over the drive),
    of MCA_HYB the parameters (not the reference database).

    Raises
    ------
    McaRuntimeError
        The kind is unknown; McaConfigError: a parameter is unknown, malformed or out of
        range (the message names it, the expected and the found value).
    """
    if kind not in MCA_CHECKS:
        known = ", ".join(sorted(MCA_CHECKS)) or "none"
        raise McaRuntimeError(f"unknown MCA kind {kind!r}; known kinds: {known}")
    module_name, function_name = MCA_CHECKS[kind].split(":")
    getattr(import_module(module_name), function_name)(definition, dict(params))
