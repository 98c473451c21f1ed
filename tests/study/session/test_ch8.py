"""The thesis-ch8 plan run end to end by a synthetic participant against the emulator over UDP.

The protocol is the shipped thesis-ch8.toml with two substitutions that keep its plan
structure (training, open-loop CR + PR pairwise, break after four ratings, closed-loop SPR of
seven sections + PR pairwise, a break after each drive): MCA_HYB, not yet registered, is
played by MCA_FILT with the hybrid conditions' scalings, and the 5-minute courses are short
test courses with the same section structure (7 rated sections for thesis-urban-7, driver
variant 5 for the open loop).
"""

from __future__ import annotations

import re

import pytest

import protocols
from ratings.recording.reader import read_recording
from study.session.runner import Session, SessionOptions
from tests.study.session_helpers import create_study, enrol_synthetic, quiet, short_manoeuvre


def _ch8_with_filt_for_hyb() -> str:
    text = protocols.data_path("studies", "thesis-ch8.toml").read_text(encoding="utf-8")
    text = text.replace('mca = "hyb"', 'mca = "filt"')
    return re.sub(r"(?m)^reference_\w+ = .*\n", "", text)


@pytest.mark.slow
def test_a_thesis_ch8_session_completes_with_every_recording_valid(tmp_path):
    study = create_study(tmp_path, _ch8_with_filt_for_hyb())
    enrol_synthetic(study, "P01")
    plan = study.plan("P01").trials
    assert [(t.phase, t.reserve) for t in plan] == [("training", False), ("training", True)] + [
        ("open-loop", False)] * 4 + [("closed-loop", False)] * 4
    for block in ("open-loop", "closed-loop"):
        codes = study.plan("P01").block_codes(block)
        assert sorted(codes[:2]) == sorted(codes[2:]) and len(set(codes[:2])) == 2  # pairwise
    options = SessionOptions(synthetic=True, fast=True, progress=False,
                             load_manoeuvre=short_manoeuvre)
    output = quiet()
    with Session(study, "P01", options, output=output) as session:
        result = session.run()
    assert result.stopped == "completed" and study.participant("P01").synthetic
    done = [t for t in study.trials("P01") if t.status == "completed"]
    assert [t.phase for t in done] == ["training"] + ["open-loop"] * 4 + ["closed-loop"] * 4
    stored = study.ratings("P01")
    for trial in done:
        pr = [r.value for r in stored if r.trial_id == trial.id and r.kind == "PR"]
        spr_stored = {r.section: r.value for r in stored
                      if r.trial_id == trial.id and r.kind == "SPR"}
        recording = read_recording(study.directory / trial.file, full_validation=True)
        assert recording.clean, (trial.file, recording.problems)
        assert recording.metadata.synthetic and recording.metadata.study == "thesis-ch8"
        n = short_manoeuvre(trial.manoeuvre).n
        assert len(recording["/vehicle/motion"]) == n
        if trial.phase == "open-loop":
            assert len(recording["/rating/continuous"]) == n
            # the rating logged in the recording is the one the store holds for the trial
            assert len(pr) == 1 and recording.effective_posthoc_rating() == pr[0]
            assert spr_stored == {}
        if trial.phase == "closed-loop":
            assert len(recording["/rating/continuous"]) == 0
            spr = recording.effective_section_ratings()
            assert list(spr.index) == [1, 2, 3, 4, 5, 6, 7]
            assert spr["value"].between(0, 10).all()
            assert spr["value"].to_dict() == spr_stored
            assert len(pr) == 1 and recording.effective_posthoc_rating() == pr[0]
    breaks = [e for e in study.events("P01") if e["kind"] == "break"]
    assert [e["planned_s"] for e in breaks] == [120.0] * 4   # after 4 ratings, after drives 1-3
    ratings = study.ratings("P01")
    assert sum(r.kind == "PR" for r in ratings) == 8
    assert sum(r.kind == "SPR" for r in ratings) == 28
    assert all(r.entered_by == "synthetic" for r in ratings)
