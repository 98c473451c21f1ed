"""A scripted experiment leader for real-time session tests: answers by prompt, types keys."""

from __future__ import annotations

from collections.abc import Callable

from study.console.terminal import Prompt


class ScriptedLeader:
    """Answers the console as a leader would (a :class:`study.console.terminal.ConsoleInput`).

    Enter to start every drive, PR 5 (then Enter), SPR 4 for each open section prompt
    (typed during the drive), "y" for the training, "n" to a proposed repeat; after an abort
    the next of ``after_abort`` (then Enter: the default), a ``missing_reason`` when asked.
    ``keys(leader, t)`` may type more during a drive (e.g. "a" to abort).

    Attributes
    ----------
    asked : list of Prompt
        Every blocking prompt, in order.
    """

    def __init__(self, after_abort: tuple[str, ...] = (), abort_reason: str = "t",
                 keys: Callable[[ScriptedLeader, float], str | None] | None = None) -> None:
        self.after_abort = list(after_abort)
        self.abort_reason = abort_reason
        self.keys = keys
        self.asked: list[Prompt] = []

    def answer(self, prompt: Prompt) -> str:
        self.asked.append(prompt)
        answers = {"posthoc": "5", "section": "4", "confirm": "", "training": "y",
                   "quality": "n", "abort_reason": self.abort_reason, "continue": "y",
                   "start": "", "missing_reason": "the link failed every time"}
        if prompt.kind == "after_abort":
            return self.after_abort.pop(0) if self.after_abort else ""
        return answers[prompt.kind]

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        typed = None if self.keys is None else self.keys(self, t)
        if typed is not None:
            return typed
        return "4" if waiting is not None and waiting.kind == "section" else None

    def kinds(self) -> list[str]:
        """The kinds of the prompts asked, in order."""
        return [p.kind for p in self.asked]
