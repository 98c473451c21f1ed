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
    evidence = ["training drive K (attempt 1): CR mean 3.0", "r = 0.42 between the last two"]
    assert console.ask_training_consistent("training", evidence, 0.42) is False
    assert "CR mean 3.0" in console.output.getvalue() and "r = 0.42" in console.output.getvalue()
    assert console.ask_abort_reason("K") == "technical"
    assert console.ask_continue("trial K aborted") is True
    assert [p.kind for p in console.input.asked] == [
        "training", "training", "abort_reason", "abort_reason", "continue"]


def test_a_correction_at_the_confirmation_prints_the_old_and_the_new_value():
    console = _console(["5", "6", ""])
    recorded = []
    console.ask_section("K", 2, "Roundabout", recorded.append)
    assert recorded == [5.0, 6.0] and "SPR 2: 5 → 6 (corrected)" in console.output.getvalue()


def test_the_leader_starts_each_drive_or_pauses():
    console = _console(["x", "", "p"])
    start = {"kind": "trial", "attempt": 2, "max_attempts": 3, "loop": "open",
             "ratings": ("CR", "PR"), "duration_s": 300, "countdown_s": None}
    assert console.ask_start(3, 9, "K", **start) is True
    assert console.ask_start(3, 9, "K", **start) is False
    text = console.output.getvalue()
    assert "code K (trial, attempt 2 of 3)" in text and "invalid: expected Enter" in text
    assert [p.kind for p in console.input.asked] == ["start"] * 3


def test_a_countdown_starts_the_drive_by_itself_or_when_told_and_p_pauses():
    now = [0.0]

    def sleep(seconds):
        now[0] += seconds

    start = {"kind": "trial", "attempt": 1, "max_attempts": 3, "loop": "open",
             "ratings": ("CR",), "duration_s": 60, "countdown_s": 10}
    quiet = _console(clock=lambda: now[0])
    assert quiet.ask_start(1, 2, "K", sleep=sleep, **start) is True and now[0] >= 10
    assert "starts in 5 s" in quiet.output.getvalue()
    typed = iter([None, None, "", None])
    now[0] = 0.0
    early = _console(keys=lambda t, w: next(typed, None), clock=lambda: now[0])
    assert early.ask_start(1, 2, "K", sleep=sleep, **start) is True and now[0] < 1
    pausing = _console(keys=lambda t, w: "p", clock=lambda: now[0])
    assert pausing.ask_start(1, 2, "K", sleep=sleep, **start) is False


def test_after_an_abort_the_leader_chooses_and_missing_needs_a_reason():
    console = _console(["?", "", "l", "m", "", "participant left early", "r", "p"])
    ask = {"attempt": 3, "max_attempts": 3, "default": "missing"}
    first = console.ask_after_abort("K", attempt=1, max_attempts=3, default="now")
    assert first.choice == "now" and "attempt 1 of 3; 2 left" in console.output.getvalue()
    assert console.ask_after_abort("K", **ask).choice == "later"
    missing = console.ask_after_abort("K", **ask)
    assert (missing.choice, missing.reason) == ("missing", "participant left early")
    assert console.ask_after_abort("K", **ask).choice == "now"
    assert console.ask_after_abort("K", **ask).choice == "pause"
    text = console.output.getvalue()
    assert "all attempts used" in text and "a reason is needed" in text
    assert "invalid: expected Enter, r, l, m or p" in text


def test_keys_during_a_drive_abort_answer_chosen_sections_and_correct_them():
    typed = iter(["hello", "a", "4", "c 2 5.5", "c 2 11", "11", "9=1", "5=2", "3", "3"])
    console = _console(keys=lambda t, waiting: next(typed, None))
    console.trial_header(2, 9, "P", kind="trial", attempt=1, loop="closed",
                         ratings=("SPR", "PR"), duration_s=300)
    assert console.poll(0.0) is None                          # no open question: ignored
    assert console.poll(0.1) == ("abort", None)
    console.announce_section("P", 2, "Roundabout")
    assert console.poll(0.2) == ("section", (2, 4.0))
    assert console.poll(0.3) == ("correct", (2, 5.5))
    assert console.poll(0.4) is None                          # 11 is off the SPR scale
    console.announce_section("P", 3, "Sharp hilltop")
    console.announce_section("P", 5, "S-curves")
    assert console.poll(0.5) is None                          # 11 again
    assert console.poll(0.6) is None                          # 9 has no open prompt
    assert console.poll(0.7) == ("section", (5, 2.0))         # the leader chose section 5
    assert console.poll(0.8) == ("section", (3, 3.0))         # the oldest open one
    assert console.open_sections() == []
    assert console.poll(0.9) is None                          # "3": nothing open any more
    text = console.output.getvalue()
    assert "code P" in text and "SPR 2 (Roundabout) = 4 recorded" in text
    assert "invalid correction" in text and "section '9' has no open prompt" in text
    assert "open SPR: 3" in text


def test_live_status_lines_show_the_time_left_and_every_open_prompt():
    now = [0.0]
    console = _console(live_interval_s=1.0, clock=lambda: now[0])
    console.trial_header(1, 3, "K", kind="trial", attempt=2, loop="open",
                         ratings=("CR", "PR"), duration_s=299.5)
    for step in range(250):
        now[0] = step * 0.01
        console.live(step * 0.01, 299.5, 3.25)
        if step == 120:
            console.announce_section("K", 4, "Sharp turn")
    lines = [line for line in console.output.getvalue().splitlines() if line.startswith("[K] 0")]
    assert lines[:2] == ["[K] 00:00 / 05:00 (05:00 left)  knob  3.2",
                         "[K] 00:01 / 05:00 (04:59 left)  knob  3.2"]
    assert "open SPR: 4 (Sharp turn)" in lines[2]
    assert "attempt 2" in console.output.getvalue()


def test_the_break_countdown_can_be_skipped_extended_and_reports_its_progress():
    now = [0.0]

    def sleep(seconds):
        now[0] += seconds

    console = _console(clock=lambda: now[0])
    progress = []
    full = console.break_countdown(120, wait=True, sleep=sleep,
                                   progress=lambda taken, left: progress.append(left))
    assert full.taken_s == pytest.approx(120) and not full.skipped
    assert "break: 01:30 left" in console.output.getvalue()
    assert len(progress) >= 20 and progress == sorted(progress, reverse=True)
    assert console.break_countdown(120, wait=False, sleep=sleep).taken_s == 0
    typed = {10.0: "+30", 50.0: "s"}
    now[0] = 0.0
    keys = _console(keys=lambda t, w: typed.pop(round(t, 1), None), clock=lambda: now[0])
    result = keys.break_countdown(60, wait=True, sleep=sleep)
    assert result.skipped and result.extended_s == 30 and result.taken_s == pytest.approx(50)
    assert "extended by 30 s" in keys.output.getvalue()


def test_the_quality_question_names_what_is_past_the_thresholds():
    console = _console(["y"])
    assert console.ask_repeat_for_quality("K", ["40 samples missing (0.13 % > 0.1 %)"])
    assert "40 samples missing" in console.output.getvalue()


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
