import hashlib
import json
import os

import numpy as np
import pandas as pd
import pytest

from analysis.data.load import load_study
from analysis.data.trial_data import derive
from analysis.exceptions import IncompleteStudyError, MixedParticipantsError, StudyDataError
from mca_runtime.motion import CUE_CHANNELS
from ratings.inputs.knob.sampler import KnobSample
from ratings.recording.metadata import TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.recorder import Recorder
from study.store.folder import Study
from tests.analysis.planted_study import (
    CALIBRATION,
    CORRECTED,
    DROPOUT,
    MISSING,
    SECONDS,
    latent_rating,
    section_ids,
    simulator_cues,
    vehicle_motion,
)

FRAME_COLUMNS = {
    "participants": {"participant", "synthetic", "status", "age", "gender", "experience",
                     "mileage_km", "licence", "analysed", "note", "planted"},
    "trials": {"participant", "synthetic", "block", "index", "attempt", "condition", "code",
               "repetition", "status", "file", "sha256", "analysed"},
    "cr": {"participant", "synthetic", "block", "condition", "code", "repetition", "trial",
           "sample", "t", "section", "cr", "cr_valid"},
    "omi": {"participant", "synthetic", "block", "condition", "repetition", "trial", "sample",
            "t", "section", *CUE_CHANNELS},
    "omi_stats": {"participant", "synthetic", "condition", "trial", "section", "n",
                  *(f"sumsq_{c}" for c in CUE_CHANNELS), *(f"maxabs_{c}" for c in CUE_CHANNELS)},
    "pr": {"participant", "synthetic", "condition", "code", "repetition", "trial", "pr",
           "source", "entered_by", "wall_time", "rating_id", "corrections", "recorded"},
    "spr": {"participant", "synthetic", "condition", "repetition", "trial", "section",
            "section_name", "spr", "source", "entered_by"},
}


@pytest.mark.slow
def test_frames_have_the_documented_columns_and_flag_synthetic_rows(planted_data):
    for name, columns in FRAME_COLUMNS.items():
        frame = getattr(planted_data, name)
        assert columns <= set(frame.columns), (name, columns - set(frame.columns))
        assert len(frame) and frame["synthetic"].all(), name
    assert planted_data.selection == "synthetic"


def _trial(data, participant, condition, repetition):
    rows = data.trials[(data.trials["participant"] == participant)
                       & (data.trials["condition"] == condition)
                       & (data.trials["repetition"] == repetition) & data.trials["analysed"]]
    return rows.iloc[0]


def test_cr_and_omi_at_5_hz_equal_the_generating_signals(planted, planted_data):
    trial = _trial(planted_data, "P01", "MCA_BM", 2)
    y_v = vehicle_motion(SECONDS)
    omi = y_v - simulator_cues(y_v, "MCA_BM")
    rating = latent_rating(planted.planted["P01"], omi, ("P01", int(trial["index"])))
    knob = np.clip(np.round([CALIBRATION.raw(r) for r in rating]), 0, 1023) * 10 / 1023
    cr = planted_data.cr[(planted_data.cr["participant"] == "P01")
                         & (planted_data.cr["trial"] == trial["index"])]
    np.testing.assert_allclose(cr["cr"], knob, atol=1e-12)  # one knob value held per block
    expected = omi.reshape(-1, 20, 6).mean(axis=1)
    got = planted_data.omi[(planted_data.omi["participant"] == "P01")
                           & (planted_data.omi["trial"] == trial["index"])]
    np.testing.assert_allclose(got[list(CUE_CHANNELS)], expected, atol=1e-12)
    majority = [np.bincount(block).argmax() for block in section_ids(SECONDS).reshape(-1, 20)]
    np.testing.assert_array_equal(cr["section"], majority)
    np.testing.assert_allclose(cr["t"], np.arange(round(SECONDS * 5)) * 0.2 + 0.095)
    stats = planted_data.omi_stats[(planted_data.omi_stats["participant"] == "P01")
                                   & (planted_data.omi_stats["trial"] == trial["index"])]
    assert stats["n"].sum() == round(SECONDS * 100)
    np.testing.assert_allclose(stats[[f"sumsq_{c}" for c in CUE_CHANNELS]].sum(), (omi**2).sum(0))
    np.testing.assert_allclose(stats[[f"maxabs_{c}" for c in CUE_CHANNELS]].max(),
                               np.abs(omi).max(0))


def test_block_means_skip_lost_and_invalid_knob_samples(tmp_path):
    path = tmp_path / "gappy.mcap"
    n = 60
    values = np.linspace(0, 5.9, n)
    with Recorder(path, TrialMetadata(participant="X"), knob_calibration=CALIBRATION) as rec:
        for k in range(n):
            t = k * 0.01
            if k != 7:  # a lost vehicle message
                rec.write("/vehicle/motion", {"t": t, "f": [1.0, 0, 9.81], "omega": [0, 0, 0.1],
                                              "p": [0, 0, 0], "heading": 0.0, "speed": 1.0,
                                              "s": t, "section": 1 if k < 25 else 2})
            rec.write("/sim/cues", {"t": t, "f": [0.5, 0, 9.81], "omega": [0, 0, 0]})
            if 5 <= k < 15:
                continue  # lost knob samples
            raw = None if 20 <= k < 25 else CALIBRATION.raw(values[k])
            value = None if raw is None else CALIBRATION.rating(raw)
            rec.write("/rating/continuous", KnobSample(t, k, raw, value).message())
    derived = derive(read_recording(path, warn=False))
    valid = np.ones(n, bool)
    valid[5:15] = valid[20:25] = False
    expected = [values[b * 20:(b + 1) * 20][valid[b * 20:(b + 1) * 20]].mean() for b in range(3)]
    np.testing.assert_allclose(derived["cr"], expected)
    np.testing.assert_allclose(derived["cr_valid"], [10 / 20, 15 / 20, 1.0])
    np.testing.assert_allclose(derived["omi"][:, 0], 0.5)  # the 19 samples with both sources
    np.testing.assert_array_equal(derived["section"], [1, 2, 2])
    assert derived["stats_n"].sum() == n - 1
    assert derived["info"]["knob_flags"] == {"ok": 45, "no_value": 5}


def test_corrected_pr_uses_the_current_value_with_provenance(planted, planted_data):
    participant, index = CORRECTED
    row = planted_data.pr[(planted_data.pr["participant"] == participant)
                          & (planted_data.pr["trial"] == index)].iloc[0]
    assert row["source"] == "study.db" and row["corrections"] == 1
    with Study.open(planted.directory) as study:
        chain = [r for r in study.ratings(participant, current_only=False)
                 if r.index == index and r.kind == "PR"]
    first, final = chain  # the first entry and its correction
    assert final.replaces == first.id and first.value != final.value
    assert (row["pr"], row["rating_id"]) == (final.value, final.id)
    assert row["pr"] == row["recorded"]  # the recording has the final value only
    assert row["entered_by"] == "leader:test"
    notes = planted_data.quality[planted_data.quality["category"] == "rating"]
    assert any("corrected 1 time" in m for m in notes["message"])


def test_missing_trial_and_drop_out_are_stated_not_errors(planted_data):
    participant, index = MISSING
    assert not ((planted_data.cr["participant"] == participant)
                & (planted_data.cr["trial"] == index)).any()
    quality = planted_data.quality
    missing = quality[quality["category"] == "missing trial"]
    assert list(zip(missing["participant"], missing["trial"], strict=True)) == [MISSING]
    assert "technical" in missing["message"].iloc[0]
    people = planted_data.participants.set_index("participant")
    assert not people.loc[DROPOUT, "analysed"]
    assert "dropped out (sickness)" in people.loc[DROPOUT, "note"]
    assert DROPOUT not in set(planted_data.cr["participant"])
    assert people.loc[participant, "analysed"] and people.loc[participant, "trials_completed"] == 12


@pytest.mark.slow
def test_cached_load_equals_the_fresh_one(planted, planted_data):
    assert len(list((planted.directory / ".cache" / "analysis").glob("*.npz"))) == 77
    fresh = load_study(planted.directory, cache=False, processes=1)
    for name in ("cr", "omi", "omi_stats", "pr", "spr", "trials"):
        pd.testing.assert_frame_equal(getattr(fresh, name), getattr(planted_data, name),
                                      check_dtype=False)


def test_a_changed_recording_is_found_although_cached(planted_data, study_copy):
    folder = study_copy()
    target = sorted((folder / "recordings" / "P02").glob("*_T_r2.mcap"))[0]
    with open(target, "ab") as stream:
        stream.write(b"\0")
    with pytest.raises(StudyDataError, match=rf"{target.name}.*P02.*sha256 expected"):
        load_study(folder)


def test_a_flipped_byte_with_size_and_mtime_restored_is_found_through_the_cache(
        planted_data, study_copy):
    """Issue 22 item 4: the cache is keyed on content (sha256), not on size + mtime."""
    folder = study_copy()
    assert any((folder / ".cache" / "analysis").glob("*.npz"))       # a warm cache
    trials = planted_data.trials
    target = folder / trials.loc[trials["analysed"] & (trials["participant"] == "P05"),
                                 "file"].iloc[0]
    before = target.stat()
    content = bytearray(target.read_bytes())
    content[len(content) // 2] ^= 0x01
    target.write_bytes(bytes(content))
    os.utime(target, ns=(before.st_atime_ns, before.st_mtime_ns))
    after = target.stat()
    assert (after.st_size, after.st_mtime_ns) == (before.st_size, before.st_mtime_ns)
    with pytest.raises(StudyDataError, match=rf"{target.name}.*P05.*sha256 expected"):
        load_study(folder)                                           # cache on, as by default


@pytest.mark.slow
@pytest.mark.parametrize(("content", "what"), [
    (b"", "the file is empty"), (b"not mcap", "the file does not start with the MCAP")])
def test_an_empty_or_foreign_recording_is_named(planted_data, study_copy, content, what):
    folder = study_copy()  # (the files are mapped into memory to be read: an empty one too)
    target = sorted((folder / "recordings" / "P03").glob("*_T_r2.mcap"))[0]
    target.write_bytes(content)
    with pytest.raises(StudyDataError, match=rf"{target.name}.*not an MCAP recording: {what}"):
        load_study(folder, cache=False)


def test_a_missing_recording_is_named(planted_data, study_copy):
    folder = study_copy()
    target = sorted((folder / "recordings" / "P05").glob("*_K_r1.mcap"))[0]
    target.unlink()
    with pytest.raises(StudyDataError, match=rf"study inconsistent.*{target.name}.*participant "
                                             r"P05.*MCA_BM r1"):
        load_study(folder)


def test_recording_of_another_participant_is_inconsistent(planted_data, study_copy):
    folder = study_copy()
    ours = sorted((folder / "recordings" / "P01").glob("*.mcap"))[1]
    theirs = next(p for p in (folder / "recordings" / "P02").glob("*.mcap")
                  if p.name.split("_", 1)[1] == ours.name.split("_", 1)[1])
    ours.write_bytes(theirs.read_bytes())
    digest = hashlib.sha256(ours.read_bytes()).hexdigest()
    import sqlite3

    with sqlite3.connect(folder / "study.db") as db:
        db.execute("UPDATE trials SET sha256 = ? WHERE file = ?",
                   (digest, f"recordings/P01/{ours.name}"))
    with pytest.raises(StudyDataError, match=r"trial record participant: expected 'P01' "
                                             r"\(study.db\), found 'P02'"):
        load_study(folder)


def test_sessions_in_progress_refuse_unless_allowed(planted_data, study_copy):
    folder = study_copy()
    with Study.open(folder) as study:
        study.enrol_participant("P08", synthetic=True, planted={"weights": [0] * 6,
                                                                "window": 1})
    with pytest.raises(IncompleteStudyError, match=r"sessions in progress for P08 \(enrolled, 0 "
                                                   r"trials completed\).*--allow-incomplete"):
        load_study(folder)
    data = load_study(folder, allow_incomplete=True)
    assert "P08" in set(data.quality["participant"])
    assert not data.participants.set_index("participant").loc["P08", "analysed"]


def test_real_and_synthetic_participants_are_never_pooled_unasked(planted_data, study_copy):
    folder = study_copy()
    with Study.open(folder) as study:
        study.enrol_participant("R01", age=40)
    with pytest.raises(MixedParticipantsError, match=r"1 real and 7 synthetic.*--participants"):
        load_study(folder)
    data = load_study(folder, participants="synthetic")
    note = data.quality[data.quality["participant"] == "R01"]["message"].iloc[0]
    assert note == "real participant; analysed: synthetic"
    with pytest.raises(IncompleteStudyError, match="R01"):
        load_study(folder, participants="real")
    pooled = load_study(folder, participants="all", allow_incomplete=True)
    assert pooled.selection == "all"
    assert json.loads(pooled.participants.set_index("participant").loc["P01", "planted"])


def test_a_folder_without_study_is_refused(tmp_path):
    from study.exceptions import StudyFolderError

    with pytest.raises(StudyFolderError, match=r"expected protocol\.toml"):
        load_study(tmp_path)
