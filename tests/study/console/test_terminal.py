"""The leader's console driven by scripted answers: validation, corrections, keys, breaks."""

from __future__ import annotations

import io

import pytest

from study.console.terminal import Console, ScriptedInput, TerminalInput, parse_rating
from study.exceptions import ConsoleInputError


def _console(answers=(), keys=None, **kwargs) -> Console:
    return Console(ScriptedInput(answers, keys), io.StringIO(), **kwargs)


def test_posthoc_rejects_bad_values_and_records_every_correction():
    console = _console(["", "-1", "abc", "12.5", "13", ""])
    recorded = []
    console.ask_posthoc("K", recorded.append)
    assert recorded == [12.5, 13.0]                 # above 10 is allowed for the PR
    text = console.output.getvalue()
    assert text.count("invalid") == 3 and "PR = 13 recorded" in text


def test_section_ratings_are_on_the_0_to_10_scale():
    console = _console(["10.5", "7,5", "8", ""])
    recorded = []
    console.ask_section("H1", 3, "Sharp hilltop", recorded.append)
    assert recorded == [7.5, 8.0]
    assert "section 3 (Sharp hilltop)" in console.output.getvalue()
    assert "from 0 to 10, found 10.5" in console.output.getvalue()


def test_training_abort_reason_and_continue_questions_validate_their_answers():
    console = _console(["maybe", "n", "x", "t", "yes"])
    assert console.ask_training_consistent("training", 0.42) is False
    assert "r = 0.42" in console.output.getvalue()
    assert console.ask_abort_reason("K") == "technical"
    assert console.ask_continue("trial K aborted") is True
    assert [p.kind for p in console.input.asked] == [
        "training", "training", "abort_reason", "abort_reason", "continue"]


def test_keys_during_a_drive_abort_answer_announced_sections_and_correct_them():
    typed = iter(["hello", "a", "4", "c 2 5.5", "c 2 11", "11", "3"])
    console = _console(keys=lambda t, waiting: next(typed, None))
    console.trial_header(2, 9, "F2", kind="trial", attempt=1, loop="closed",
                         ratings=("SPR", "PR"), duration_s=300)
    assert console.poll(0.0) is None                          # no open question: ignored
    assert console.poll(0.1) == ("abort", None)
    console.announce_section("F2", 2, "Roundabout")
    assert console.poll(0.2) == ("section", (2, 4.0))
    assert console.poll(0.3) == ("correct", (2, 5.5))
    assert console.poll(0.4) is None                          # 11 is off the SPR scale
    console.announce_section("F2", 3, "Sharp hilltop")
    assert console.poll(0.5) is None and console.open_sections() == [3]
    assert console.poll(0.6) is None                          # "3": nothing open any more
    text = console.output.getvalue()
    assert "code F2" in text and "SPR 2 = 4 recorded" in text and "invalid correction" in text


def test_live_status_lines_are_throttled_by_the_wall_clock():
    now = [0.0]
    console = _console(live_interval_s=1.0, clock=lambda: now[0])
    console.trial_header(1, 3, "K", kind="trial", attempt=2, loop="open",
                         ratings=("CR", "PR"), duration_s=299.5)
    for step in range(250):
        now[0] = step * 0.01
        console.live(step * 0.01, 299.5, 3.25)
    lines = [line for line in console.output.getvalue().splitlines() if line.startswith("[K]")]
    assert lines == ["[K] 00:00 / 05:00  knob  3.2", "[K] 00:01 / 05:00  knob  3.2",
                     "[K] 00:02 / 05:00  knob  3.2"]
    assert "attempt 2" in console.output.getvalue()


def test_the_break_countdown_waits_the_whole_break_unless_told_not_to():
    now = [0.0]
    slept = []

    def sleep(seconds):
        slept.append(seconds)
        now[0] += seconds

    console = _console(clock=lambda: now[0])
    assert console.break_countdown(120, wait=True, sleep=sleep) == 120
    assert slept == [30, 30, 30, 30]
    assert "break: 01:30 left" in console.output.getvalue()
    assert console.break_countdown(120, wait=False, sleep=sleep) == 0
    assert len(slept) == 4


def test_end_of_input_is_an_error_not_a_silent_default():
    with pytest.raises(ConsoleInputError, match="scripted console input exhausted"):
        _console([]).ask_posthoc("K", lambda value: None)
    terminal = Console(TerminalInput(io.StringIO("4\n\n")), io.StringIO())
    recorded = []
    terminal.ask_posthoc("K", recorded.append)
    assert recorded == [4.0]
    with pytest.raises(ConsoleInputError, match="console input ended"):
        terminal.ask_abort_reason("K")


def test_parse_rating_accepts_decimal_commas_and_refuses_non_finite_values():
    assert parse_rating(" 3,5 ", upper=10) == 3.5
    # both ends of the scale are ratings; above the upper end only without one (PR)
    assert parse_rating("0", upper=10) == 0.0 and parse_rating("10", upper=10) == 10.0
    assert parse_rating("12,5", upper=None) == 12.5
    with pytest.raises(ValueError, match="expected"):
        parse_rating("10.01", upper=10)
    for text in ("nan", "inf", "-0.5"):
        with pytest.raises(ValueError, match="expected"):
            parse_rating(text, upper=None)
