import numpy as np

from mca_runtime.cue_scores import CueScores, RunScores
from mca_runtime.cue_targets import load_evaluation, order_failures, target_failures
from mca_runtime.manoeuvres.catalogue import list_manoeuvres


def _scores(**change) -> RunScores:
    ones, zeros = np.ones(6), np.zeros(6)
    values = {"physical": 0.5 * ones, "physical_rest": ones, "perceived": 0.5 * ones,
              "perceived_rest": ones, "false_share": zeros, "missing_share": zeros,
              "missing_share_rest": zeros}
    values.update(change)
    return RunScores(CueScores(**values), np.zeros(3), 0.0, True, {})


def test_sets_are_disjoint_shipped_drives():
    evaluation = load_evaluation()
    tuning, judged = set(evaluation.drives("tuning")), set(evaluation.drives("evaluation"))
    assert tuning and judged and not tuning & judged
    shipped = set(list_manoeuvres())
    assert {d.split("@")[0] for d in tuning | judged} <= shipped
    # no tuning drive is a variant of an evaluation course
    assert not {d.split("@")[0] for d in tuning} & {"thesis-urban", "thesis-urban-7"}


def test_a_run_that_beats_rest_without_false_cues_meets_every_target():
    assert target_failures(_scores()) == []


def test_each_target_is_reported():
    physical = np.array([0.5, 0.5, 0.5, 2.0, 2.0, 1.5])  # ω_x, ω_y exempt; ω_z not
    false = np.array([0.0, 0.03, 0.0, 0.02, 0.0, 0.5])   # f_y, ω_x over; ω_z no target
    failures = target_failures(_scores(physical=physical, false_share=false))
    assert failures == ["physical OMI omega_z 1.5000 not below rest 1.0000",
                        "false cues f_y 3.00 % > 2.00 %",
                        "false cues omega_x 2.00 % > 1.00 %"]
    outside = RunScores(_scores().cues, np.zeros(3), 0.0, False, {})
    assert target_failures(outside) == ["a limit is exceeded"]


def test_order_of_the_kinds():
    good = {"off": {"f_x": 1, "f_y": 1, "omega_z": 1}, "mpc": {"f_x": 2, "f_y": 2, "omega_z": 2},
            "filt": {"f_x": 3, "f_y": 3, "omega_z": 3}}
    assert order_failures(good) == []
    bad = {**good, "mpc": {"f_x": 2, "f_y": 4, "omega_z": 2}}
    assert order_failures(bad) == ["f_y: mpc 4.0000 not below filt 3.0000"]
    assert order_failures({"mpc": good["mpc"], "filt": good["filt"]}) == []
