"""MCA_HYB (thesis ch. 8.4, Fig. 8.5): the offline optimal trajectory in a live drive.

Every 10 ms cycle (:meth:`HybridMca.step`):

1. **Position matching** (ch. 8.4.2-8.4.3, :mod:`mca_runtime.hybrid.position_matching`): the online
   position gives the interpolation value ``I`` on the reference drive and its advance
   ``ρ = ΔI`` per cycle.
2. **Reference motion** at ``I``: the MCA_OFF trajectory of the reference database plus its
   event-based pre-positioning (ch. 8.4.1, 8.4.5; :mod:`mca_runtime.hybrid.reference_db`). Between
   samples the reference is the trajectory the samples describe (acceleration constant on
   each interval); in online time, by the chain rule, ``w = P(I)``,
   ``ẇ = P'(I) ρ``, ``ẅ = P''(I) ρ² + P'(I) ρ̇`` (``P'``, ``P''``: the reference's velocity
   and acceleration; ``ρ`` in reference seconds per second). Matched one to one (``I`` = the
   sample count) this is the reference trajectory itself.
3. **Correction** by MCA_FILT (ch. 8.4.4): the filter MCA (:class:`~mca_runtime.filter.mca.
   FilterMca`, its parameters and the scalings of Table 8.3) is fed what the reference
   trajectory does not cue — the online driver's specific force and angular velocity minus
   the reference inputs ``y_V`` of eq. 8.3 at ``I``: the deviation of the lateral force, roll
   and yaw rate from the average driver, and the whole longitudinal, vertical and pitch
   motion (eq. 8.3 leaves those out of the reference).
4. **Signal fusion** (eq. 8.7-8.8): reference + correction on all nine DoFs, position,
   velocity and acceleration.
5. **Workspace supervision** of the fused motion by the filter MCA's supervision module
   (:class:`~mca_runtime.filter.supervision.WorkspaceSupervisor`, ch. 3.7.1): the command never
   leaves a limit. The frames of the filter's tripod and hexapod accelerations are the
   fused command's yaw.

Parameters (``--param``; ``--reference FILE`` gives ``reference``):

``reference``            the database file (``cuelab mca reference build``), or instead
``reference_course``,    build it here from these drives (MCA_OFF solutions are cached):
``reference_drivers``    course name and drivers (``0-4``, ``0,1,2`` or ``[0, 1, 2]``),
``reference_preset``     MCA_OFF weights (default D.6),
``reference_reserve``    fraction of the limits kept free (default 0.3)
``prepositioning``       ``true`` (default) / ``false``: the event-based pre-positioning
``matching.<key>``       :class:`~mca_runtime.hybrid.position_matching.MatchingConfig` fields
anything else            MCA_FILT parameters (:mod:`mca_runtime.filter.config`); the
                         scalings default to Table 8.3's open-loop MCA_HYB column
                         (k_x 0.2, k_y = k_z = k_φ = k_θ = k_ψ = 0.6)
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from mca_runtime.exceptions import ManoeuvreError, McaConfigError
from mca_runtime.filter.config import FilterMcaConfig, load_filter_config
from mca_runtime.filter.mca import FilterMca
from mca_runtime.filter.supervision import WorkspaceSupervisor
from mca_runtime.hybrid.position_matching import MatchingConfig, PositionMatcher
from mca_runtime.hybrid.reference_db import (
    DEFAULT_PRESET,
    DEFAULT_RESERVE,
    ReferenceDatabase,
    build_reference,
    load_reference,
)
from mca_runtime.manoeuvres.course_file import load_course
from mca_runtime.mca import McaStep, json_ready
from mca_runtime.motion import SAMPLE_TIME, SimCommand, VehicleMotion, VehicleSample
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = [
    "HYBRID_SCALING",
    "HybridMca",
    "HybridParams",
    "make_hybrid_mca",
    "parse_drivers",
    "parse_hybrid_params",
]

HYBRID_SCALING = {"k_x": "0.2", "k_y": "0.6", "k_z": "0.6", "k_phi": "0.6", "k_theta": "0.6",
                  "k_psi": "0.6"}
"""Table 8.3, open loop, MCA_HYB: the default scalings of the correcting filter MCA."""
_OWN = ("reference", "reference_course", "reference_drivers", "reference_preset",
        "reference_reserve", "prepositioning")
_VARIANT = re.compile(r"(?P<base>.+)@(?P<k>\d+)")


class HybridMca:
    """MCA_HYB as a :class:`~mca_runtime.mca.StreamingMca` (module docstring).

    Parameters
    ----------
    definition : SimulatorDefinition
    database : ReferenceDatabase
    filter_mca : FilterMca
        The correcting filter MCA (its supervision settings supervise the fused motion).
    matching : MatchingConfig, optional
    prepositioning : bool
        Add the event-based pre-positioning.
    """

    kind = "hyb"

    def __init__(self, definition: SimulatorDefinition, database: ReferenceDatabase,
                 filter_mca: FilterMca, matching: MatchingConfig | None = None,
                 prepositioning: bool = True) -> None:
        self.definition, self.database, self.filter = definition, database, filter_mca
        self.prepositioning = prepositioning
        self.dt = filter_mca.dt
        vehicle = database.vehicle
        self.matcher = PositionMatcher(vehicle.p, vehicle.speed, self.dt, matching)
        motion, pre = database.motion, database.prepositioning
        weight = 1.0 if prepositioning else 0.0
        self._pos = motion.pos + weight * pre.pos
        self._vel = motion.vel + weight * pre.vel
        self._acc = motion.acc + weight * pre.acc
        # the correction's input: online minus y_V of eq. 8.3 (f_z keeps g: the filter
        # subtracts it)
        self._inputs = database.reference - np.array([0.0, 0.0, definition.gravity, 0, 0, 0])
        self._last = database.n - 1
        self.supervisor = WorkspaceSupervisor(definition, filter_mca.config.supervision, self.dt)
        self.reset()

    def resolved_config(self) -> dict[str, object]:
        """Return the reference database, matching, pre-positioning and the filter MCA used."""
        return {
            "kind": self.kind,
            "reference": {"course": self.database.course,
                          "drivers": list(self.database.drivers),
                          "preset": self.database.preset, "reserve": self.database.reserve,
                          "solver": json_ready(self.database.solver),
                          "sha256": self.database.sha256,
                          "simulator_sha256": self.database.simulator_sha256},
            "matching": json_ready(self.matcher.config),
            "prepositioning": self.prepositioning,
            "filter": self.filter.resolved_config(),
        }

    def reset(self) -> None:
        """Start of the reference, neutral pose at rest, filters at rest."""
        self.matcher.reset()
        self.filter.reset()
        self.supervisor.reset()
        self._rate = 1.0
        self._frames = (0.0, 0.0)

    def reference_at(self, index: float) -> tuple[np.ndarray, ...]:
        """Evaluate the reference position, velocity, acceleration (9 each) at ``index``.

        On ``(t_k, t_{k+1}]`` the acceleration is ``a_{k+1}``:
        ``p = p_k + v_k τ + a_{k+1} τ²/2``, ``v = v_k + a_{k+1} τ`` with ``τ = (index - k) T``.
        """
        k = min(int(index), self._last)
        tau = (index - k) * self.dt
        if tau <= 0.0 or k == self._last:
            return self._pos[k], self._vel[k], self._acc[k]
        a = self._acc[k + 1]
        return self._pos[k] + tau * (self._vel[k] + 0.5 * tau * a), self._vel[k] + tau * a, a

    def _inputs_at(self, index: float) -> np.ndarray:
        k = min(int(index), self._last - 1)
        u = min(index - k, 1.0)
        return (1.0 - u) * self._inputs[k] + u * self._inputs[k + 1]

    def step(self, sample: VehicleSample) -> McaStep:
        """One 10 ms cycle: online vehicle sample in, supervised fused command out."""
        match = self.matcher.step(sample.p, sample.speed)
        rate_change = (match.rate - self._rate) / self.dt
        self._rate = match.rate
        pos, vel, acc = self.reference_at(match.index)
        ref_vel = vel * match.rate
        ref_acc = acc * match.rate * match.rate + vel * rate_change

        deviation = self._inputs_at(match.index)
        online = VehicleSample(sample.t, sample.f - deviation[:3], sample.omega - deviation[3:],
                               sample.p, sample.heading, sample.speed, sample.s, sample.section)
        c_pos, c_vel, c_acc, events, tilt = self.filter.desired(online, self._frames)
        fused = (
            [r + c for r, c in zip(pos.tolist(), c_pos, strict=True)],
            [r + c for r, c in zip(ref_vel.tolist(), c_vel, strict=True)],
            [r + c for r, c in zip(ref_acc.tolist(), c_acc, strict=True)],
        )
        p, v, a, supervision = self.supervisor.step(sample.t, *fused)
        events.extend(supervision)
        self._frames = (p[2], p[8])
        modes = self.supervisor.modes
        diagnostics = {
            "match_index": match.index, "match_rate": match.rate,
            "match_offset": match.offset if math.isfinite(match.offset) else None,
            "matched": match.matched, "tripod_mode": modes["tripod"],
            "hexapod_mode": modes["hexapod"], **tilt,
        }
        command = SimCommand(sample.t, np.array(p), np.array(v), np.array(a))
        return McaStep(command, diagnostics, tuple(events))


def parse_drivers(text: object) -> tuple[int, ...]:
    """Driver numbers from ``"0-4"``, ``"0,1,3"``, ``"[0, 1, 3]"`` or a list of ints.

    Raises
    ------
    McaConfigError
        Naming what was found.
    """
    if isinstance(text, list | tuple):
        items = [str(x) for x in text]
    else:
        items = [x for x in str(text).strip().strip("[]").replace(" ", "").split(",") if x]
    drivers: list[int] = []
    try:
        for item in items:
            if "-" in item:
                first, last = (int(x) for x in item.split("-"))
                drivers.extend(range(first, last + 1))
            else:
                drivers.append(int(item))
    except ValueError:
        drivers = []
    if not drivers or min(drivers) < 0 or len(set(drivers)) != len(drivers):
        raise McaConfigError(
            f"reference drivers: expected distinct numbers >= 0 like 0-4 or 0,1,3, got {text!r}"
        )
    return tuple(drivers)


def _geometry(course: str) -> str | None:
    try:
        return load_course(course).geometry_name
    except ManoeuvreError:
        return None  # a recorded drive or an unknown name: not a course with variants


def _check_online_driver(database: ReferenceDatabase, manoeuvre: VehicleMotion) -> None:
    """Refuse a replayed online drive that is one of the reference drives, or another course."""
    match = _VARIANT.fullmatch(manoeuvre.name)
    if match is None:
        return
    online, reference = _geometry(match["base"]), _geometry(database.course)
    if online is None or reference is None:
        return
    if online != reference:
        raise McaConfigError(
            f"MCA hyb: the manoeuvre {manoeuvre.name!r} drives another course than the "
            f"reference database ({database.course!r})"
        )
    if int(match["k"]) in database.drivers:
        raise McaConfigError(
            f"MCA hyb: the online driver {match['k']} of {manoeuvre.name!r} is one of the "
            f"reference drivers {list(database.drivers)}; choose a driver outside the "
            "reference set (the reference would otherwise know the drive in advance)"
        )


def _matching_config(params: Mapping[str, object]) -> MatchingConfig:
    known = {f.name for f in fields(MatchingConfig)}
    values = {}
    for name, text in params.items():
        key = name.removeprefix("matching.")
        if key not in known:
            raise McaConfigError(
                f"MCA hyb: unknown parameter {name!r}; matching parameters: "
                f"{', '.join('matching.' + k for k in sorted(known))}"
            )
        try:
            values[key] = float(text)
        except ValueError:
            raise McaConfigError(
                f"MCA hyb parameter {name!r}: expected a number, got {text!r}"
            ) from None
    return MatchingConfig(**values)


@dataclass(frozen=True)
class HybridParams:
    """MCA_HYB's parameters, validated (module docstring lists them).

    Attributes
    ----------
    reference : str or None
        Database file, or None to build it from ``course`` and ``drivers``.
    course : str or None
        Reference course (when building).
    drivers : tuple of int
        Reference drivers (when building).
    preset : str
        MCA_OFF weights of the reference (when building).
    reserve : float
        Fraction of every limit the reference keeps free (when building).
    prepositioning : bool
        Add the event-based pre-positioning.
    matching : MatchingConfig
    filter : FilterMcaConfig
        The correcting filter MCA.
    """

    reference: str | None
    course: str | None
    drivers: tuple[int, ...]
    preset: str
    reserve: float
    prepositioning: bool
    matching: MatchingConfig
    filter: FilterMcaConfig


def parse_hybrid_params(params: Mapping[str, object]) -> HybridParams:
    """Validate MCA_HYB's parameters (without reading or building the reference).

    Raises
    ------
    McaConfigError
        Naming the parameter, what was expected and what was found; also when neither a
        reference file nor a reference course is given.
    """
    params = dict(params)
    own = {name: params.pop(name) for name in _OWN if name in params}
    matching = _matching_config({k: params.pop(k) for k in list(params)
                                 if k.startswith("matching.")})
    if "reference" not in own and "reference_course" not in own:
        raise McaConfigError(
            "MCA hyb needs its reference database: --reference FILE (from 'cuelab mca "
            "reference build') or the parameters reference_course and reference_drivers"
        )
    try:
        reserve = float(own.get("reference_reserve", DEFAULT_RESERVE))
    except ValueError:
        raise McaConfigError(
            f"MCA hyb parameter 'reference_reserve': expected a number, got "
            f"{own['reference_reserve']!r}"
        ) from None
    prepositioning = str(own.get("prepositioning", "true")).strip().lower()
    if prepositioning not in ("true", "false"):
        raise McaConfigError(
            f"MCA hyb parameter 'prepositioning': expected true or false, got {prepositioning!r}"
        )
    defaults = {} if "scaling" in params else HYBRID_SCALING
    filter_config = load_filter_config({**defaults, **{k: str(v) for k, v in params.items()}})
    return HybridParams(
        reference=str(own["reference"]) if "reference" in own else None,
        course=str(own["reference_course"]) if "reference_course" in own else None,
        drivers=parse_drivers(own.get("reference_drivers", "0-4")),
        preset=str(own.get("reference_preset", DEFAULT_PRESET)),
        reserve=reserve,
        prepositioning=prepositioning == "true",
        matching=matching,
        filter=filter_config,
    )


def make_hybrid_mca(
    definition: SimulatorDefinition,
    params: Mapping[str, object],
    manoeuvre: VehicleMotion | None = None,
) -> HybridMca:
    """Build MCA_HYB: the factory of the ``hyb`` kind (``MCA_FACTORIES``).

    Parameters
    ----------
    definition : SimulatorDefinition
    params : mapping
        Module docstring (:func:`parse_hybrid_params`).
    manoeuvre : VehicleMotion, optional
        The replayed online drive, if any (an open-loop trial): refused if it is one of the
        reference drives.

    Raises
    ------
    McaConfigError
        Without a reference, with a bad parameter, a reference driver as the online driver,
        or a database solved for another simulator.
    ReferenceDatabaseError
        For an unreadable or damaged database file.
    """
    config = parse_hybrid_params(params)
    if manoeuvre is not None and abs(manoeuvre.dt - SAMPLE_TIME) > 1e-9:
        raise McaConfigError(
            f"manoeuvre {manoeuvre.name!r}: MCA hyb runs at {SAMPLE_TIME} s, "
            f"the manoeuvre is sampled at {manoeuvre.dt} s"
        )
    if config.reference is not None:
        database = load_reference(config.reference)
    else:
        database = build_reference(config.course, config.drivers, definition, config.preset,
                                   config.reserve)
    if database.simulator_sha256 != definition.sha256:
        raise McaConfigError(
            f"MCA hyb: the reference database was solved for simulator "
            f"{database.simulator!r} (sha256 {database.simulator_sha256[:12]}…), not for "
            f"{definition.name!r} (sha256 {definition.sha256[:12]}…); rebuild it"
        )
    if manoeuvre is not None:
        _check_online_driver(database, manoeuvre)
    return HybridMca(definition, database, FilterMca(definition, config.filter),
                     config.matching, config.prepositioning)


def check_hybrid_params(definition: SimulatorDefinition, params: Mapping[str, object]) -> None:
    """Check MCA_HYB's parameters without its database (:data:`mca_runtime.mca.MCA_CHECKS`)."""
    parse_hybrid_params(params)
