"""Scores of a simulator motion against the vehicle it cues, on all six channels.

The numbers ``cuelab mca run``, ``mca bench``, ``mca sweep`` and the report show for one drive
(the report's OMI table calls the same functions through :mod:`analysis.omi`):

* **physical OMI** (Table 4.1): rms of ``y_V − y_S`` per channel, ``y_S`` the cues of the full
  kinematics at the CRP (eq. 2.10, 2.17), against the unscaled vehicle reference;
* **perceived OMI**: rms of ``ŷ_V − ŷ_S``, both through the vestibular models of the MPC
  (H_semi,2 eq. 2.48 for ω, H_oto,2 eq. 2.52 for f; eq. 5.10), each started in the steady
  state of its first sample (the otoliths under gravity). Sub-threshold tilt coordination
  is perceived as the specific force it produces, so it is not counted against an MCA;
* each beside the same score of a simulator **at rest** on the same drive (``y_S = [0, 0, g,
  0, 0, 0]``): an MCA that does not beat it on a channel does harm there;
* the time shares of **false cues** and **missing cues** per channel. With ``s`` and ``v``
  the perceived simulator and vehicle cues relative to rest (``ŷ − ŷ_rest``; only f_z has a
  rest value, κ g) and τ the perception threshold of the channel (ch. 2.7.2, Reid and Nahon:
  0.17 m/s², 3 °/s; applied to the perceived signal as in Fig. 2.9 / 2.11), a sample has a
  false cue where ``|s| > τ`` while ``|v| ≤ τ`` or ``s`` and ``v`` have opposite signs, and a
  missing cue where ``|v| > τ`` while ``|s| ≤ τ`` or the signs are opposite (a sign error
  above both thresholds is both: the wrong cue is felt and the right one is not);
* the **terms eq. 5.4 neglects** (eq. 5.5: Coriolis, tangential and centripetal
  accelerations): ``f_full − f_simplified`` per axis, their maximum and the share of time
  any axis is above the 0.17 m/s² threshold the thesis compared them with (ch. 5.3.1);
* the peak usage of the limits (nonlinear inverse kinematics) and whether all were kept.

Time shares are fractions of the drive's samples in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mca_runtime.motion import CUE_CHANNELS, SimMotion, VehicleMotion
from mca_runtime.simulator.definition import SimulatorDefinition
from mca_runtime.simulator.kinematics import cues, simplified_specific_force, specific_force
from mca_runtime.simulator.workspace import LEVELS, check_workspace
from mca_runtime.vestibular.dynamics import Start, perceive
from mca_runtime.vestibular.models import (
    MPC_OTOLITH,
    MPC_SEMICIRCULAR,
    PerceptionThresholds,
    VestibularModel,
)

__all__ = [
    "FLAGS",
    "NEGLECTED_THRESHOLD",
    "SQUARED",
    "CueScores",
    "RunScores",
    "cue_flags",
    "cue_terms",
    "neglected_terms",
    "perceived_cues",
    "rest_cues",
    "score_cues",
    "score_lines",
    "score_run",
]

NEGLECTED_THRESHOLD = 0.17
"""Threshold the eq. 5.5 terms are compared with (ch. 5.3.1: the perception threshold) [m/s²]."""


def rest_cues(n: int, gravity: float) -> np.ndarray:
    """Cues of a simulator at rest, ``[0, 0, g, 0, 0, 0]`` for ``n`` samples, shape (n, 6)."""
    rest = np.zeros((n, len(CUE_CHANNELS)))
    rest[:, 2] = gravity
    return rest


def perceived_cues(
    y: np.ndarray,
    dt: float,
    *,
    semicircular: VestibularModel = MPC_SEMICIRCULAR,
    otolith: VestibularModel = MPC_OTOLITH,
    start: Start = "steady",
) -> np.ndarray:
    """Cues (N, 6) as perceived: f through ``otolith``, ω through ``semicircular`` (eq. 5.10).

    Parameters
    ----------
    y : numpy.ndarray
        (N, 6) cues in the order :data:`~mca_runtime.motion.CUE_CHANNELS` [m/s², rad/s].
    dt : float
        Sample time [s].
    start : {"steady", "zero"}
        Initial state of the models (:func:`~mca_runtime.vestibular.dynamics.perceive`).
    """
    return np.hstack([perceive(otolith, y[:, :3], dt, start=start),
                      perceive(semicircular, y[:, 3:], dt, start=start)])


def cue_flags(
    vehicle: np.ndarray, simulator: np.ndarray, thresholds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Flag the false and missing cues per sample and channel (module docstring).

    Parameters
    ----------
    vehicle, simulator : numpy.ndarray
        (N, C) perceived cues relative to rest.
    thresholds : numpy.ndarray
        (C,) perception thresholds τ, same units.

    Returns
    -------
    false, missing : numpy.ndarray
        (N, C) bool.
    """
    felt_v = np.abs(vehicle) > thresholds
    felt_s = np.abs(simulator) > thresholds
    opposite = vehicle * simulator < 0
    false = felt_s & (~felt_v | opposite)
    missing = felt_v & (~felt_s | opposite)
    return false, missing


@dataclass(frozen=True, eq=False)
class CueScores:
    """The cue scores of one drive; every array is (6,), channels ``CUE_CHANNELS``.

    Attributes
    ----------
    physical, physical_rest : numpy.ndarray
        Rms of ``y_V − y_S`` for the MCA and for a simulator at rest [m/s², rad/s].
    perceived, perceived_rest : numpy.ndarray
        Rms of ``ŷ_V − ŷ_S``, MCA and rest.
    false_share, missing_share : numpy.ndarray
        Time share of false and missing cues of the MCA [-].
    missing_share_rest : numpy.ndarray
        Time share of missing cues at rest (every vehicle cue above threshold) [-].
    """

    physical: np.ndarray
    physical_rest: np.ndarray
    perceived: np.ndarray
    perceived_rest: np.ndarray
    false_share: np.ndarray
    missing_share: np.ndarray
    missing_share_rest: np.ndarray

    def as_dict(self) -> dict[str, dict[str, float]]:
        """JSON-ready: score name → channel → value."""
        return {
            name: dict(zip(CUE_CHANNELS, getattr(self, name).tolist(), strict=True))
            for name in ("physical", "physical_rest", "perceived", "perceived_rest",
                         "false_share", "missing_share", "missing_share_rest")
        }


SQUARED = ("physical", "physical_rest", "perceived", "perceived_rest")
"""Per-sample terms that are squared errors (their mean is the square of the rms)."""
FLAGS = ("false", "missing", "missing_rest")
"""Per-sample terms that are 0/1 flags (their mean is a time share)."""


def cue_terms(
    y_vehicle: np.ndarray,
    y_simulator: np.ndarray,
    dt: float,
    gravity: float,
    thresholds: PerceptionThresholds | None = None,
) -> dict[str, np.ndarray]:
    """Per-sample terms of the scores, (N, 6) each: :data:`SQUARED` errors and :data:`FLAGS`.

    Summed over samples (and over trials, sections) they pool exactly: rms = √(Σ/n), share =
    Σ/n. Parameters as :func:`score_cues`.
    """
    tau = (thresholds or PerceptionThresholds()).as_vector()
    rest = rest_cues(y_vehicle.shape[0], gravity)
    seen_v, seen_s, seen_rest = (perceived_cues(y, dt) for y in (y_vehicle, y_simulator, rest))
    relative_v, relative_s = seen_v - seen_rest, seen_s - seen_rest
    false, missing = cue_flags(relative_v, relative_s, tau)
    _, missing_rest = cue_flags(relative_v, np.zeros_like(relative_v), tau)
    return {
        "physical": (y_vehicle - y_simulator) ** 2,
        "physical_rest": (y_vehicle - rest) ** 2,
        "perceived": (seen_v - seen_s) ** 2,
        "perceived_rest": (seen_v - seen_rest) ** 2,
        "false": false.astype(float),
        "missing": missing.astype(float),
        "missing_rest": missing_rest.astype(float),
    }


def score_cues(
    y_vehicle: np.ndarray,
    y_simulator: np.ndarray,
    dt: float,
    gravity: float,
    thresholds: PerceptionThresholds | None = None,
) -> CueScores:
    """Score simulator cues against the vehicle's (module docstring).

    Parameters
    ----------
    y_vehicle, y_simulator : numpy.ndarray
        (N, 6) cues, channels ``CUE_CHANNELS`` [m/s², rad/s]; the vehicle's unscaled.
    dt : float
        Sample time [s].
    gravity : float
        g of the simulator [m/s²] (the rest cue).
    thresholds : PerceptionThresholds, optional
        Default: 0.17 m/s², 3 °/s.
    """
    terms = cue_terms(y_vehicle, y_simulator, dt, gravity, thresholds)
    means = {name: value.mean(axis=0) for name, value in terms.items()}
    return CueScores(
        physical=np.sqrt(means["physical"]),
        physical_rest=np.sqrt(means["physical_rest"]),
        perceived=np.sqrt(means["perceived"]),
        perceived_rest=np.sqrt(means["perceived_rest"]),
        false_share=means["false"],
        missing_share=means["missing"],
        missing_share_rest=means["missing_rest"],
    )


def neglected_terms(definition: SimulatorDefinition, motion: SimMotion) -> np.ndarray:
    """Return the eq. 5.5 terms per sample: full (eq. 2.17) − simplified (eq. 5.4) force (N, 3)."""
    return (specific_force(definition, motion.pos, motion.vel, motion.acc)
            - simplified_specific_force(definition, motion.pos, motion.acc))


@dataclass(frozen=True, eq=False)
class RunScores:
    """Everything scored of one MCA run on one drive.

    Attributes
    ----------
    cues : CueScores
    neglected_max : numpy.ndarray
        (3,) max |eq. 5.5 term| per axis x, y, z [m/s²].
    neglected_share : float
        Share of samples with any axis of the eq. 5.5 terms above
        :data:`NEGLECTED_THRESHOLD` [-].
    in_limits : bool
        Every DoF and actuator limit kept on every sample.
    peak_usage : dict
        ``{"dof": {level: usage}, "actuator": {level: usage}}``, peak fraction of the
        limits used.
    """

    cues: CueScores
    neglected_max: np.ndarray
    neglected_share: float
    in_limits: bool
    peak_usage: dict[str, dict[str, float]]

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (``cues`` as :meth:`CueScores.as_dict`)."""
        return {
            "cues": self.cues.as_dict(),
            "neglected_eq5_5": {
                "max_m_s2": dict(zip(("x", "y", "z"), self.neglected_max.tolist(), strict=True)),
                "share_above_threshold": self.neglected_share,
                "threshold_m_s2": NEGLECTED_THRESHOLD,
            },
            "in_limits": self.in_limits,
            "peak_usage": self.peak_usage,
        }


def score_run(
    definition: SimulatorDefinition,
    vehicle: VehicleMotion,
    motion: SimMotion,
    thresholds: PerceptionThresholds | None = None,
) -> RunScores:
    """Score a simulator motion computed for ``vehicle`` (module docstring)."""
    simulated = cues(definition, motion)
    y_vehicle = np.hstack((vehicle.f, vehicle.omega))
    y_simulator = np.hstack((simulated.f, simulated.omega))
    neglected = neglected_terms(definition, motion)
    check = check_workspace(definition, motion.pos, motion.vel, motion.acc)
    return RunScores(
        cues=score_cues(y_vehicle, y_simulator, vehicle.dt, definition.gravity, thresholds),
        neglected_max=np.max(np.abs(neglected), axis=0),
        neglected_share=float(np.mean(np.any(np.abs(neglected) > NEGLECTED_THRESHOLD, axis=1))),
        in_limits=check.all_in_limits,
        peak_usage={
            "dof": dict(zip(LEVELS, check.peak_dof_usage.max(axis=1).tolist(), strict=True)),
            "actuator": dict(zip(LEVELS, check.peak_actuator_usage.max(axis=1).tolist(),
                                 strict=True)),
        },
    )


_LABELS = ("f_x", "f_y", "f_z", "ω_x", "ω_y", "ω_z")
_UNITS = ("m/s²",) * 3 + ("rad/s",) * 3


def score_lines(scores: dict) -> list[str]:
    """Return the scores as the table ``mca run`` and ``mca bench`` print (six channels).

    Parameters
    ----------
    scores : dict
        :meth:`RunScores.as_dict` (also the ``scores`` of ``mca bench --json``).
    """
    cues = {name: np.array([values[c] for c in CUE_CHANNELS])
            for name, values in scores["cues"].items()}
    neglected = scores["neglected_eq5_5"]
    lines = ["cue scores (vehicle vs simulator at the CRP; \"rest\" = a simulator that does not "
             "move):",
             f"  {'':26}" + "".join(f"{f'{c} [{u}]':>17}" for c, u in zip(_LABELS, _UNITS,
                                                                          strict=True))]
    for label, mine, rest in (("OMI rms (rest)", cues["physical"], cues["physical_rest"]),
                              ("perceived OMI rms (rest)", cues["perceived"],
                               cues["perceived_rest"])):
        lines.append(f"  {label:26}" + "".join(f"{f'{m:.4f} ({r:.4f})':>17}"
                                                for m, r in zip(mine, rest, strict=True)))
    for label, share in (("false cues [% of time]", cues["false_share"]),
                         ("missing cues [% of time]", cues["missing_share"]),
                         ("missing at rest [%]", cues["missing_share_rest"])):
        lines.append(f"  {label:26}" + "".join(f"{100 * v:17.2f}" for v in share))
    lines.append("eq. 5.5 terms (neglected by eq. 5.4): max x, y, z "
                 + ", ".join(f"{v:.3f}" for v in neglected["max_m_s2"].values())
                 + f" m/s², any axis above {neglected['threshold_m_s2']} m/s² "
                   f"{100 * neglected['share_above_threshold']:.2f} % of the time")
    return lines
