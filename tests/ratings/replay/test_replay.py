"""Replay in Rerun: saved .rrd files read back through Rerun itself.

Every check reads the saved file with rerun-sdk (``rerun.chunk.RrdReader`` and the OSS server
``rr.server.Server`` on 127.0.0.1) and compares with the MCAP recording read independently
(``ratings.recording.reader``) and with the reference computations of ``mca_runtime``.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from cuelab.cli import main
from mca_runtime.simulator.actuators import actuator_lengths
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import crp_position
from mca_runtime.vestibular.dynamics import perceive
from mca_runtime.vestibular.models import MPC_OTOLITH, MPC_SEMICIRCULAR
from ratings.exceptions import RecordingError, ReplayError
from ratings.recording.metadata import MCA_CONFIG, TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.topics import t_to_ns
from ratings.replay.rerun import ReplayOptions, replay
from ratings.replay.scene import leg_end_points
from ratings.replay.signals import pair_on_union, perceived, section_spans, sim_time_ns
from ratings.replay.text import trial_document, trial_labels
from tests.ratings.replay_trial import CALIBRATION, study_metadata, write_trial

SECONDS = 10.0
N = 1000  # samples of the 10-s trial at 100 Hz
DIM = load_simulator("dim")
WALL_START_NS = 1_740_819_600_250_000_000  # 2025-03-01T09:00:00.25Z


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    """Two study trials and their replay side by side, saved once for the module."""
    folder = tmp_path_factory.mktemp("replay")
    first = write_trial(folder / "a.mcap", SECONDS)
    second = write_trial(
        folder / "b.mcap", SECONDS, abort=True,
        metadata=study_metadata(DIM, trial_index=2, blinded_code="B", repetition=2,
                                wall_clock_start="2025-03-01T09:20:00+01:00"),
    )
    rrd = folder / "both.rrd"
    result = replay([first, second], save=rrd)
    return first, second, rrd, result


def _rows(path: Path) -> dict[str, pa.Table]:
    """Temporal rows per entity (all chunks, sorted by sim_time)."""
    tables: dict[str, list[pa.Table]] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            tables.setdefault(chunk.entity_path, []).append(
                pa.Table.from_batches([chunk.to_record_batch()]))
    return {
        entity: pa.concat_tables(parts, promote_options="default").sort_by("sim_time")
        for entity, parts in tables.items()
    }


def _static(path: Path) -> dict[str, pa.RecordBatch]:
    return {c.entity_path: c.to_record_batch() for c in RrdReader(path).stream() if c.is_static}


def _ns(table: pa.Table, timeline: str = "sim_time") -> np.ndarray:
    return table.column(timeline).cast(pa.int64()).to_numpy()


def _scalars(table: pa.Table) -> list[list[float]]:
    return table.column("Scalars:scalars").to_pylist()


def _texts(table: pa.Table, component: str = "TextLog:text") -> list[str]:
    return [row[0] for row in table.column(component).to_pylist()]


@pytest.fixture(scope="module")
def rows(trials):
    return _rows(trials[2])


TEMPORAL_ENTITIES = sorted(
    [f"cues/{q}/{a}/{kind}" for q in ("f", "omega") for a in "xyz"
     for kind in ("physical", "perceived")]
    + [f"actuators/{m}/{k}" for m in ("tripod", "hexapod") for k in ("length", "stroke")]
    + ["actuators/usage/velocity", "actuators/usage/acceleration", "actuators/usage/limit",
       "rating/continuous", "rating/flagged/out_of_range", "rating/flagged/not_finite",
       "rating/flagged/no_value", "rating/section_boundaries", "rating/section_level",
       "rating/section_entries", "rating/posthoc", "sections/id", "knob/raw",
       "knob/calibration", "scene/tripod", "scene/tripod/hexapod", "scene/legs",
       "log/events", "log/ratings"]
)


def test_both_trials_have_every_entity_under_their_prefix(trials, rows):
    labels = [trial.label for trial in trials[3].trials]
    assert labels == ["trial_01_K_r1", "trial_02_B_r2"]
    for label in labels:
        found = sorted(e.removeprefix(f"/{label}/") for e in rows if e.startswith(f"/{label}/"))
        assert found == TEMPORAL_ENTITIES
        static = _static(trials[2])
        for name in ("info", "scene", "scene/floor", "scene/tripod/platform",
                     "scene/tripod/hexapod/platform", "scene/tripod/hexapod/crp"):
            assert f"/{label}/{name}" in static


def test_row_counts(trials, rows):
    recording = read_recording(trials[0])
    p = "/trial_01_K_r1"
    for q in ("f", "omega"):
        for axis in "xyz":
            assert rows[f"{p}/cues/{q}/{axis}/physical"].num_rows == N
            assert rows[f"{p}/cues/{q}/{axis}/perceived"].num_rows == N
    assert rows[f"{p}/rating/continuous"].num_rows == len(recording["/rating/continuous"]) == N
    assert rows[f"{p}/knob/raw"].num_rows == N
    for name in ("scene/tripod", "scene/tripod/hexapod", "scene/legs"):
        assert rows[f"{p}/{name}"].num_rows == N // 4  # 25 Hz from 100 Hz
    flags = recording["/rating/continuous"]["flag"].value_counts()
    for flag in ("out_of_range", "not_finite", "no_value"):
        assert rows[f"{p}/rating/flagged/{flag}"].num_rows == flags[flag]
    assert flags["out_of_range"] == 10
    assert rows[f"{p}/rating/posthoc"].num_rows == 2
    assert rows[f"{p}/rating/section_entries"].num_rows == 3
    assert rows[f"{p}/log/events"].num_rows == len(recording["/trial/events"])
    assert rows[f"{p}/log/ratings"].num_rows == 2 + 3 + 3  # PR, SPR, knob flag runs


def test_sim_time_is_the_recording_time_exactly_and_wall_time_follows_it(trials, rows):
    recording = read_recording(trials[0])
    p = "/trial_01_K_r1"
    for entity, topic in (("cues/f/x/physical", "/sim/cues"),
                          ("rating/continuous", "/rating/continuous"),
                          ("log/events", "/trial/events"),
                          ("actuators/tripod/length", "/sim/actuators")):
        want = [t_to_ns(t) for t in sorted(recording[topic]["t [s]"])]
        table = rows[f"{p}/{entity}"]
        np.testing.assert_array_equal(_ns(table), want)
        np.testing.assert_array_equal(_ns(table, "wall_time"), WALL_START_NS + np.array(want))
    decimated = [t_to_ns(t) for t in recording["/sim/command"]["t [s]"][::4]]
    np.testing.assert_array_equal(_ns(rows[f"{p}/scene/legs"]), decimated)
    second = rows["/trial_02_B_r2/cues/f/x/physical"]
    assert _ns(second, "wall_time")[0] == 1_740_817_200 * 10**9  # 09:20+01:00 = 08:20Z


def test_cues_and_perceived_cues_equal_the_recorded_signals_and_the_vestibular_model(
    trials, rows
):
    recording = read_recording(trials[0])
    for quantity, model in (("f", MPC_OTOLITH), ("omega", MPC_SEMICIRCULAR)):
        vehicle = recording.array("/vehicle/motion", quantity)
        simulator = recording.array("/sim/cues", quantity)
        vehicle_hat = perceive(model, vehicle, 0.01, start="steady")
        simulator_hat = perceive(model, simulator, 0.01, start="steady")
        for k, axis in enumerate("xyz"):
            base = f"/trial_01_K_r1/cues/{quantity}/{axis}"
            physical = np.array(_scalars(rows[f"{base}/physical"]))
            felt = np.array(_scalars(rows[f"{base}/perceived"]))
            np.testing.assert_array_equal(physical, np.column_stack((vehicle[:, k],
                                                                     simulator[:, k])))
            np.testing.assert_array_equal(felt, np.column_stack((vehicle_hat[:, k],
                                                                 simulator_hat[:, k])))
    # analytic: at rest since ever the otoliths pass kappa f (kappa = 0.4, eq. 2.52 / 5.10b),
    # the canals nothing (high-pass, eq. 2.48)
    f_z = np.array(_scalars(rows["/trial_01_K_r1/cues/f/z/perceived"]))[0]
    start = [recording.array(t, "f")[0, 2] for t in ("/vehicle/motion", "/sim/cues")]
    assert f_z == pytest.approx(0.4 * np.array(start), rel=1e-9)
    w_x = np.array(_scalars(rows["/trial_01_K_r1/cues/omega/x/perceived"]))[0]
    assert w_x == pytest.approx([0.0, 0.0], abs=1e-12)


def test_perception_restarts_after_a_gap():
    t = np.concatenate((np.arange(300), np.arange(450, 700))) * 10_000_000
    f = np.column_stack((np.sin(t * 1e-9), np.cos(t * 1e-9), 9.81 + 0 * t))
    got = perceived(MPC_OTOLITH, t, f)
    np.testing.assert_array_equal(got[:300], perceive(MPC_OTOLITH, f[:300], 0.01, start="steady"))
    np.testing.assert_array_equal(got[300:], perceive(MPC_OTOLITH, f[300:], 0.01, start="steady"))


def test_signals_on_different_grids_are_paired_without_dropping_samples():
    t, pair = pair_on_union(np.array([0, 10, 20]), np.array([1.0, 2.0, 3.0]),
                            np.array([10, 30]), np.array([5.0, 6.0]))
    np.testing.assert_array_equal(t, [0, 10, 20, 30])
    np.testing.assert_array_equal(pair, [[1, np.nan], [2, 5], [3, np.nan], [np.nan, 6]])


def test_continuous_rating_rows_are_knob_samples_flagged_ones_empty(trials, rows):
    knob = read_recording(trials[0])["/rating/continuous"]
    got = _scalars(rows["/trial_01_K_r1/rating/continuous"])
    for value, flag, row in zip(knob["value"], knob["flag"], got, strict=True):
        assert row == ([] if flag != "ok" else [value])
    raw = _scalars(rows["/trial_01_K_r1/knob/raw"])
    assert sum(1 for r in raw if not r) == 2  # the NaN and the missing device value
    assert _scalars(rows["/trial_01_K_r1/knob/calibration"]) == [
        [CALIBRATION.raw_min, CALIBRATION.raw_max]] * 2


def test_section_boundaries_levels_and_entered_ratings(trials, rows):
    recording = read_recording(trials[0])
    spans = section_spans(recording["/vehicle/motion"], recording["/trial/events"])
    assert [(s.section, s.name) for s in spans] == [(1, "acceleration"), (2, "curve"),
                                                    (3, "braking")]
    from_events = section_spans(recording["/vehicle/motion"].iloc[0:0], recording["/trial/events"])
    assert from_events == spans
    p = "/trial_01_K_r1/rating"
    bounds = sorted({t for s in spans for t in (s.enter_ns, s.exit_ns)})
    boundary = rows[f"{p}/section_boundaries"]
    np.testing.assert_array_equal(_ns(boundary)[::3], bounds)
    assert _scalars(boundary)[:3] == [[0.0], [10.0], []]
    level = rows[f"{p}/section_level"]  # effective SPR: section 1 corrected to 3.5, 2 is 6.5
    assert _scalars(level) == [[3.5], [3.5], [], [6.5], [6.5], []]
    np.testing.assert_array_equal(_ns(level)[:2], [spans[0].enter_ns, spans[0].exit_ns])
    assert _scalars(rows[f"{p}/section_entries"]) == [[4.0], [6.5], [3.5]]
    assert _scalars(rows[f"{p}/posthoc"]) == [[7.0], [12.5]]
    texts = _texts(rows["/trial_01_K_r1/log/ratings"])
    assert any("section 1 rating (SPR) 3.5" in t and "corrects record 0" in t for t in texts)
    assert any("post-hoc rating (PR) 7 " in t and "corrected by a later entry" in t
               for t in texts)
    # each SPR line says what it corrects and whether a later record corrects it
    spr = sorted(t for t in texts if "rating (SPR)" in t)
    assert [(t.split(" entered")[0], t[t.index("(record"):]) for t in spr] == [
        ("section 1 rating (SPR) 3.5", "(record 2, corrects record 0)"),
        ("section 1 rating (SPR) 4", "(record 0, corrected later)"),
        ("section 2 rating (SPR) 6.5", "(record 1)")]
    (final_pr,) = [t for t in texts if "post-hoc rating (PR) 12.5 " in t]
    assert "corrected" not in final_pr


def test_actuators_against_their_limits(trials, rows):
    recording = read_recording(trials[0])
    p = "/trial_01_K_r1/actuators"
    np.testing.assert_array_equal(np.array(_scalars(rows[f"{p}/hexapod/length"])),
                                  recording.array("/sim/actuators", "hexapod.length"))
    assert _scalars(rows[f"{p}/tripod/stroke"]) == [[DIM.tripod.length_min,
                                                     DIM.tripod.length_max]] * 2
    velocity = np.array(_scalars(rows[f"{p}/usage/velocity"]))
    np.testing.assert_allclose(
        velocity[:, 3:], np.abs(recording.array("/sim/actuators", "hexapod.vel"))
        / DIM.hexapod.velocity_max, rtol=1e-15)
    assert 0.05 < velocity.max() < 1.0


def test_poses_and_legs_reproduce_the_kinematics(trials, rows):
    recording = read_recording(trials[0])
    pos = np.hstack([recording.array("/sim/command", f"{m}.pos") for m in ("tripod", "hexapod")])
    ends = leg_end_points(DIM, pos)
    np.testing.assert_allclose(np.linalg.norm(ends[:, :, 1] - ends[:, :, 0], axis=-1),
                               actuator_lengths(DIM, pos), rtol=0, atol=1e-12)
    p = "/trial_01_K_r1/scene"

    def pose(entity):
        table = rows[f"{p}/{entity}"]
        translation = np.array([r[0] for r in table.column("Transform3D:translation").to_pylist()])
        quat = np.array([r[0] for r in table.column("Transform3D:quaternion").to_pylist()])
        return translation, Rotation.from_quat(quat)

    (r_it, rot_t), (r_th, rot_h) = pose("tripod"), pose("tripod/hexapod")
    crp = r_it + rot_t.apply(r_th + rot_h.apply(DIM.crp))  # scene graph: H -> T -> I
    np.testing.assert_allclose(crp, crp_position(DIM, pos[::4]), atol=2e-6)  # float32 storage
    legs = rows[f"{p}/legs"].column("LineStrips3D:strips").to_pylist()
    assert len(legs[0]) == 9
    np.testing.assert_allclose(np.array(legs[10]), ends[40], atol=2e-6)


def test_events_with_levels_and_the_trial_document_is_blinded(trials, rows):
    log = rows["/trial_02_B_r2/log/events"]
    entries = dict(zip(_texts(log), _texts(log, "TextLog:level"), strict=True))
    assert entries["abort: reason=sickness, note=pale"] == "ERROR"
    assert entries["deadline_miss: step=42, late_ms=3.5, action=hold"] == "WARN"
    assert entries["supervision_stop: subsystem=tripod, limit=tripod_x position"] == "WARN"
    document = _static(trials[2])["/trial_02_B_r2/info"].column(
        "TextDocument:text").to_pylist()[0][0]
    assert "# P01, trial 2, code B, repetition 2" in document
    assert "mpc" not in document  # condition and the MCA extra are not shown in a study
    assert "| manoeuvre | synthetic |" in document
    assert "post-hoc rating (PR): 12.5" in document
    assert "| 1 | 3.5 |" in document  # effective section rating after the correction


def test_the_trial_document_names_the_condition_and_mca_only_unblinded():
    metadata = study_metadata(DIM, extra={"mca": "mpc", "manoeuvre": "synthetic",
                                          MCA_CONFIG: '{"preset": "d3-tuned"}'})
    sections = pd.DataFrame({"value": []}, index=pd.Index([], name="section"))
    blinded = trial_document(metadata, Path("t.mcap"), 1.0, [], None, sections)
    assert "| condition | (blinded) |" in blinded and "mpc" not in blinded
    assert "d3-tuned" not in blinded and "replay --unblinded shows it" in blinded
    unblinded = trial_document(metadata, Path("t.mcap"), 1.0, [], None, sections,
                               unblinded=True)
    assert "| condition | mpc |" in unblinded and "| mca | mpc |" in unblinded
    assert '"preset": "d3-tuned"' in unblinded


def _blueprint(path: Path) -> tuple[list[tuple[str, str, str]], list[str]]:
    """Views (class, name, origin) and the names of the root container's children."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    views, containers, root = [], {}, None
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch().to_pylist()[-1]
        if chunk.entity_path == "/viewport":
            root = str(uuid.UUID(bytes=bytes(batch["ViewportBlueprint:root_container"][0])))
        elif "ViewBlueprint:space_origin" in batch:
            views.append((batch["ViewBlueprint:class_identifier"][0],
                          batch["ViewBlueprint:display_name"][0],
                          batch["ViewBlueprint:space_origin"][0]))
        elif chunk.entity_path.startswith("/container/"):
            containers[chunk.entity_path.removeprefix("/container/")] = batch
    contents = containers[root]["ContainerBlueprint:contents"]
    children = [c.removeprefix("container/") for c in contents]
    names = [containers[c]["ContainerBlueprint:display_name"][0] for c in children]
    return views, names


def test_blueprint_is_stored_and_puts_the_trials_side_by_side(trials):
    views, columns = _blueprint(trials[2])
    assert columns == ["trial_01_K_r1: P01, trial 1, code K, repetition 1",
                       "trial_02_B_r2: P01, trial 2, code B, repetition 2"]
    for label in ("trial_01_K_r1", "trial_02_B_r2"):
        origins = {origin for _, _, origin in views if origin.startswith(f"/{label}/")}
        assert {f"/{label}/scene", f"/{label}/rating", f"/{label}/log", f"/{label}/info",
                f"/{label}/cues/f/x", f"/{label}/cues/omega/z",
                f"/{label}/actuators/usage/velocity"} <= origins
    assert ("3D", "simulator (tripod, hexapod, legs, CRP)",
            "/trial_01_K_r1/scene") in views


def test_the_catalog_server_reads_the_saved_replay(trials):
    import rerun as rr

    with rr.server.Server(host="127.0.0.1", datasets={"d": [str(trials[2])]}) as server:
        dataset = server.client().get_dataset("d")
        schema = str(dataset.schema())
        frame = dataset.reader(index="sim_time").to_pandas()
    assert "/trial_02_B_r2/cues/f/x/perceived:Scalars:scalars" in schema
    column = frame["/trial_01_K_r1/rating/continuous:Scalars:scalars"]
    assert column.notna().sum() == N  # one row per knob sample (flagged ones empty, not absent)


def test_a_damaged_recording_replays_what_was_recovered(tmp_path):
    source = write_trial(tmp_path / "whole.mcap", SECONDS)
    data = source.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    recovered = read_recording(cut, warn=False)
    result = replay([cut], save=tmp_path / "cut.rrd")
    assert "damaged recording, replaying what was recovered" in result.trials[0].notes[0]
    got = _rows(tmp_path / "cut.rrd")
    assert got["/trial_01_K_r1/cues/f/x/physical"].num_rows == len(recovered["/sim/cues"])
    assert 0 < len(recovered["/sim/cues"]) < N
    replay_log = got["/trial_01_K_r1/log/replay"]
    assert _texts(replay_log, "TextLog:level")[0] == "WARN"


def test_trial_labels_are_unique_blinded_and_path_safe():
    study = study_metadata(DIM)
    other = study_metadata(DIM, participant="P02")
    plain = TrialMetadata(condition="filt", wall_clock_start="2025-03-01T09:00:00+00:00")
    assert trial_labels([(study, Path("a.mcap")), (study, Path("b.mcap"))]) == [
        "trial_01_K_r1", "trial_01_K_r1_2"]
    assert trial_labels([(study, Path("a.mcap")), (other, Path("b.mcap"))]) == [
        "P01_trial_01_K_r1", "P02_trial_01_K_r1"]
    assert trial_labels([(plain, Path("run one (filt).mcap")), (None, Path("x.mcap"))]) == [
        "run_one_filt", "x"]


def test_sim_time_rounding_matches_the_mcap_log_time():
    t = np.array([0.0, 0.01, 0.07, 1 / 3, 123.456789, 299.99, 1e-10, 2.5e-9])
    np.testing.assert_array_equal(sim_time_ns(t), [t_to_ns(x) for x in t])


def test_cli_saves_headless_and_reports_bad_input_in_one_line(tmp_path, capsys):
    source = write_trial(tmp_path / "trial.mcap", 2.0)
    out = tmp_path / "trial.rrd"
    assert main(["replay", str(source), "--save", str(out), "--pose-rate", "20"]) == 0
    assert "saved the replay of /trial_01_K_r1 (trial.mcap)" in capsys.readouterr().out
    assert _rows(out)["/trial_01_K_r1/scene/legs"].num_rows == 40  # 2 s at 20 Hz
    assert main(["replay", str(source), "--save", str(out)]) == 2
    assert "exists; choose another --save file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.mcap"), "--save", str(tmp_path / "m.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.mcap: recording not found" in err
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    assert main(["replay", str(tmp_path / "junk.mcap"), "--save", str(tmp_path / "j.rrd")]) == 2
    assert "junk.mcap: not an MCAP recording" in capsys.readouterr().err
    assert not (tmp_path / "j.rrd").exists()


def test_a_foreign_mcap_file_is_a_clear_error_not_an_empty_replay(tmp_path, capsys):
    """Issue 22, item 10: an MCAP file of another program replayed to an empty .rrd, exit 0."""
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as stream:
        writer = Writer(stream)
        writer.start(library="another program")
        channel = writer.register_channel("/imu", "json",
                                          writer.register_schema("Imu", "jsonschema", b"{}"))
        for k in range(25):
            writer.add_message(channel, k * 10**7, b'{"ax": 0.1}', k * 10**7, k)
        writer.finish()
    out = tmp_path / "foreign.rrd"
    assert main(["replay", str(foreign), "--save", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(
        f"cuelab: error: {foreign}: not a cuelab trial recording: no 'trial' metadata record")
    assert "found /imu (25 messages)" in err
    assert not out.exists()


def test_bad_options_and_missing_display(tmp_path, monkeypatch):
    with pytest.raises(ReplayError, match="block_seconds: expected a number > 0, got 0"):
        ReplayOptions(block_seconds=0)
    with pytest.raises(ReplayError, match="no recording given"):
        replay([], save=tmp_path / "x.rrd")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ReplayError, match="no display to open the Rerun viewer on"):
        replay([tmp_path / "a.mcap"])
    with pytest.raises(RecordingError, match="recording not found"):
        replay([tmp_path / "a.mcap"], save=tmp_path / "a.rrd")


def test_blocks_do_not_change_what_is_saved(tmp_path):
    source = write_trial(tmp_path / "t.mcap", 3.0)
    small, large = tmp_path / "small.rrd", tmp_path / "large.rrd"
    replay([source], save=small, options=ReplayOptions(block_seconds=0.25))
    replay([source], save=large, options=ReplayOptions(block_seconds=100))
    a, b = _rows(small), _rows(large)
    assert a.keys() == b.keys()
    chunks = sum(1 for c in RrdReader(small).stream() if c.entity_path.endswith("f/x/physical"))
    assert chunks >= math.ceil(3.0 / 0.25)  # really sent block by block
    for entity in a:
        assert a[entity].drop(["rerun.controls.RowId"]).equals(
            b[entity].drop(["rerun.controls.RowId"])), entity


def test_an_unreachable_viewer_is_one_clear_error_not_a_hang(tmp_path):
    source = write_trial(tmp_path / "t.mcap", 1.0)
    with pytest.raises(ReplayError, match=r"no Rerun viewer at rerun\+http://127.0.0.1:9/proxy"):
        replay([source], spawn=False, url="rerun+http://127.0.0.1:9/proxy")
    with pytest.raises(ReplayError, match="expected rerun\\+http://HOST:PORT/proxy"):
        replay([source], spawn=False, url="http//nowhere")


def test_a_recording_with_metadata_only_still_replays_its_notes(tmp_path):
    from ratings.recording.recorder import Recorder

    path = tmp_path / "empty.mcap"
    with Recorder(path, study_metadata(DIM)):
        pass
    result = replay([path], save=tmp_path / "empty.rrd")
    assert result.trials[0].groups == frozenset()
    got = _rows(tmp_path / "empty.rrd")
    assert list(got) == ["/trial_01_K_r1/log/replay"]
    assert "no messages on /vehicle/motion" in _texts(got["/trial_01_K_r1/log/replay"])[0]
