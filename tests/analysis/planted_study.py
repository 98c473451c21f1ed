"""A study folder with synthetic participants whose ratings follow a KNOWN (planted) model.

Built with the real parts: ``study.store.folder.Study`` (study.db, plans, trial state machine,
ratings with corrections) and ``ratings.recording.recorder.Recorder`` (MCAP recordings read back by
the real reader). The truth the analysis must recover:

* OMI: the simulator cues are the vehicle motion scaled per condition and channel
  (:data:`CUE_GAINS`), so OMI = (1 - k) (y_V - g) and MCA_OFF has the smallest OMI in every
  channel, then MCA_MPC, then MCA_BM (open loop); HYB-closed < FILT-closed (closed loop);
* ratings: R[j] = MA_N(Σ w_i |O_i[j]|) + C + e[j] at 5 Hz with the participant's weights
  ``w = gain · BASE_WEIGHTS``, N = :data:`WINDOW`, offset C and white noise e — the structure
  of RM_M (eq. 6.1-6.2), held on a 10-bit knob for the 20 samples of each block; so the
  planted PMI ranks MCA_OFF best;
* one inconsistent rater (:data:`INCONSISTENT`) whose rating is 95 % an own impression that
  wanders afresh in every drive (repetitions do not correlate);
* one participant who drops out (:data:`DROPOUT`, sickness in the 3rd drive);
* one missing trial (:data:`MISSING`: aborted for a technical reason and not repeated);
* one corrected PR (:data:`CORRECTED`) whose first entry must not count;
* PR = slope · peak(R) + intercept + e, SPR = share · mean + (1 - share) · peak + bias + e of
  R in the section, in half points.

The planted parameters are stored as each participant's ``planted_json`` with the keys the
session runner's synthetic participants use (``weights``, ``window``, ``offset``,
``consistent``, ``signal_fraction``, …).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import signal

from ratings.inputs.knob.sampler import KnobSample
from ratings.inputs.leader_ratings import PosthocRating, SectionRating
from ratings.recording.messages import (
    actuators_message,
    command_message,
    cues_message,
    diagnostics_message,
    event_message,
)
from ratings.recording.metadata import TrialMetadata
from ratings.recording.recorder import Recorder
from ratings.scale import KnobCalibration
from tests.study.protocol_text import study_head

G = 9.81
WINDOW = 5
"""Planted moving-average length N [5 Hz samples]."""
BASE_WEIGHTS = (1.5, 2.0, 1.0, 10.0, 10.0, 8.0)
"""Planted weights [points per m/s², per rad/s] before the individual gain."""
CUE_GAINS = {
    "MCA_BM": (0.30, 0.35, 0.50, 0.50, 0.30, 0.40),
    "MCA_MPC": (0.50, 0.55, 0.60, 0.60, 0.50, 0.55),
    "MCA_OFF": (0.80, 0.80, 0.85, 0.75, 0.80, 0.85),
    "FILT-closed": (0.35, 0.40, 0.50, 0.50, 0.40, 0.45),
    "HYB-closed": (0.70, 0.75, 0.80, 0.70, 0.75, 0.80),
}
"""Simulator cue = g + k (y_V - g) per condition and channel."""
CALIBRATION = KnobCalibration(0.0, 1023.0)
SECTIONS = 10
LEAD_S = 2.0
SECONDS = 24.0
"""Length of a fixture drive [s]: 2 s lead-in and -out, ten sections of 2 s."""
INCONSISTENT = "P04"
DROPOUT = "P06"
MISSING = ("P03", 5)
CORRECTED = ("P02", 2)
PARTICIPANTS = ("P01", "P02", "P03", "P04", "P05", "P06", "P07")

PROTOCOL = study_head("planted", "synthetic study with planted ratings (analysis tests)", 5) + """\
[[conditions]]
name = "MCA_BM"
code = "K"
mca = "filt"

[[conditions]]
name = "MCA_MPC"
code = "R"
mca = "mpc"

[[conditions]]
name = "MCA_OFF"
code = "T"
mca = "off"

[[conditions]]
name = "FILT-closed"
code = "P"
mca = "filt"

[[conditions]]
name = "HYB-closed"
code = "W"
mca = "hyb"
params = { reference_course = "thesis-urban-7", reference_drivers = [0, 1, 2, 3, 4] }

[[phases]]
kind = "training"
name = "training"
manoeuvre = "training"
condition = "MCA_MPC"
ratings = ["CR"]
repetitions = 1
max_extra = 0

[[phases]]
kind = "block"
name = "main"
conditions = ["MCA_BM", "MCA_MPC", "MCA_OFF"]
repetitions = 3
loop = "open"
manoeuvre = "thesis-urban"
ratings = ["CR", "PR"]
randomization = "full"

[[phases]]
kind = "block"
name = "drive"
conditions = ["FILT-closed", "HYB-closed"]
repetitions = 2
loop = "closed"
manoeuvre = "thesis-urban"
ratings = ["SPR", "PR"]
sections = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
randomization = "pairwise"

[policy]
technical = "repeat"

[exclusion]
measure = "interitem_r"
interitem_r_critical = 0.15
interitem_r_inspect = [0.15, 0.20]

[section_groups]
long_acc = [1, 5, 10]
lat_yaw = [3, 6, 7, 8]
"""


OPEN_LOOP_PROTOCOL = (
    PROTOCOL[: PROTOCOL.index('[[conditions]]\nname = "FILT-closed"')]
    + PROTOCOL[PROTOCOL.index("[[phases]]"): PROTOCOL.index('[[phases]]\nkind = "block"\nname = '
                                                         '"drive"')]
    + PROTOCOL[PROTOCOL.index("[policy]"):])
"""The thesis ch. 7 design only: 3 MCAs x 3 repetitions, open loop, CR + PR."""


def _rng(*key: object) -> np.random.Generator:
    digest = hashlib.sha256("/".join(map(str, key)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def planted_parameters(participant: str) -> dict:
    """The planted rating model of one participant (stored as planted_json)."""
    rng = _rng("planted", participant)
    gain = float(np.exp(rng.normal(0.0, 0.2)))
    consistent = participant != INCONSISTENT
    return {
        "participant": participant, "version": 1, "channels": ["f_x", "f_y", "f_z", "omega_x",
                                                               "omega_y", "omega_z"],
        "weights": [gain * w for w in BASE_WEIGHTS], "population_weights": list(BASE_WEIGHTS),
        "gain": gain, "window": WINDOW, "offset": float(rng.uniform(0.2, 0.6)),
        "noise_sd": float(rng.uniform(0.15, 0.3)), "consistent": consistent,
        "signal_fraction": 1.0 if consistent else 0.05, "wander_mean": 2.5, "wander_sd": 1.5,
        "wander_time_s": 4.0,
        "posthoc": {"slope": float(rng.uniform(0.7, 1.0)),
                    "intercept": float(rng.uniform(0.0, 1.5)), "sd": 0.4},
        "section": {"mean_share": float(rng.uniform(0.3, 0.7)),
                    "bias": float(rng.uniform(0.0, 1.0)), "sd": 0.4},
        "answer_step": 0.5, "rating_sample_time_s": 0.2,
    }


def section_ids(seconds: float) -> np.ndarray:
    """Section id per 100 Hz tick: 0 in the lead-in/out, then ten equal sections."""
    t = np.arange(round(seconds * 100)) * 0.01
    length = (seconds - 2 * LEAD_S) / SECTIONS
    ids = 1 + np.floor((t - LEAD_S) / length).astype(int)
    ids[(t < LEAD_S) | (ids > SECTIONS)] = 0
    return ids


def vehicle_motion(seconds: float, drive: object = "open") -> np.ndarray:
    """Vehicle f, ω (N, 6) at the driver's head; long. manoeuvres in sections 1, 5, 10, lateral
    and yaw in 3, 6, 7, 8 (Table 7.6). ``drive`` varies amplitudes slightly (closed loop)."""
    n = round(seconds * 100)
    t = np.arange(n) * 0.01
    ids = section_ids(seconds)
    long = np.isin(ids, (1, 5, 10)) * 0.8 + 0.25
    lat = np.isin(ids, (3, 6, 7, 8)) * 0.8 + 0.25
    smooth = np.ones(100) / 100
    long, lat = (signal.filtfilt(smooth, [1.0], x) for x in (long, lat))
    rng = _rng("vehicle", drive)
    scale = 1.0 if drive == "open" else rng.uniform(0.9, 1.1, 6)
    phase = _rng("vehicle-phase").uniform(0, 2 * np.pi, 8)
    y = np.column_stack([
        2.8 * long * np.sin(2 * np.pi * 0.15 * t + phase[0]) + 0.4 * np.sin(2 * np.pi * 0.45 * t),
        3.8 * lat * np.sin(2 * np.pi * 0.11 * t + phase[1]) + 0.3 * np.sin(2 * np.pi * 0.6 * t),
        0.5 * np.sin(2 * np.pi * 0.31 * t + phase[2]) + 0.2 * np.sin(2 * np.pi * 0.9 * t),
        0.05 * np.sin(2 * np.pi * 0.23 * t + phase[3]) + 0.02 * np.sin(2 * np.pi * 0.7 * t),
        0.05 * np.sin(2 * np.pi * 0.19 * t + phase[4]) + 0.02 * np.sin(2 * np.pi * 0.8 * t),
        0.30 * lat * np.sin(2 * np.pi * 0.21 * t + phase[5]) + 0.03 * np.sin(2 * np.pi * 0.5 * t),
    ]) * scale
    y[:, 2] += G
    return y


def simulator_cues(vehicle: np.ndarray, condition: str) -> np.ndarray:
    """Cues at the CRP: g + k (y_V - g) with the condition's gains."""
    gravity = np.array([0, 0, G, 0, 0, 0.0])
    return gravity + np.asarray(CUE_GAINS[condition]) * (vehicle - gravity)


def block_means(x: np.ndarray) -> np.ndarray:
    m = -(-x.shape[0] // 20)
    padded = np.full((m * 20, *x.shape[1:]), np.nan)
    padded[: x.shape[0]] = x
    return np.nanmean(padded.reshape(m, 20, *x.shape[1:]), axis=1)


def latent_rating(planted: dict, omi: np.ndarray, key: Sequence[object]) -> np.ndarray:
    """The participant's 5 Hz rating R of one drive [points] (module docstring)."""
    o = np.abs(block_means(omi))
    model = signal.lfilter(np.ones(planted["window"]) / planted["window"], [1.0],
                           o @ np.asarray(planted["weights"]))
    rng = _rng("noise", *key)
    rating = model
    if not planted["consistent"]:
        a = np.exp(-0.2 / planted["wander_time_s"])
        innovations = _rng("wander", *key).standard_normal(model.size)
        driven = np.sqrt(1 - a * a) * innovations
        driven[0] = innovations[0]
        own = planted["wander_mean"] + planted["wander_sd"] * signal.lfilter([1.0], [1, -a],
                                                                            driven)
        rating = planted["signal_fraction"] * model + (1 - planted["signal_fraction"]) * own
    return rating + planted["offset"] + planted["noise_sd"] * rng.standard_normal(model.size)


def _step(value: float) -> float:
    return round(value * 2) / 2


@dataclass(frozen=True)
class TrialSpec:
    path: str
    participant: str
    index: int
    condition: str
    repetition: int
    loop: str
    sections: tuple[int, ...]
    seconds: float
    planted: dict
    study_sha256: str
    full_topics: bool


def write_trial(spec: TrialSpec) -> tuple[str, float | None, dict[int, float]]:
    """Write the recording of one drive; return (path, PR, SPR per section)."""
    drive = "open" if spec.loop == "open" else (spec.participant, spec.index)
    y_v = vehicle_motion(spec.seconds, drive)
    y_s = simulator_cues(y_v, spec.condition)
    ids = section_ids(spec.seconds)
    key = (spec.participant, spec.index)
    rating = latent_rating(spec.planted, y_v - y_s, key)
    raw = np.clip(np.round(np.array([CALIBRATION.raw(r) for r in rating])), 0, 1023)
    rng = _rng("answers", *key)
    p = spec.planted
    posthoc = max(0.0, _step(p["posthoc"]["slope"] * rating.max() + p["posthoc"]["intercept"]
                             + rng.normal(0, p["posthoc"]["sd"])))
    block_ids = ids[::20][: rating.size]
    spr = {}
    for s in spec.sections:
        inside = rating[block_ids == s]
        share = p["section"]["mean_share"]
        value = (share * inside.mean() + (1 - share) * inside.max() + p["section"]["bias"]
                 + rng.normal(0, p["section"]["sd"]))
        spr[s] = min(10.0, max(0.0, _step(value)))
    metadata = TrialMetadata(study="planted", participant=spec.participant, session=1,
                             trial_index=spec.index, condition=spec.condition,
                             repetition=spec.repetition, protocol_sha256=spec.study_sha256,
                             synthetic=True)
    n = y_v.shape[0]
    smooth = np.sin(np.arange(n)[:, None] * 0.01 * np.linspace(0.1, 0.9, 9)) * 0.1
    with Recorder(spec.path, metadata, knob_calibration=CALIBRATION) as rec:
        rec.write("/trial/events", event_message(0.0, "trial_start"))
        for k in range(n):
            t = k * 0.01
            if k and ids[k] != ids[k - 1]:
                if ids[k - 1]:
                    rec.write("/trial/events", event_message(t, "section_exit",
                                                             {"section": int(ids[k - 1])}))
                    if ids[k - 1] in spr:
                        rec.write("/rating/section", SectionRating(
                            t, int(ids[k - 1]), spr[ids[k - 1]], "leader:test").message())
                if ids[k]:
                    rec.write("/trial/events", event_message(t, "section_enter",
                                                             {"section": int(ids[k])}))
            rec.write("/vehicle/motion", {"t": t, "f": y_v[k, :3].tolist(),
                                          "omega": y_v[k, 3:].tolist(),
                                          "p": [13.9 * t, 0.0, 0.0], "heading": 0.0,
                                          "speed": 13.9, "s": 13.9 * t, "section": int(ids[k])})
            rec.write("/sim/cues", cues_message(t, y_s[k, :3], y_s[k, 3:]))
            if spec.full_topics:
                from mca_runtime.motion import SimCommand

                rec.write("/sim/command", command_message(
                    SimCommand(t, smooth[k], smooth[k] * 0.5, smooth[k] * 0.2)))
                rec.write("/sim/actuators", actuators_message(
                    t, 1 + smooth[k, :3], smooth[k, :3], smooth[k, :3], 1 + smooth[k, 3:],
                    smooth[k, 3:], smooth[k, 3:], True))
                rec.write("/mca/diagnostics", diagnostics_message(t, 0.2))
            if spec.loop == "open":
                value = CALIBRATION.rating(float(raw[k // 20]))
                rec.write("/rating/continuous", KnobSample(t, k, float(raw[k // 20]),
                                                           value).message())
        end = (n - 1) * 0.01
        rec.write("/rating/posthoc", PosthocRating(end, posthoc, "participant").message())
        rec.write("/trial/events", event_message(end, "trial_end"))
    return spec.path, posthoc, spr


@dataclass(frozen=True)
class PlantedStudy:
    directory: Path
    planted: dict[str, dict]
    analysed: tuple[str, ...]
    """Participants with completed sessions."""


def _write_all(specs: list[TrialSpec], processes: int) -> dict[str, tuple]:
    if processes <= 1:
        return {s.path: write_trial(s) for s in specs}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("fork")) as pool:
        return {r[0]: r for r in pool.map(write_trial, specs, chunksize=4)}


def build_planted_study(directory: Path, *, participants: Sequence[str] = PARTICIPANTS,
                        seconds: float = SECONDS, processes: int = 2, full_topics: bool = False,
                        protocol_text: str = PROTOCOL,
                        dropout: str | None = DROPOUT, missing: tuple | None = MISSING,
                        corrected: tuple | None = CORRECTED) -> PlantedStudy:
    """Create the study folder ``directory`` and run every session to its end."""
    from study.store.folder import Study

    protocol = directory.parent / f"{directory.name}-protocol.toml"
    protocol.write_text(protocol_text, encoding="utf-8")
    study = Study.create(protocol, directory, manoeuvre_exists=lambda name: True)
    try:
        planted = {pid: planted_parameters(pid) for pid in participants}
        for k, pid in enumerate(participants):
            study.enrol_participant(pid, age=20 + (7 * k) % 45,
                                    gender="female" if k % 3 else "male",
                                    experience=("0", "1-3", "4-6", ">6")[k % 4],
                                    mileage_km=10000 + 1000 * k, licence=True, synthetic=True,
                                    planted=planted[pid])
        specs = []
        for pid in participants:
            stop = 3 if pid == dropout else None
            for trial in study.trials(pid):
                skip = (missing is not None and (pid, trial.index) == tuple(missing))
                if trial.kind != "trial" or skip or (stop is not None and trial.index >= stop):
                    continue
                path = study.recording_path(trial)
                path.parent.mkdir(parents=True, exist_ok=True)
                specs.append(TrialSpec(str(path), pid, trial.index, trial.condition,
                                       trial.repetition, trial.loop, trial.sections, seconds,
                                       planted[pid], study.protocol.sha256, full_topics))
        written = _write_all(specs, processes)
        for pid in participants:
            while (trial := study.next_trial(pid)) is not None:
                study.start_trial(pid, trial.index)
                path = study.recording_path(trial)
                if pid == dropout and trial.index >= 3:
                    study.abort_trial(pid, "sickness", detail="motion sick")
                    break
                if missing is not None and (pid, trial.index) == tuple(missing):
                    study.abort_trial(pid, "technical", detail="projector failed", repeat=False)
                    study.mark_missing(pid, trial.index, "projector failed; not repeated")
                    continue
                if trial.kind != "trial":
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(b"training drive (not analysed)")
                    written[str(path)] = (str(path), None, {})
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
                _, pr, spr = written[str(path)]
                if pr is not None:
                    if corrected is not None and (pid, trial.index) == tuple(corrected):
                        first = study.record_posthoc(pid, min(pr + 3.0, 15.0),
                                                     entered_by="leader:test")
                        study.record_posthoc(pid, pr, entered_by="leader:test",
                                             replaces=first.id)
                    else:
                        study.record_posthoc(pid, pr, entered_by="participant")
                for section, value in spr.items():
                    study.record_section_rating(pid, section, value, entered_by="leader:test")
                study.complete_trial(pid, path, digest)
        analysed = tuple(p.id for p in study.participants() if p.status == "completed")
    finally:
        study.close()
    return PlantedStudy(directory, planted, analysed)

