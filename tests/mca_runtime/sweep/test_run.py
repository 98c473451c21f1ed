import json

import numpy as np
import pandas as pd
import pytest

from mca_runtime.cue_scores import score_run
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.sweep.pareto import pareto_front
from mca_runtime.sweep.run import run_sweep
from mca_runtime.sweep.spec import load_spec

DRIVE = "double-lane-change"


def test_pareto_front_of_a_hand_made_set():
    points = pd.DataFrame({"omi_score": [1.0, 0.5, 0.6, 0.5],
                           "false_share_max": [0.0, 0.1, 0.2, 0.1],
                           "workspace_use": [0.5, 0.5, 0.4, 0.6]})
    # 0 best in false cues; 1 best in OMI; 2 best in workspace; 3 dominated by 1
    assert pareto_front(points).tolist() == [True, True, True, False]


@pytest.mark.slow
def test_two_workers_run_the_sweep_and_a_stopped_sweep_resumes(tmp_path):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(f'mca = "filt"\ndrives = ["{DRIVE}"]\n[grid]\nk_x = [0.1, 0.3]\n',
                         encoding="utf-8")
    spec = load_spec(spec_path)
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=2, timeout_s=300)
    assert (first.computed, first.cached, first.failed) == (2, 0, 0)
    for name in ("runs.csv", "runs.parquet", "points.csv", "points.parquet", "pareto.png"):
        assert (out / name).is_file()
    # the table holds the scores of an independent run of the same MCA
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(DRIVE)
    motion = run_streaming(make_mca("filt", definition, {"k_x": "0.3"}), vehicle).motion
    scores = score_run(definition, vehicle, motion).cues
    row = first.runs[first.runs["param.k_x"] == "0.3"].iloc[0]
    assert row["drive"] == DRIVE
    np.testing.assert_allclose([row[f"perceived.{c}"] for c in ("f_x", "f_y", "omega_z")],
                               scores.perceived[[0, 1, 5]], rtol=1e-12)
    assert pd.read_parquet(out / "runs.parquet")["perceived.f_x"].tolist() == \
        first.runs["perceived.f_x"].tolist()
    # a stopped sweep: one result lost; the rerun computes it alone and gives the same table
    caches = sorted((out / "cache").glob("*.json"))
    assert len(caches) == 2
    lost = json.loads(caches[0].read_text())
    caches[0].unlink()
    again = run_sweep(spec, out, workers=2, timeout_s=300)
    assert (again.computed, again.cached, again.failed) == (1, 1, 0)
    recomputed = json.loads(caches[0].read_text())
    for key, value in lost.items():
        if key not in ("elapsed_s", "step_ms_p99"):
            assert recomputed[key] == value, key
    pd.testing.assert_frame_equal(again.points.drop(columns=[]), first.points)
