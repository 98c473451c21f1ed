"""A condition's ``params`` as MCA parameters, and their check when the study is created.

Protocol ``params`` become MCA parameter strings: tables flatten to dotted names
(``prepositioning.mode``), arrays to comma-separated values (``horizons = [150, 10, 30]`` →
``"150,10,30"``), booleans to ``true``/``false``. :func:`params_problems` runs the MCA's own
parameter checks (:func:`mca_runtime.mca.check_params`) at ``study init``, so that a typo or a
value out of range is found while the protocol can still be fixed, not at the first session.
"""

from __future__ import annotations

from collections.abc import Mapping

from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.mca import check_params
from mca_runtime.simulator.definition import SimulatorDefinition
from study.protocol.definition import Protocol

__all__ = ["mca_params", "params_problems"]


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def mca_params(params: Mapping[str, object]) -> dict[str, str]:
    """Turn a protocol ``params`` table into MCA parameter strings (module docstring)."""
    out: dict[str, str] = {}

    def walk(prefix: str, value: object) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                walk(f"{prefix}{key}.", item)
        else:
            out[prefix[:-1]] = _text(value)

    walk("", params)
    return out


def params_problems(protocol: Protocol, definition: SimulatorDefinition) -> list[str]:
    """Check every computed condition's ``params`` as its MCA does; one line per problem.

    Each line names the protocol file, the condition and the MCA's own message.
    """
    problems = []
    for condition in protocol.conditions:
        if condition.mca == "external":
            continue
        try:
            check_params(condition.mca, definition, mca_params(condition.params))
        except McaRuntimeError as error:
            problems.append(f"{protocol.source}: conditions: {condition.name}: params "
                            f"(mca {condition.mca}, simulator {definition.name}): {error}")
    return problems
