"""A participant's session plan: every trial slot in running order, built once at enrolment.

Slots are numbered from 1 and never renumbered. Training drives the leader may add when the
training was inconsistent (ch. 6.4.2) are planned up front as *reserve* slots right after the
training's regular drives; they are activated one at a time or skipped when the experiment
proper begins. The plan is stored as JSON in study.db together with the randomization
algorithm version and the per-block seeds (:mod:`study.protocol.randomize`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from study.exceptions import PlanError
from study.protocol.definition import Block, Protocol
from study.protocol.randomize import ALGORITHM_VERSION, block_order

__all__ = ["Plan", "PlannedTrial", "TrialSettings", "build_plan"]


@dataclass(frozen=True)
class TrialSettings:
    """What a trial slot drives and asks for: fixed by the plan, copied to every attempt."""

    phase: str
    """Name of the protocol phase it belongs to."""
    kind: str
    """``training`` or ``trial``."""
    condition: str
    code: str
    """Blinded code of the condition."""
    repetition: int
    """k-th drive of this condition within the phase, from 1."""
    loop: str
    """``open`` or ``closed``."""
    manoeuvre: str
    ratings: tuple[str, ...]
    sections: tuple[int, ...]
    """Section ids rated by SPR."""
    break_after_s: float
    """Break after this slot [s] (0: none)."""


@dataclass(frozen=True)
class PlannedTrial(TrialSettings):
    """One trial slot of a session plan."""

    index: int
    """Position in the session, from 1."""
    reserve: bool = False
    """An extra training drive, run only if the leader marks the training inconsistent."""


@dataclass(frozen=True)
class Plan:
    """The stored plan of one participant."""

    participant: str
    study_seed: int
    algorithm_version: int
    block_seeds: tuple[tuple[str, str], ...]
    """(block name, sha256 digest the block's order was drawn from)."""
    trials: tuple[PlannedTrial, ...]

    def to_json(self) -> str:
        """Serialize (canonical: sorted keys, so equal plans give equal text)."""
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> Plan:
        """Read a plan written by :meth:`to_json`."""
        data = json.loads(text)
        trials = tuple(
            PlannedTrial(**{**t, "ratings": tuple(t["ratings"]), "sections": tuple(t["sections"])})
            for t in data["trials"]
        )
        return cls(
            participant=data["participant"],
            study_seed=int(data["study_seed"]),
            algorithm_version=int(data["algorithm_version"]),
            block_seeds=tuple((name, digest) for name, digest in data["block_seeds"]),
            trials=trials,
        )

    def block_codes(self, block: str) -> list[str]:
        """Blinded codes of the block's trials in running order."""
        return [t.code for t in self.trials if t.phase == block]


def build_plan(
    protocol: Protocol, *, study_seed: int, participant: str, participant_index: int
) -> Plan:
    """Expand the protocol's phases into the ordered trial slots of one participant.

    Parameters
    ----------
    protocol : Protocol
        The validated protocol.
    study_seed : int
        The study seed stored at ``study init``.
    participant : str
        Pseudonymous participant id.
    participant_index : int
        0-based enrolment index (Williams row).

    Returns
    -------
    Plan
        A pure function of the arguments and :data:`study.protocol.randomize.ALGORITHM_VERSION`.
    """
    slots: list[dict] = []
    block_seeds: list[tuple[str, str]] = []
    for phase in protocol.phases:
        if isinstance(phase, Block):
            order, digest = block_order(
                phase.conditions, phase.repetitions, phase.randomization,
                study_seed=study_seed, participant=participant,
                participant_index=participant_index, block=phase.name,
            )
            block_seeds.append((phase.name, digest))
            entries = [(name, rep, False) for name, rep in order]
            kind = "trial"
        else:
            total = phase.repetitions + phase.max_extra
            entries = [(phase.condition, k + 1, k >= phase.repetitions) for k in range(total)]
            kind = "training"
        for position, (name, repetition, reserve) in enumerate(entries, start=1):
            pause = phase.breaks is not None and position % phase.breaks.every == 0
            slots.append(dict(
                phase=phase.name, kind=kind, condition=name,
                code=protocol.condition(name).code, repetition=repetition, loop=phase.loop,
                manoeuvre=phase.manoeuvre, ratings=phase.ratings, sections=phase.sections,
                break_after_s=phase.breaks.duration_s if pause else 0.0, reserve=reserve,
            ))
    if not slots:
        raise PlanError(f"{protocol.source}: the protocol defines no trials")
    slots[-1]["break_after_s"] = 0.0  # nothing follows the last trial
    trials = tuple(PlannedTrial(index=i, **slot) for i, slot in enumerate(slots, start=1))
    return Plan(participant, int(study_seed), ALGORITHM_VERSION, tuple(block_seeds), trials)
