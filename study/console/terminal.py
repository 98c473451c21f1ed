"""The experiment leader's terminal console: a plain line-based UI with injectable input.

What the leader sees and does (thesis ch. 6.4, 8.5.5):

* the current trial by its **blinded code** only (never the condition name), position in the
  plan, attempt, loop type and rating methods;
* during a drive: elapsed time and the live knob value, one status line per
  ``live_interval_s`` of wall clock;
* prompts with validated, typed answers: the post-hoc rating PR (a number >= 0; above 10 is
  allowed), the section rating SPR when the car leaves a rated section (0-10), whether the
  training ratings were consistent, the abort reason; every entered value can be corrected
  right away — a correction is a new record that replaces the previous one;
* the abort key during a drive (``a`` + Enter), then the reason (sickness, technical, other);
* the break countdown.

Input comes from a :class:`ConsoleInput`: :class:`TerminalInput` (lines typed on stdin, read
by a background thread so that a drive never waits for the keyboard), :class:`ScriptedInput`
(tests) or the synthetic leader (:mod:`study.synthetic.leader`). ``answer(prompt)`` blocks
for the answer to a prompt; ``key(t, waiting)`` is polled every cycle of a drive and returns
a line typed meanwhile, or None.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, TextIO

from study.exceptions import ConsoleInputError

__all__ = [
    "ABORT_KEYS",
    "Console",
    "ConsoleInput",
    "Prompt",
    "ScriptedInput",
    "TerminalInput",
    "parse_rating",
]

ABORT_KEYS = ("a", "abort")
"""Lines that abort the running drive."""
_REASONS = {"s": "sickness", "sickness": "sickness", "t": "technical", "technical": "technical",
            "o": "other", "other": "other"}
_YES, _NO = ("y", "yes", "j", "ja"), ("n", "no", "nein")


@dataclass(frozen=True)
class Prompt:
    """A question on the console.

    Attributes
    ----------
    kind : str
        ``posthoc``, ``section``, ``confirm`` (Enter or a corrected value), ``training``,
        ``abort_reason`` or ``continue``.
    text : str
        What is shown.
    code : str
        Blinded code of the trial.
    section : int or None
        Section id (``section`` and its ``confirm``).
    detail : Mapping
        Extra facts shown with the prompt (``training``: ``r`` of the last two drives).
    """

    kind: str
    text: str
    code: str = ""
    section: int | None = None
    detail: Mapping[str, Any] = field(default_factory=dict)


class ConsoleInput(Protocol):
    """Where the console's answers come from."""

    def answer(self, prompt: Prompt) -> str:
        """Return the answer to ``prompt`` (blocking)."""

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        """Return a line typed during a drive at trial time ``t`` [s], or None (non-blocking).

        ``waiting`` is the oldest announced prompt not yet answered (a section rating asked
        while the participant drives on), if any.
        """


class TerminalInput:
    """Lines typed on a text stream (stdin), read by a daemon thread into a queue.

    Parameters
    ----------
    stream : TextIO
        Where lines come from.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._stream = stream if stream is not None else sys.stdin
        threading.Thread(target=self._read, name="console-input", daemon=True).start()

    def _read(self) -> None:
        for line in self._stream:
            self._lines.put(line.rstrip("\r\n"))
        self._lines.put(None)

    def answer(self, prompt: Prompt) -> str:
        """Wait for the next line."""
        line = self._lines.get()
        if line is None:
            self._lines.put(None)
            raise ConsoleInputError(f"console input ended while asking: {prompt.text}")
        return line

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        """Return the next line if one was typed, else None."""
        try:
            line = self._lines.get_nowait()
        except queue.Empty:
            return None
        if line is None:
            self._lines.put(None)
        return line


class ScriptedInput:
    """Answers from a list, for tests.

    Parameters
    ----------
    answers : iterable of str
        Answers to blocking prompts, in order.
    keys : callable, optional
        ``keys(t, waiting) -> str | None`` for lines typed during a drive.
    """

    def __init__(self, answers: Iterable[str] = (),
                 keys: Callable[[float, Prompt | None], str | None] | None = None) -> None:
        self._answers = list(answers)
        self._keys = keys
        self.asked: list[Prompt] = []
        """Every blocking prompt, in order."""

    def answer(self, prompt: Prompt) -> str:
        """Return the next scripted answer."""
        self.asked.append(prompt)
        if not self._answers:
            raise ConsoleInputError(f"scripted console input exhausted at: {prompt.text}")
        return self._answers.pop(0)

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        """Return what ``keys`` gives (None without it)."""
        return None if self._keys is None else self._keys(t, waiting)


def parse_rating(text: str, *, upper: float | None) -> float:
    """Parse a typed rating: a finite number >= 0 (and <= ``upper`` if given).

    Raises
    ------
    ValueError
        With the reason, to be shown before asking again.
    """
    try:
        value = float(text.strip().replace(",", "."))
    except ValueError:
        raise ValueError(f"expected a number, found {text.strip()!r}") from None
    if not math.isfinite(value) or value < 0 or (upper is not None and value > upper):
        scale = "≥ 0" if upper is None else f"from 0 to {upper:g}"
        raise ValueError(f"expected a rating {scale}, found {text.strip()}")
    return value


class Console:
    """The leader's console (lifecycle: one per session).

    Parameters
    ----------
    input : ConsoleInput
    output : TextIO
        Where prompts and status lines go (default stdout).
    live_interval_s : float
        Wall time between two live status lines during a drive [s] (0: none).
    clock : callable
        Monotonic wall clock [s].
    """

    def __init__(self, input: ConsoleInput, output: TextIO | None = None, *,
                 live_interval_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.input = input
        self.output = output if output is not None else sys.stdout
        self.live_interval_s = live_interval_s
        self.clock = clock
        self._next_live = -math.inf
        self._pending: list[Prompt] = []
        self._code = ""

    def say(self, text: str) -> None:
        """Print one line."""
        print(text, file=self.output, flush=True)

    # -- blocking questions ------------------------------------------------------------------

    def _ask(self, prompt: Prompt) -> str:
        self.say(prompt.text)
        return self.input.answer(prompt).strip()

    def _ask_rating(self, prompt: Prompt, upper: float | None) -> float:
        while True:
            try:
                return parse_rating(self._ask(prompt), upper=upper)
            except ValueError as error:
                self.say(f"  invalid: {error}; try again")

    def _enter(self, prompt: Prompt, upper: float | None, record: Callable[[float], None],
               label: str) -> None:
        value = self._ask_rating(prompt, upper)
        while True:
            record(value)
            confirm = Prompt("confirm", f"  {label} = {value:g} recorded. Enter to confirm, or "
                             "type a corrected value:", prompt.code, prompt.section)
            text = self._ask(confirm)
            if not text:
                return
            try:
                value = parse_rating(text, upper=upper)
            except ValueError as error:
                self.say(f"  invalid: {error}; {label} stays {value:g}")
                return

    def ask_posthoc(self, code: str, record: Callable[[float], None]) -> None:
        """Ask the PR of the drive just ended; ``record(value)`` runs on every entry."""
        prompt = Prompt("posthoc", f"[{code}] post-hoc rating PR of the whole drive (≥ 0, may "
                        "exceed 10):", code)
        self._enter(prompt, None, record, "PR")

    def ask_section(self, code: str, section: int, name: str,
                    record: Callable[[float], None]) -> None:
        """Ask the SPR of a section the car just left; ``record(value)`` on every entry."""
        prompt = self._section_prompt(code, section, name)
        self._enter(prompt, 10.0, record, f"SPR {section}")

    def ask_training_consistent(self, phase: str, r: float | None) -> bool:
        """Ask whether the training ratings were consistent (ch. 6.4.2)."""
        shown = "" if r is None else f" (CR of the last two drives: r = {r:.2f})"
        prompt = Prompt("training", f"training {phase!r} done{shown}. Were the ratings "
                        "consistent? [y/n]:", detail={} if r is None else {"r": r})
        return self._yes_no(prompt)

    def ask_abort_reason(self, code: str) -> str:
        """Ask why the drive was aborted: ``sickness``, ``technical`` or ``other``."""
        prompt = Prompt("abort_reason", f"[{code}] abort reason: (s)ickness, (t)echnical, "
                        "(o)ther:", code)
        while True:
            reason = _REASONS.get(self._ask(prompt).lower())
            if reason is not None:
                return reason
            self.say("  invalid: expected s, t or o")

    def ask_continue(self, what: str) -> bool:
        """Ask whether to go on now (after an abort) — no: the session pauses."""
        return self._yes_no(Prompt("continue", f"{what}. Continue with the next trial now? "
                                   "[y/n]:"))

    def _yes_no(self, prompt: Prompt) -> bool:
        while True:
            text = self._ask(prompt).lower()
            if text in _YES:
                return True
            if text in _NO:
                return False
            self.say("  invalid: expected y or n")

    # -- during a drive ----------------------------------------------------------------------

    def trial_header(self, position: int, total: int, code: str, *, kind: str, attempt: int,
                     loop: str, ratings: Iterable[str], duration_s: float) -> None:
        """Announce a drive (blinded code only)."""
        self._code = code
        self._pending.clear()
        self._next_live = -math.inf
        again = f", attempt {attempt}" if attempt > 1 else ""
        self.say(f"--- trial {position}/{total}: code {code} ({kind}{again}), {loop} loop, "
                 f"{'+'.join(ratings)}, {duration_s:.0f} s — type 'a' + Enter to abort")

    def live(self, t: float, duration_s: float, value: float | None, *,
             knob: bool = True) -> None:
        """Print the status line if ``live_interval_s`` has passed.

        Elapsed time of the drive, and the live knob ``value`` (0-10; None: no valid value)
        when the drive is rated continuously (``knob``).
        """
        if self.live_interval_s <= 0:
            return
        now = self.clock()
        if now < self._next_live:
            return
        self._next_live = now + self.live_interval_s
        shown = ""
        if knob:
            shown = "  knob   --" if value is None else f"  knob {value:4.1f}"
        waiting = f"  (waiting: SPR {self._pending[0].section})" if self._pending else ""
        self.say(f"[{self._code}] {_clock(t)} / {_clock(duration_s)}{shown}{waiting}")

    def announce_section(self, code: str, section: int, name: str) -> None:
        """Ask an SPR without waiting (real time): the answer comes through :meth:`poll`."""
        prompt = self._section_prompt(code, section, name)
        self._pending.append(prompt)
        self.say(prompt.text)

    def poll(self, t: float) -> tuple[str, Any] | None:
        """Read a line typed during the drive.

        Returns
        -------
        tuple or None
            ``("abort", None)``; ``("section", (section, value))`` answering the oldest
            announced SPR; ``("correct", (section, value))`` for ``c SECTION VALUE``;
            ``None`` when nothing (valid) was typed.
        """
        line = self.input.key(t, self._pending[0] if self._pending else None)
        if line is None:
            return None
        text = line.strip().lower()
        if text in ABORT_KEYS:
            return ("abort", None)
        if text.startswith("c "):
            parts = text.split()
            try:
                section, value = int(parts[1]), parse_rating(parts[2], upper=10.0)
            except (IndexError, ValueError) as error:
                self.say(f"  invalid correction {line!r}: expected 'c SECTION VALUE' ({error})")
                return None
            return ("correct", (section, value))
        if not self._pending:
            if text:
                self.say(f"  ignored {line!r}: no question is open ('a' aborts the drive)")
            return None
        try:
            value = parse_rating(text, upper=10.0)
        except ValueError as error:
            self.say(f"  invalid: {error}; SPR {self._pending[0].section} still open")
            return None
        prompt = self._pending.pop(0)
        self.say(f"  SPR {prompt.section} = {value:g} recorded (correct with 'c "
                 f"{prompt.section} VALUE')")
        return ("section", (prompt.section, value))

    def open_sections(self) -> list[int]:
        """Section ids announced and not yet answered (asked again at the end of a drive)."""
        sections = [p.section for p in self._pending]
        self._pending.clear()
        return sections

    def _section_prompt(self, code: str, section: int, name: str) -> Prompt:
        return Prompt("section", f"[{code}] section rating SPR of section {section} ({name}), "
                      "0-10:", code, section)

    # -- breaks ------------------------------------------------------------------------------

    def break_countdown(self, seconds: float, *, wait: bool,
                        sleep: Callable[[float], None] = time.sleep,
                        every_s: float = 30.0) -> float:
        """Hold a break of ``seconds`` with a countdown; return the wall time waited [s].

        ``wait=False`` (fast synthetic sessions only) announces the break and returns 0.
        """
        if not wait:
            self.say(f"break of {seconds:.0f} s (not waited: fast synthetic session)")
            return 0.0
        start = self.clock()
        self.say(f"break: {_clock(seconds)} — the next trial starts after it")
        while (left := seconds - (self.clock() - start)) > 0:
            sleep(min(left, every_s))
            left = seconds - (self.clock() - start)
            if left > 0.5:
                self.say(f"break: {_clock(left)} left")
        self.say("break over")
        return self.clock() - start


def _clock(seconds: float) -> str:
    whole = max(0, round(seconds))
    return f"{whole // 60:02d}:{whole % 60:02d}"
