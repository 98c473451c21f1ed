"""The console input of a synthetic session: the synthetic participant and leader answer.

:class:`SyntheticInput` is a :class:`study.console.terminal.ConsoleInput`. During a drive it holds
the participant's :class:`study.synthetic.participant.SyntheticTrial` (set by the session with
:meth:`SyntheticInput.begin`) and answers from it: the PR from the drive's peak rating, an
SPR from the ratings inside the section, Enter to confirm an entry. The leader's training
judgement uses the correlation of the last two training drives' recorded CR that the console
shows with the question (ch. 6.4.2's "visual inspection", threshold in the population file).
A participant planted to drop out presses the abort key during the first drive after the
training and gives motion sickness as the reason.
"""

from __future__ import annotations

from study.console.terminal import Prompt
from study.exceptions import ConsoleInputError
from study.synthetic.participant import PlantedParameters, SyntheticTrial

__all__ = ["SyntheticInput"]


class SyntheticInput:
    """Answers of a synthetic participant and leader (lifecycle: one per session).

    Parameters
    ----------
    planted : PlantedParameters
    """

    def __init__(self, planted: PlantedParameters) -> None:
        self.planted = planted
        self.trial: SyntheticTrial | None = None
        self._abort_at: float | None = None
        self._aborting = False

    def begin(self, trial: SyntheticTrial, abort_at_s: float | None = None) -> None:
        """Start a drive: rate it with ``trial``; press abort at ``abort_at_s`` [s] if given."""
        self.trial = trial
        self._abort_at = abort_at_s
        self._aborting = False

    def answer(self, prompt: Prompt) -> str:
        """Answer a blocking prompt (module docstring)."""
        if prompt.kind in ("posthoc", "section") and self.trial is None:
            raise ConsoleInputError(f"synthetic participant: asked {prompt.text!r} outside a drive")
        if prompt.kind == "posthoc":
            return f"{self.trial.posthoc():g}"
        if prompt.kind == "section":
            return f"{self.trial.section(prompt.section):g}"
        if prompt.kind == "confirm":
            return ""
        if prompt.kind == "training":
            r = prompt.detail.get("r")
            return "y" if r is None or r >= self.planted.leader_consistent_r else "n"
        if prompt.kind == "abort_reason":
            return "s" if self._aborting else "o"
        if prompt.kind in ("continue", "start", "after_abort"):
            return "y" if prompt.kind == "continue" else ""  # start now; the default choice
        if prompt.kind == "missing_reason":
            return "synthetic session: the attempts of the planted leader are used up"
        if prompt.kind == "quality":
            return "n"  # a synthetic drive is kept as recorded
        raise ConsoleInputError(f"synthetic participant: no answer to {prompt.kind!r} prompts")

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        """Press abort when sick; answer an announced SPR at once."""
        if self._abort_at is not None and t >= self._abort_at and not self._aborting:
            self._aborting = True
            return "a"
        if waiting is not None and waiting.kind == "section":
            return self.answer(waiting)
        return None
