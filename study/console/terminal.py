"""The experiment leader's terminal console: a plain line-based UI with injectable input.

What the leader sees and does (thesis ch. 6.4, 8.5.5):

* the current trial by its **blinded code** only (never the condition name), its position in
  the plan, attempt k of the protocol's maximum, loop type and rating methods;
* the **start of every drive** is the leader's: Enter when the participant is ready (or a
  countdown the protocol sets, which Enter cuts short); ``p`` pauses the session instead;
* during a drive: elapsed and remaining time, the live knob value and every **open section
  prompt** (each names its section and stays on the status line until answered), one status
  line per ``live_interval_s`` of wall clock;
* prompts with validated, typed answers: the post-hoc rating PR (a number >= 0; above 10 is
  allowed), the section rating SPR (0-10: ``VALUE`` goes to the oldest open section, which the
  prompt names, ``S=VALUE`` to section S), the training judgement (with the evidence: the CR
  of the training drives and r between them where it is defined); every entered value can be
  corrected — ``c S VALUE`` during the drive, or a new value at the confirmation — and the
  console prints the old and the new value;
* the abort key during a drive (``a`` + Enter), then the reason (sickness, technical, other),
  then **what happens next**: repeat now, repeat later in the session, mark the trial missing
  (with a reason) or pause — never in silence, also when the attempts are used up;
* the **quality of each drive** when it ends (missing samples, deadline misses, supervision
  stops, knob gaps), with the proposal to repeat it when a value is past the protocol's
  threshold;
* breaks with a countdown that ``s`` skips and ``+N`` extends by N seconds.

Input comes from a :class:`ConsoleInput`: :class:`TerminalInput` (stdin, read by a background
thread so that a drive never waits for the keyboard; on a terminal with a keyboard knob it
reads single keys: ↑/↓, PgUp/PgDn, Home/End turn the knob, everything else edits the line),
:class:`ScriptedInput` (tests) or the synthetic leader (:mod:`study.synthetic.leader`).
``answer(prompt)`` blocks for the answer to a prompt; ``key(t, waiting)`` is polled during
drives and breaks and returns a line typed meanwhile, or None.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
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
    "AfterAbort",
    "BreakResult",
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
_PROMPT_IDS = itertools.count(1)
_KNOB_KEYS = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[5~": "page_up", "\x1b[6~": "page_down",
              "\x1b[H": "home", "\x1b[1~": "home", "\x1b[F": "end", "\x1b[4~": "end"}


@dataclass(frozen=True)
class Prompt:
    """A question on the console.

    Attributes
    ----------
    kind : str
        ``start``, ``posthoc``, ``section``, ``confirm`` (Enter or a corrected value),
        ``training``, ``abort_reason``, ``after_abort``, ``missing_reason``, ``quality``
        or ``continue``.
    text : str
        What is shown.
    code : str
        Blinded code of the trial.
    section : int or None
        Section id (``section`` and its ``confirm``).
    detail : Mapping
        Facts shown with the prompt (``training``: ``r``; ``after_abort``: ``attempt``,
        ``max_attempts``, ``default``; ``quality``: the values past their thresholds).
    id : int
        Unique per prompt (answers from a second input, the web console, name it).
    """

    kind: str
    text: str
    code: str = ""
    section: int | None = None
    detail: Mapping[str, Any] = field(default_factory=dict)
    id: int = field(default_factory=lambda: next(_PROMPT_IDS))


@dataclass(frozen=True)
class AfterAbort:
    """The leader's choice after an aborted drive.

    Attributes
    ----------
    choice : str
        ``now`` (repeat now), ``later`` (repeat after the other trials of the session),
        ``missing`` (no further attempt; the trial is missing) or ``pause``.
    reason : str
        Why the trial is missing (``missing`` only).
    """

    choice: str
    reason: str = ""


@dataclass(frozen=True)
class BreakResult:
    """How a break went: ``taken_s`` [s] of wall clock, ``skipped`` early, ``extended_s`` [s]."""

    taken_s: float
    skipped: bool = False
    extended_s: float = 0.0


class ConsoleInput(Protocol):
    """Where the console's answers come from."""

    def answer(self, prompt: Prompt) -> str:
        """Return the answer to ``prompt`` (blocking)."""

    def key(self, t: float, waiting: Prompt | None) -> str | None:
        """Return a line typed during a drive (trial time ``t`` [s]) or a break, or None.

        ``waiting`` is the oldest open prompt (a section rating asked while the participant
        drives on), if any.
        """


class TerminalInput:
    """Lines typed on a text stream (stdin), read by a daemon thread into a queue.

    Parameters
    ----------
    stream : TextIO
        Where lines come from.
    knob : object, optional
        A keyboard knob (``press(key)``): on a terminal, ↑/↓, PgUp/PgDn, Home/End turn it and
        the other keys edit the line (read one at a time, echoed).
    echo : TextIO, optional
        Where typed characters are echoed in key mode (default stdout).
    """

    def __init__(self, stream: TextIO | None = None, knob: Any = None,
                 echo: TextIO | None = None) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._stream = stream if stream is not None else sys.stdin
        self.knob = knob
        self._echo = echo if echo is not None else sys.stdout
        keys = knob is not None and _is_terminal(self._stream)
        target = self._read_keys if keys else self._read_lines
        threading.Thread(target=target, name="console-input", daemon=True).start()

    def _read_lines(self) -> None:
        for line in self._stream:
            self._lines.put(line.rstrip("\r\n"))
        self._lines.put(None)

    def _read_keys(self) -> None:
        """Single keys in cbreak mode: knob keys turn the knob, the rest edits a line."""
        import termios
        import tty

        fd = self._stream.fileno()
        saved = termios.tcgetattr(fd)
        try:
            tty.setcbreak(fd)
            buffer, pending = "", ""
            while chunk := os.read(fd, 64).decode("utf-8", "replace"):
                for char in chunk:
                    pending += char
                    if pending.startswith("\x1b"):
                        if pending in _KNOB_KEYS:
                            self.knob.press(_KNOB_KEYS[pending])
                            pending = ""
                        elif len(pending) > 4 or not any(k.startswith(pending) for k in _KNOB_KEYS):
                            pending = ""
                        continue
                    pending = ""
                    if char in "\r\n":
                        self._echo.write("\n")
                        self._lines.put(buffer)
                        buffer = ""
                    elif char in "\x7f\b":
                        if buffer:
                            buffer = buffer[:-1]
                            self._echo.write("\b \b")
                    elif char.isprintable():
                        buffer += char
                        self._echo.write(char)
                    self._echo.flush()
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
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


def _is_terminal(stream: TextIO) -> bool:
    with contextlib.suppress(AttributeError, OSError, ValueError):
        return os.isatty(stream.fileno())
    return False


class ScriptedInput:
    """Answers from a list, for tests.

    Parameters
    ----------
    answers : iterable of str
        Answers to blocking prompts, in order.
    keys : callable, optional
        ``keys(t, waiting) -> str | None`` for lines typed during a drive or a break.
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
        self.status = ""
        """What the session is doing now, in words (the header of the status line)."""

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
                corrected = parse_rating(text, upper=upper)
            except ValueError as error:
                self.say(f"  invalid: {error}; {label} stays {value:g}")
                return
            self.say(f"  {label}: {value:g} → {corrected:g} (corrected)")
            value = corrected

    def ask_start(self, position: int, total: int, code: str, *, kind: str, attempt: int,
                  max_attempts: int, loop: str, ratings: Iterable[str], duration_s: float,
                  countdown_s: float | None, sleep: Callable[[float], None] = time.sleep) -> bool:
        """Ask the leader to start the next drive; False: the leader paused the session.

        With ``countdown_s`` the drive starts by itself after that many seconds unless the
        leader types ``p``; Enter starts it at once.
        """
        again = f"attempt {attempt} of {max_attempts}"
        head = (f"next: trial {position}/{total}, code {code} ({kind}, {again}), {loop} loop, "
                f"{'+'.join(ratings)}, {duration_s:.0f} s")
        if countdown_s is None:
            prompt = Prompt("start", f"{head} — Enter: start the drive, p: pause the session",
                            code, detail={"attempt": attempt, "max_attempts": max_attempts})
            while True:
                text = self._ask(prompt).lower()
                if text in ("", "s", "start"):
                    return True
                if text in ("p", "pause"):
                    return False
                self.say("  invalid: expected Enter (start) or p (pause)")
        self.say(f"{head} — starts in {countdown_s:.0f} s (Enter: now, p: pause the session)")
        end = self.clock() + countdown_s
        announced = math.ceil(countdown_s)
        while (left := end - self.clock()) > 0:
            line = self.input.key(0.0, None)
            if line is not None:
                text = line.strip().lower()
                if text in ("p", "pause"):
                    return False
                if text in ("", "s", "start"):
                    return True
            if math.ceil(left) < announced and math.ceil(left) % 5 == 0:
                announced = math.ceil(left)
                self.say(f"  starts in {announced} s")
            sleep(min(0.1, left))
        return True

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

    def ask_training_consistent(self, phase: str, evidence: Iterable[str],
                                r: float | None) -> bool:
        """Show the training drives' CR summary and ask whether the ratings were consistent."""
        lines = list(evidence)
        for line in lines:
            self.say(f"  {line}")
        prompt = Prompt("training", f"training {phase!r} done. Were the ratings consistent? "
                        "[y/n]:", detail={} if r is None else {"r": r})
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

    def ask_after_abort(self, code: str, *, attempt: int, max_attempts: int,
                        default: str) -> AfterAbort:
        """Ask what happens after an aborted attempt (``default`` on Enter)."""
        left = max_attempts - attempt
        used = (f"attempt {attempt} of {max_attempts}; " + (f"{left} left" if left > 0 else
                                                             "all attempts used"))
        names = {"now": "repeat now", "later": "repeat later in this session",
                 "missing": "mark the trial missing", "pause": "pause the session"}
        prompt = Prompt("after_abort", f"[{code}] {used}. Enter: {names[default]}; r: repeat "
                        "now, l: repeat later, m: mark missing, p: pause:", code,
                        detail={"attempt": attempt, "max_attempts": max_attempts,
                                "default": default})
        choices = {"": default, "r": "now", "l": "later", "m": "missing", "p": "pause"}
        while True:
            choice = choices.get(self._ask(prompt).lower())
            if choice is None:
                self.say("  invalid: expected Enter, r, l, m or p")
                continue
            if choice != "missing":
                return AfterAbort(choice)
            reason_prompt = Prompt("missing_reason", f"[{code}] why is the trial missing (one "
                                   "line, kept in the journal):", code)
            while not (reason := self._ask(reason_prompt)):
                self.say("  invalid: a reason is needed")
            return AfterAbort("missing", reason)

    def ask_repeat_for_quality(self, code: str, problems: Iterable[str]) -> bool:
        """Propose to repeat a drive whose data quality is past the thresholds."""
        shown = "; ".join(problems)
        return self._yes_no(Prompt("quality", f"[{code}] quality past the protocol's thresholds"
                                   f" ({shown}). Repeat this trial? [y/n]:", code,
                                   detail={"problems": shown}))

    def ask_continue(self, what: str) -> bool:
        """Ask whether to go on now — no: the session pauses."""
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

        Elapsed and remaining time of the drive, the live knob ``value`` (0-10; None: no
        valid value) when the drive is rated continuously, and every open section prompt.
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
        left = round(duration_s) - round(t)  # the shown times add up
        self.say(f"[{self._code}] {_clock(t)} / {_clock(duration_s)} ({_clock(left)} left)"
                 f"{shown}{self._open_prompts()}")

    def _open_prompts(self) -> str:
        if not self._pending:
            return ""
        first, *rest = self._pending
        others = "".join(f", {p.section} ({p.detail['name']})" for p in rest)
        return (f"  | open SPR: {first.section} ({first.detail['name']}){others} — VALUE for "
                f"{first.section}, S=VALUE for another")

    def announce_section(self, code: str, section: int, name: str) -> None:
        """Ask an SPR without waiting (real time): the answer comes through :meth:`poll`."""
        prompt = self._section_prompt(code, section, name)
        self._pending.append(prompt)
        self.say(prompt.text + " (type it during the drive; open prompts stay on the status "
                 "line)")

    def poll(self, t: float) -> tuple[str, Any] | None:
        """Read a line typed during the drive.

        Returns
        -------
        tuple or None
            ``("abort", None)``; ``("section", (section, value))`` answering an open SPR
            (``VALUE``: the oldest, ``S=VALUE``: section S); ``("correct", (section, value))``
            for ``c SECTION VALUE``; ``None`` when nothing (valid) was typed.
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
        target, entry = self._pending[0], text
        if "=" in text:
            head, _, entry = text.partition("=")
            chosen = [p for p in self._pending if head.strip() == str(p.section)]
            if not chosen:
                open_ = ", ".join(str(p.section) for p in self._pending)
                self.say(f"  invalid: section {head.strip()!r} has no open prompt (open: "
                         f"{open_})")
                return None
            target = chosen[0]
        try:
            value = parse_rating(entry, upper=10.0)
        except ValueError as error:
            self.say(f"  invalid: {error}; SPR {target.section} still open")
            return None
        self._pending.remove(target)
        left = ", ".join(str(p.section) for p in self._pending) or "none"
        self.say(f"  SPR {target.section} ({target.detail['name']}) = {value:g} recorded "
                 f"(correct with 'c {target.section} VALUE'); open SPR: {left}")
        return ("section", (target.section, value))

    def open_sections(self) -> list[int]:
        """Section ids announced and not yet answered (asked again at the end of a drive)."""
        sections = [p.section for p in self._pending]
        self._pending.clear()
        return sections

    def _section_prompt(self, code: str, section: int, name: str) -> Prompt:
        return Prompt("section", f"[{code}] section rating SPR of section {section} ({name}), "
                      "0-10:", code, section, detail={"name": name})

    # -- breaks ------------------------------------------------------------------------------

    def break_countdown(self, seconds: float, *, wait: bool,
                        sleep: Callable[[float], None] = time.sleep, every_s: float = 30.0,
                        progress: Callable[[float, float], None] | None = None,
                        progress_every_s: float = 5.0) -> BreakResult:
        """Hold a break of ``seconds`` with a countdown; ``s`` skips it, ``+N`` adds N s.

        ``progress(taken_s, left_s)`` runs every ``progress_every_s`` [s] so that an
        interrupted break can resume with the time left. ``wait=False`` (fast synthetic
        sessions only) announces the break and returns at once.
        """
        if not wait:
            self.say(f"break of {seconds:.0f} s (not waited: fast synthetic session)")
            return BreakResult(0.0)
        start, total, extended = self.clock(), float(seconds), 0.0
        self.say(f"break: {_clock(total)} — the next trial starts after it (s: skip the rest, "
                 "+N: N more seconds)")
        next_line, next_progress = start + every_s, start + progress_every_s
        while (left := total - (now := self.clock()) + start) > 0:
            line = self.input.key(now - start, None)
            if line is not None:
                text = line.strip().lower()
                if text in ("s", "skip"):
                    self.say(f"break skipped with {_clock(left)} left")
                    return BreakResult(self.clock() - start, True, extended)
                if text.startswith("+"):
                    try:
                        more = float(text[1:] or 60)
                    except ValueError:
                        more = math.nan
                    if not math.isfinite(more) or more <= 0:
                        self.say(f"  invalid {line!r}: expected +N (seconds) to extend")
                    else:
                        total, extended = total + more, extended + more
                        self.say(f"break extended by {more:.0f} s: {_clock(left + more)} left")
                elif text:
                    self.say(f"  ignored {line!r} during the break (s: skip, +N: extend)")
            if now >= next_line:
                next_line += every_s
                self.say(f"break: {_clock(left)} left")
            if progress is not None and now >= next_progress:
                next_progress += progress_every_s
                progress(now - start, left)
            sleep(min(left, 0.2))
        self.say("break over")
        return BreakResult(self.clock() - start, False, extended)


def _clock(seconds: float) -> str:
    whole = max(0, round(seconds))
    return f"{whole // 60:02d}:{whole % 60:02d}"
