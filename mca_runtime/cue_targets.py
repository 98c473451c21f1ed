"""The tuning and evaluation sets of drives and the targets a shipped MCA preset must meet.

Read from ``protocols/mca/evaluation.toml`` (that file says why each drive and each target is
there). :func:`target_failures` lists what one run misses; :func:`order_failures` checks the
ranking of several MCA kinds on one drive. Scores come from :mod:`mca_runtime.cue_scores`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise
from types import MappingProxyType

import protocols
from mca_runtime.cue_scores import RunScores
from mca_runtime.exceptions import McaConfigError
from mca_runtime.motion import CUE_CHANNELS

__all__ = ["EVALUATION_FILE", "Evaluation", "load_evaluation", "order_failures",
           "target_failures"]

EVALUATION_FILE = "evaluation.toml"
"""The shipped sets and targets, in ``protocols/mca``."""


@dataclass(frozen=True)
class Evaluation:
    """Drive sets and targets.

    Attributes
    ----------
    sets : mapping str → tuple of str
        Set name (``tuning``, ``evaluation``) → manoeuvre names.
    perceived_beats_rest, physical_beats_rest : tuple of str
        Channels whose perceived / physical OMI must be below that of a simulator at rest.
    false_share_max : mapping str → float
        Channel → largest allowed time share of false cues [-].
    in_limits : bool
        Every limit must be kept.
    order_kinds, order_channels : tuple of str
        Physical OMI of ``order_kinds[0] < order_kinds[1] < …`` on these channels.
    """

    sets: Mapping[str, tuple[str, ...]]
    perceived_beats_rest: tuple[str, ...]
    physical_beats_rest: tuple[str, ...]
    false_share_max: Mapping[str, float]
    in_limits: bool
    order_kinds: tuple[str, ...]
    order_channels: tuple[str, ...]

    def drives(self, name: str) -> tuple[str, ...]:
        """Return the manoeuvres of set ``name``."""
        if name not in self.sets:
            raise McaConfigError(f"{EVALUATION_FILE}: no set {name!r}; sets: "
                                 f"{', '.join(self.sets)}")
        return self.sets[name]


def _channels(where: str, value: object) -> tuple[str, ...]:
    if not isinstance(value, list) or not set(value) <= set(CUE_CHANNELS):
        raise McaConfigError(f"{EVALUATION_FILE}: {where}: expected a list of channels of "
                             f"{', '.join(CUE_CHANNELS)}, got {value!r}")
    return tuple(value)


@lru_cache(maxsize=1)
def load_evaluation() -> Evaluation:
    """Read ``protocols/mca/evaluation.toml``.

    Raises
    ------
    McaConfigError
        A table or key is missing or malformed (names it).
    """
    path = protocols.data_path("mca", EVALUATION_FILE)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        sets, targets, order = data["sets"], data["targets"], data["order"]
        false_max = dict(targets["false_share_max"])
        in_limits = targets["in_limits"]
        perceived, physical = targets["perceived_beats_rest"], targets["physical_beats_rest"]
        kinds, order_channels = order["kinds"], order["channels"]
    except tomllib.TOMLDecodeError as error:
        raise McaConfigError(f"{path}: invalid TOML: {error}") from None
    except (KeyError, TypeError) as error:
        raise McaConfigError(f"{path}: missing or malformed entry {error}") from None
    _channels("targets.false_share_max", list(false_max))
    if not all(isinstance(v, int | float) and 0 <= v <= 1 for v in false_max.values()):
        raise McaConfigError(f"{path}: targets.false_share_max: expected shares in [0, 1], "
                             f"got {false_max}")
    return Evaluation(
        sets=MappingProxyType({k: tuple(v) for k, v in sets.items()}),
        perceived_beats_rest=_channels("targets.perceived_beats_rest", perceived),
        physical_beats_rest=_channels("targets.physical_beats_rest", physical),
        false_share_max=MappingProxyType({k: float(v) for k, v in false_max.items()}),
        in_limits=bool(in_limits),
        order_kinds=tuple(kinds),
        order_channels=_channels("order.channels", order_channels),
    )


def target_failures(scores: RunScores, evaluation: Evaluation | None = None) -> list[str]:
    """List the targets one run misses, one line each (empty: all met)."""
    evaluation = evaluation or load_evaluation()
    cues = scores.cues
    index = {c: k for k, c in enumerate(CUE_CHANNELS)}
    failures = []
    for label, mine, rest, channels in (
        ("perceived", cues.perceived, cues.perceived_rest, evaluation.perceived_beats_rest),
        ("physical", cues.physical, cues.physical_rest, evaluation.physical_beats_rest),
    ):
        for channel in channels:
            k = index[channel]
            if not mine[k] < rest[k]:
                failures.append(f"{label} OMI {channel} {mine[k]:.4f} not below rest "
                                f"{rest[k]:.4f}")
    for channel, share in evaluation.false_share_max.items():
        value = cues.false_share[index[channel]]
        if value > share:
            failures.append(f"false cues {channel} {100 * value:.2f} % > {100 * share:.2f} %")
    if evaluation.in_limits and not scores.in_limits:
        failures.append("a limit is exceeded")
    return failures


def order_failures(
    physical: Mapping[str, Mapping[str, float]], evaluation: Evaluation | None = None
) -> list[str]:
    """Check the ranking of MCA kinds on one drive.

    Parameters
    ----------
    physical : mapping kind → channel → physical OMI rms
        Kinds missing from the mapping are skipped.
    """
    evaluation = evaluation or load_evaluation()
    kinds = [k for k in evaluation.order_kinds if k in physical]
    failures = []
    for channel in evaluation.order_channels:
        for better, worse in pairwise(kinds):
            if not physical[better][channel] < physical[worse][channel]:
                failures.append(f"{channel}: {better} {physical[better][channel]:.4f} not "
                                f"below {worse} {physical[worse][channel]:.4f}")
    return failures
