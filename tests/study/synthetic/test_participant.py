"""Synthetic participants: planted parameters, the generated ratings, and their recovery."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from analysis.rating_model import RatedSeries, fit_rating_model
from analysis.stats import cronbach_alpha, mean_interitem_correlation
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from ratings.scale import KnobCalibration
from study.cli.participant import run_add
from study.exceptions import SyntheticModelError
from study.store.folder import Study
from study.synthetic.participant import (
    BLOCK,
    PlantedParameters,
    SyntheticTrial,
    block_means,
    correlation,
    draw_demographics,
    draw_planted,
    drive_modulation,
    knob_raw,
    latent_rating,
    load_population,
    modulation_variance,
    omi_channels,
    posthoc_rating,
    section_rating,
    stream,
)
from tests.study.session_helpers import TRAINING, create_study

KNOB = KnobCalibration(0.0, 1023.0)
STEADY = {"event_sd": 0.0, "drift_sd": 0.0, "trial_gain_sd": 0.0, "trial_offset_sd": 0.0}
"""No drive-to-drive variation: the rating is eq. 6.1 plus white noise."""


def _planted(participant: str = "P01", seed: int = 11, **changes) -> PlantedParameters:
    return dataclasses.replace(draw_planted(seed, participant, KNOB), **changes)


def _drive_omi(scale: float, seed: int) -> np.ndarray:
    """An OMI series: the training course's motion minus a scaled copy, plus smooth noise."""
    vehicle = load_manoeuvre("training")
    reference = np.hstack([vehicle.f - [0.0, 0.0, 9.81], vehicle.omega])
    rng = np.random.default_rng(seed)
    wobble = np.cumsum(rng.normal(0, 0.002, reference.shape), axis=0)
    return reference * (1.0 - scale) + wobble


def test_planted_parameters_are_a_pure_function_of_study_seed_and_id():
    a, again, other = _planted("P01"), _planted("P01"), _planted("P02")
    assert a == again and a != other
    assert a.window == other.window                       # one planted model per study
    assert np.allclose(np.array(a.weights) / a.gain, np.array(other.weights) / other.gain)
    assert _planted("P01", seed=12).population_weights != a.population_weights
    population = load_population()
    assert population.window[0] <= a.window <= population.window[1]
    assert min(a.weights) >= 0 and a.knob == {"raw_min": 0.0, "raw_max": 1023.0,
                                              "resolution": 1.0}
    stored = json.loads(json.dumps(a.to_json()))
    assert PlantedParameters.from_json(stored) == a
    assert stored["channels"] == ["f_x", "f_y", "f_z", "omega_x", "omega_y", "omega_z"]


def test_drop_outs_and_inconsistent_raters_occur_at_the_set_rates():
    population = dataclasses.replace(load_population(), dropout_probability=0.3,
                                     inconsistent_fraction=0.2)
    drawn = [draw_planted(3, f"S{i:04d}", KNOB, population) for i in range(2000)]
    dropouts = np.mean([p.dropout_at is not None for p in drawn])
    inconsistent = np.mean([not p.consistent for p in drawn])
    assert abs(dropouts - 0.3) < 3 * np.sqrt(0.3 * 0.7 / 2000)
    assert abs(inconsistent - 0.2) < 3 * np.sqrt(0.2 * 0.8 / 2000)
    assert all(0.1 <= p.dropout_at <= 0.9 for p in drawn if p.dropout_at is not None)
    assert all(p.signal_fraction == 1.0 for p in drawn if p.kind == "consistent")
    borderline = np.mean([p.kind == "borderline" for p in drawn])
    share = (1 - 0.2) * population.borderline_fraction
    assert abs(borderline - share) < 3 * np.sqrt(share * (1 - share) / 2000)
    low, high = population.borderline_signal_fraction
    assert all(low <= p.signal_fraction <= high for p in drawn if p.kind == "borderline")


def test_latent_rating_is_eq_6_1_with_gain_offset_and_noise():
    p = _planted()
    omi = _drive_omi(0.6, 1)
    noise = stream(1, "noise").standard_normal(omi.shape[0] // BLOCK + 1)
    rating = latent_rating(p, omi, noise)
    # independent reference: block means by a loop, the moving average by convolution
    m = -(-omi.shape[0] // BLOCK)
    blocks = np.array([omi[j * BLOCK:(j + 1) * BLOCK].mean(axis=0) for j in range(m)])
    x = np.abs(blocks) @ np.array(p.weights)
    moving = np.convolve(x, np.ones(p.window) / p.window)[:m]
    assert np.allclose(rating, moving + p.offset + p.noise_sd * noise[:m], atol=1e-12)


def test_the_knob_quantises_to_its_resolution_and_stops_at_its_ends():
    p = _planted()
    raw = knob_raw(p, np.array([-3.0, 0.0, 0.04, 5.0, 9.996, 10.0, 14.0]))
    assert raw.tolist() == [0.0, 0.0, 4.0, 512.0, 1023.0, 1023.0, 1023.0]
    coarse = dataclasses.replace(p, knob={"raw_min": 0.0, "raw_max": 1023.0, "resolution": 8.0})
    assert np.all(knob_raw(coarse, np.linspace(0, 10, 97)) % 8 == 0)


def test_the_analysis_recovers_the_planted_weights_and_window():
    p = _planted("P07", noise_sd=0.1, offset=0.4, **STEADY)
    series = []
    for k, scale in enumerate((0.6, 0.75, 0.9)):   # ratings stay below the end stop 10
        omi = _drive_omi(scale, k)
        trial = SyntheticTrial(p, 11, k + 1, 1, omi.shape[0])
        raw = trial.rate_in_advance(omi)
        cr = block_means(p.calibration.ratings(raw))          # what the recording gives
        series.append(RatedSeries(block_means(omi), cr, "P07", f"scale {scale}"))
    fit = fit_rating_model(series, n_max=10, offset="free")
    assert fit.model.window == p.window
    assert fit.model.offset == pytest.approx(p.offset, abs=0.1)
    share = np.abs(np.vstack([s.omi for s in series])).mean(axis=0) * np.array(p.weights)
    strong = share > 0.1 * share.sum()                     # channels that shape the rating
    assert strong.sum() >= 2
    assert np.allclose(np.array(fit.model.weights)[strong], np.array(p.weights)[strong],
                       rtol=0.1)
    assert fit.rms < 0.15


def test_consistent_raters_repeat_themselves_inconsistent_ones_do_not():
    omi = _drive_omi(0.5, 3)
    consistent = _planted("P01", consistent=True, kind="consistent", signal_fraction=1.0,
                          **STEADY)
    odd = _planted("P01", consistent=False, kind="inconsistent", signal_fraction=0.1, **STEADY)
    for planted, (low, high) in ((consistent, (0.8, 1.0)), (odd, (-1.0, 0.4))):
        first = SyntheticTrial(planted, 11, 3, 1, omi.shape[0])
        second = SyntheticTrial(planted, 11, 7, 1, omi.shape[0])
        first.rate_in_advance(omi)
        second.rate_in_advance(omi)
        assert low <= correlation(first.rating(), second.rating()) <= high


def test_posthoc_follows_the_peak_and_may_exceed_ten_section_ratings_stay_on_the_scale():
    p = _planted(posthoc={"slope": 1.0, "intercept": 0.5, "sd": 0.0},
                 section={"mean_share": 0.5, "bias": 0.0, "sd": 0.0})
    rng = np.random.default_rng(0)
    assert posthoc_rating(p, [1.0, 12.0, 3.0], rng) == 10.5     # the peak as the knob showed it
    assert posthoc_rating(p, [1.0, 7.0, 3.0], rng) == 7.5
    assert posthoc_rating(p, [-4.0, -3.0], rng) == 0.5          # the knob showed 0
    assert section_rating(p, [2.0, 4.0], rng) == 3.5          # (3 + 4) / 2
    assert section_rating(p, [9.0, 20.0], rng) == 10.0
    noisy = _planted()
    values = [posthoc_rating(noisy, [4.0], np.random.default_rng(i)) for i in range(50)]
    assert all(v >= 0 and (2 * v).is_integer() for v in values)


def test_closed_loop_ratings_come_from_what_was_seen_so_far():
    p = _planted(section={"mean_share": 1.0, "bias": 0.0, "sd": 0.0}, **STEADY)
    omi = _drive_omi(0.5, 4)[:2000]
    sections = np.repeat([1, 2], 1000)
    trial = SyntheticTrial(p, 11, 1, 1, omi.shape[0])
    for k in range(1000):
        trial.observe(omi[k], int(sections[k]))
    first = trial.section(1)
    expected = latent_rating(p, omi[:1000], stream(11, "P01", 1, 1, "noise").standard_normal(100))
    assert first == pytest.approx(round(expected.mean() * 2) / 2)
    for k in range(1000, 2000):
        trial.observe(omi[k], int(sections[k]))
    assert trial.rating()[:50].tolist() == pytest.approx(expected[:50].tolist())
    with pytest.raises(SyntheticModelError, match="more samples than the 2000"):
        trial.observe(omi[0], 2)


def test_demographics_are_plausible_and_deterministic():
    drawn = [draw_demographics(5, f"P{i}") for i in range(300)]
    assert drawn[0] == draw_demographics(5, "P0")
    assert all(23 <= d["age"] <= 59 and d["licence"] and d["mileage_km"] >= 0 for d in drawn)
    assert {d["experience"] for d in drawn} == {"0", "1-3", "4-6", ">6"}
    assert 0.1 < np.mean([d["gender"] == "female" for d in drawn]) < 0.35


def test_a_broken_population_file_names_the_key(tmp_path):
    text = (load_population.__globals__["protocols"].data_path(
        "synthetic", "participant-model.toml").read_text())
    bad = tmp_path / "model.toml"
    bad.write_text(text.replace("noise_sd = [0.15, 0.40]", "noise_sd = [0.4, 0.15]"))
    with pytest.raises(SyntheticModelError, match=r"\[individual\]: noise_sd: expected \[lo, hi\]"):
        load_population(bad)
    bad.write_text(text.replace("weights = [1.0, 1.3, 0.65, 6.5, 6.5, 5.2]", "weights = [1]"))
    with pytest.raises(SyntheticModelError, match="weights: expected 6 numbers >= 0"):
        load_population(bad)
    with pytest.raises(SyntheticModelError, match="version: expected 2"):
        PlantedParameters.from_json({"version": 0})


def test_participant_add_synthetic_stores_planted_parameters_and_the_flag(tmp_path, capsys):
    study = create_study(tmp_path, TRAINING)
    folder = study.directory
    study.close()
    args = dict(dir=folder, id="S01", age=None, gender=None, experience=None, mileage=None,
                licence=None, synthetic=True)
    run_add(type("Args", (), args)())
    assert "planted: weights" in capsys.readouterr().out
    with Study.open(folder) as study:
        person = study.participant("S01")
        assert person.synthetic and person.age is not None
        assert PlantedParameters.from_json(person.planted) == draw_planted(study.seed, "S01",
                                                                           study.protocol.knob)
    run_add(type("Args", (), {**args, "id": "R01", "synthetic": False, "age": 30})())
    with Study.open(folder) as study:
        person = study.participant("R01")
        assert not person.synthetic and person.planted is None


def test_the_drive_modulation_has_mean_one_and_the_planted_variance():
    rng = np.random.default_rng(2)
    p = _planted(event_sd=0.6, drift_sd=0.4, trial_gain_sd=0.2, event_time_s=4.0,
                 drift_time_s=60.0)
    drives = np.array([drive_modulation(p, rng.standard_normal(1500),
                                        rng.standard_normal(1500), rng.standard_normal())
                       for _ in range(400)])
    assert drives.mean() == pytest.approx(1.0, abs=0.03)       # truncated at 0, renormalised
    assert drives.min() >= 0.0
    small = dataclasses.replace(p, event_sd=0.3, drift_sd=0.2, trial_gain_sd=0.0)
    level = np.concatenate([drive_modulation(small, rng.standard_normal(1500),
                                             rng.standard_normal(1500), 0.0)
                            for _ in range(400)])
    assert level.std() == pytest.approx(np.hypot(0.3, 0.2), rel=0.05)
    # the event process decorrelates over its correlation time (AR(1) at 5 Hz)
    event = drive_modulation(dataclasses.replace(small, drift_sd=0.0), rng.standard_normal(
        200000), np.zeros(200000), 0.0)
    lag = int(4.0 / 0.2)
    assert np.corrcoef(event[:-lag], event[lag:])[0, 1] == pytest.approx(np.exp(-1), abs=0.02)
    # σ² for a planted correlation ρ at the reference cv: 1/(1 + (1 + 1/cv²) σ²) = ρ
    sigma2 = modulation_variance(0.5, 1.2)
    assert 1 / (1 + (1 + 1 / 1.44) * sigma2) == pytest.approx(0.5)


def _reliability(p, omi_by_condition, repetitions=3):
    alphas, rs = [], []
    for c, omi in enumerate(omi_by_condition):
        items = np.array([block_means(p.calibration.ratings(
            SyntheticTrial(p, 11, 10 * rep + c, 1, omi.shape[0]).rate_in_advance(omi)))
            for rep in range(repetitions)]).T
        alphas.append(cronbach_alpha(items))
        rs.append(mean_interitem_correlation(items))
    return np.mean(alphas), np.mean(rs)


def _stand_in_omi() -> np.ndarray:
    """OMI of the demo's MCA_BM stand-in (MCA_FILT, Table 8.3) on the course of Table 6.1."""
    from mca_runtime.mca import make_mca, run_streaming
    from mca_runtime.simulator.definition import load_simulator
    from mca_runtime.simulator.kinematics import cues

    sim, vehicle = load_simulator("dim"), load_manoeuvre("thesis-urban")
    scalings = {"k_x": "0.2", **{k: "0.3" for k in ("k_y", "k_z", "k_phi", "k_theta", "k_psi")}}
    cue = cues(sim, run_streaming(make_mca("filt", sim, scalings), vehicle).motion)
    return omi_channels(vehicle.f, vehicle.omega, cue.f, cue.omega)


@pytest.mark.slow
def test_the_raters_reliability_is_calibrated_to_the_thesis():
    """ch. 6.6.1: α mean 0.77, σ 0.06 of the consistent raters; a few borderline, a few out.

    On the course and MCA the calibration used (the demo's); three "conditions" of one OMI.
    """
    omi = [_stand_in_omi()] * 3
    drawn = [draw_planted(5, f"C{i:03d}", KNOB) for i in range(90)]
    values = {p.participant: _reliability(p, omi) for p in drawn}
    by_kind = {k: np.array([values[p.participant] for p in drawn if p.kind == k])
               for k in ("consistent", "borderline", "inconsistent")}
    alpha = by_kind["consistent"][:, 0]
    assert 0.73 <= alpha.mean() <= 0.81 and 0.03 <= alpha.std() <= 0.09
    assert np.all(by_kind["inconsistent"][:, 1] < 0.15)
    border = by_kind["borderline"][:, 1]
    assert border.size and 0.08 <= border.mean() <= 0.3
    assert by_kind["consistent"][:, 1].min() > 0.3
