"""Fast open-loop drives in lockstep blocks record what the sample-by-sample drive records."""

from __future__ import annotations

import dataclasses

import pandas as pd
import pytest

from ratings.recording.reader import read_recording
from study.session.runner import SessionOptions, run_session
from study.store.folder import Study
from study.synthetic.participant import draw_demographics, draw_planted
from tests.study.session_helpers import SMALL, create_study, short_manoeuvre

# The open-loop phase on a course with rated sections, rated CR + SPR + PR; no closed loop.
OPEN_SPR = SMALL.split('[[phases]]\nkind = "block"\nname = "closed"')[0].replace(
    'manoeuvre = "double-lane-change"\nratings = ["CR", "PR"]',
    'manoeuvre = "thesis-urban-7"\nratings = ["CR", "SPR", "PR"]\nsections = [1, 2, 3, 4, 5, 6, 7]',
) + SMALL.split("sections = [1, 2, 3, 4, 5, 6, 7]\nrandomization = \"pairwise\"\n")[1]
_SAMPLED = ("/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators",
            "/rating/continuous")
# Event details that depend on the link's timing, not on what was recorded.
_TIMING = ("bridge_statistics", "synthetic_knob_planned")


def _run(tmp_path, name: str, block: int, dropout_at: float | None):
    folder = create_study(tmp_path / name, OPEN_SPR)
    planted = dataclasses.replace(draw_planted(folder.seed, "P01", folder.protocol.knob),
                                  dropout_at=dropout_at)
    folder.enrol_participant("P01", **draw_demographics(folder.seed, "P01"), synthetic=True,
                             planted=planted.to_json())
    directory = folder.directory
    folder.close()
    options = SessionOptions(synthetic=True, fast=True, progress=False,
                             load_manoeuvre=short_manoeuvre, lockstep_block=block)
    result = run_session(directory, "P01", options)
    with Study.open(directory) as opened:
        trials = [(t.index, t.attempt, t.status, t.abort_reason) for t in opened.trials("P01")]
        files = {t.index: directory / t.file for t in opened.trials("P01") if t.file}
        ratings = [(r.index, r.kind, r.section, r.value) for r in opened.ratings("P01")]
    return result, trials, files, ratings


def _events(recording):
    frame = recording["/trial/events"]
    return [(t, kind, {} if kind in _TIMING else detail)
            for t, kind, detail in zip(frame["t [s]"], frame["kind"], frame["detail"],
                                       strict=True)]


@pytest.mark.slow
@pytest.mark.parametrize("dropout_at", [None, 0.37], ids=["completed", "sick-mid-drive"])
def test_blocks_record_the_same_trials_as_single_samples(tmp_path, dropout_at):
    one = _run(tmp_path, "one", 1, dropout_at)
    blocks = _run(tmp_path, "blocks", 100, dropout_at)
    assert blocks[0].stopped == one[0].stopped == ("completed" if dropout_at is None
                                                    else "dropped_out")
    assert blocks[1] == one[1]  # the same attempts, statuses, abort reasons
    assert blocks[3] == one[3] and len(one[3]) >= (15 if dropout_at is None else 1)  # SPR, PR
    assert blocks[2].keys() == one[2].keys()
    for index, path in one[2].items():
        a = read_recording(path, full_validation=True)
        b = read_recording(blocks[2][index], full_validation=True)
        assert a.clean and b.clean, (a.problems, b.problems)
        assert a.metadata.extra["link"] == b.metadata.extra["link"] == "udp lockstep"
        for topic in _SAMPLED:
            pd.testing.assert_frame_equal(b[topic], a[topic], obj=topic)
        assert _events(b) == _events(a)
        for topic in ("/rating/section", "/rating/posthoc"):
            columns = [c for c in a[topic].columns if not c.startswith("wall_time")]
            pd.testing.assert_frame_equal(b[topic][columns], a[topic][columns], obj=topic)
    if dropout_at is not None:  # the sick drive stops at the same sample in both
        aborted = [index for index, _, status, _ in one[1] if status == "aborted"]
        assert len(aborted) == 1
        frame = read_recording(blocks[2][aborted[0]])["/vehicle/motion"]
        assert 0 < len(frame) < short_manoeuvre("thesis-urban-7").n
