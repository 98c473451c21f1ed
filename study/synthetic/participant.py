"""Synthetic participants: a planted rating model that generates CR, PR and SPR (demos, tests).

A synthetic participant rates the objective motion incongruence of a drive with the
structure the analysis fits, RM_M (thesis eq. 6.1-6.2, ch. 6.4.4, 6.6.4)::

    OMI[k]  = y_V[k] - y_S[k]          at 100 Hz, channels f_x f_y f_z ω_x ω_y ω_z (ch. 6.5)
    O[j]    = mean of OMI over block j  (20 samples = 0.2 s, the 5 Hz rating grid)
    s[j]    = MA_N( Σ_i w_i |O_i[j]| )                                   (eq. 6.1 with gain)
    R[j]    = C + c_t + m_t[j] · s[j] + e[j]

where ``MA_N`` is the causal moving average of eq. 6.1 with zero initial conditions, ``w``
the participant's non-negative weights (the study's planted weights times an individual
gain), ``C`` an individual offset and ``e`` white noise. People do not repeat themselves
like that, so every drive t varies it (model version 2, calibrated to the reliability the
thesis reports, ch. 6.6.1, 7.5.1, 8.7.1):

* ``m_t[j] = g_t · max(0, 1 + σ_f a[j] + σ_d b[j]) / E[max(0, ·)]``: how strongly the same
  incongruence is felt varies from event to event (``a``: unit AR(1), correlation time of an
  event, σ_f) and drifts slowly within the drive (``b``: unit AR(1) of a minute, σ_d), and
  the whole drive is rated with a gain g_t = exp(N(−σ_g²/2, σ_g)); all have mean 1, so the
  mean rating is the model's and the rating-model fit stays unbiased (a Gaussian, not a
  log-normal, variation: its light upper tail rarely pushes a peak past the end stop 10);
* ``c_t`` ~ N(0, σ_c): the resting level of the drive.

A participant's *reliability* ρ — the expected correlation of two drives of the same
condition at the population's reference coefficient of variation cv of s — fixes
σ_f² + σ_d² = (1/ρ − 1)/(1 + 1/cv²) (the correlation of ``m_1 s`` and ``m_2 s`` with
independent mean-one m of variance σ², before the truncation at 0); the drift takes its
share of it. ρ is drawn per participant: most
raters are *consistent* (ρ from a Beta distribution calibrated to ch. 6.6.1's mean α 0.77,
σ 0.06), a few *borderline* (ρ near the inclusion limits of ch. 6.6.1 / 7.5.1) and a few
*inconsistent* (below); a borderline rater's rating is partly (``signal_fraction``) the
model, partly an own impression as an inconsistent rater's. The rating R[j] is held on the knob
for the 20 samples of block j, so the 5 Hz block mean of the recorded CR is R[j] up to the
knob's quantisation: ``raw = round(calibration.raw(R) / resolution) * resolution``, stopped at
the knob's end stops ``[raw_min, raw_max]`` — a physical end stop, not a clipping of recorded
data: the recorded raw value is what the device reports. An *inconsistent rater* replaces
most of the model by an impression of their own that wanders slowly (AR(1)) and is drawn
afresh for every drive, so their repetitions do not correlate (``kind`` ``inconsistent``).

Post-hoc rating: ``PR = max(0, slope · peak(R) + intercept + e)`` (may exceed 10, ch. 6.4.1);
section rating: ``SPR = clip_0^10(a · mean + (1 - a) · peak + bias + e)`` of R within the
section; both in steps of half a point. Drop-outs: with a set probability the participant
gets motion sick during the first drive after the training.

Every draw is a pure function of (study seed, participant id) — the population parameters
of the study of the study seed alone — and of (trial index, attempt) for the noise of one
drive, through sha256-keyed NumPy ``SeedSequence`` streams. The planted parameters are stored
as ``participants.planted_json`` (:meth:`PlantedParameters.to_json`) so an analysis can be
checked against them. Population ranges: ``protocols/synthetic/participant-model.toml``.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal, stats

import protocols
from mca_runtime.motion import CUE_CHANNELS
from ratings.scale import RATING_SAMPLE_TIME, KnobCalibration
from study.exceptions import SyntheticModelError

__all__ = [
    "BLOCK",
    "KINDS",
    "MODEL_VERSION",
    "PlantedParameters",
    "Population",
    "SyntheticTrial",
    "block_means",
    "correlation",
    "draw_demographics",
    "draw_planted",
    "drive_modulation",
    "knob_raw",
    "latent_rating",
    "load_population",
    "modulation_variance",
    "omi_channels",
    "posthoc_rating",
    "section_rating",
    "stream",
]

MODEL_VERSION = 2
"""Version of the generating model; stored with the planted parameters."""
KINDS = ("consistent", "borderline", "inconsistent")
"""Kinds of synthetic raters (module docstring)."""
BLOCK = 20
"""100 Hz samples per rating sample."""
"""OMI channels in the order of every (N, 6) array."""
POPULATION_FILE = "participant-model.toml"
_SCALE_MAX = 10.0


def stream(*key: object) -> np.random.Generator:
    """Return a generator seeded by sha256 of ``key`` (``stream(seed, "P01", "pr")``).

    Independent of Python's hash randomisation and of the order in which streams are made.
    """
    text = "cuelab-synthetic/v1/" + "/".join(str(part) for part in key)
    digest = hashlib.sha256(text.encode()).digest()
    return np.random.default_rng(np.random.SeedSequence(int.from_bytes(digest, "little")))


# -- the population ------------------------------------------------------------------------


@dataclass(frozen=True)
class Population:
    """Ranges the planted parameters are drawn from (the data file, see its comments)."""

    weights: tuple[float, ...]
    """Population weights [points per m/s², per rad/s], :data:`CUE_CHANNELS` order."""
    weight_spread: float
    window: tuple[int, int]
    gain_sd: float
    offset: tuple[float, float]
    noise_sd: tuple[float, float]
    reliability_mean: float
    reliability_sd: float
    reference_cv: float
    event_time_s: float
    drift_time_s: float
    drift_share: float
    trial_gain_sd: float
    trial_offset_sd: float
    borderline_fraction: float
    borderline_signal_fraction: tuple[float, float]
    inconsistent_fraction: float
    signal_fraction: tuple[float, float]
    wander_mean: float
    wander_sd: float
    wander_time_s: float
    posthoc_slope: tuple[float, float]
    posthoc_intercept: tuple[float, float]
    posthoc_sd: float
    section_mean_share: tuple[float, float]
    section_bias: tuple[float, float]
    section_sd: float
    answer_step: float
    knob_resolution: float
    dropout_probability: float
    leader_consistent_r: float
    demographics: Mapping[str, Any] = field(default_factory=dict)


def _range(table: dict, key: str, where: str, low: float = 0.0) -> tuple[float, float]:
    value = table.get(key)
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)
            or not low <= value[0] <= value[1]):
        raise SyntheticModelError(f"{where}: {key}: expected [lo, hi] with {low:g} <= lo <= hi, "
                                  f"found {value!r}")
    return float(value[0]), float(value[1])


def _number(table: dict, key: str, where: str, low: float = 0.0, high: float = math.inf) -> float:
    value = table.get(key)
    if (not isinstance(value, int | float) or isinstance(value, bool)
            or not math.isfinite(value) or not low <= value <= high):
        raise SyntheticModelError(f"{where}: {key}: expected a number in [{low:g}, {high:g}], "
                                  f"found {value!r}")
    return float(value)


def load_population(path: str | Path | None = None) -> Population:
    """Read the population ranges (default: the shipped ``participant-model.toml``).

    Raises
    ------
    SyntheticModelError
        Naming the file, the key, what was expected and what was found.
    """
    file = Path(path) if path is not None else protocols.data_path("synthetic", POPULATION_FILE)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise SyntheticModelError(f"{file}: cannot read the synthetic-participant model: "
                                  f"{error}") from None

    def table(name: str) -> tuple[dict, str]:
        value = data.get(name)
        if not isinstance(value, dict):
            raise SyntheticModelError(f"{file}: [{name}]: expected a table, found {value!r}")
        return value, f"{file}: [{name}]"

    model, at = table("rating_model")
    weights = model.get("weights")
    if (not isinstance(weights, list) or len(weights) != len(CUE_CHANNELS)
            or not all(isinstance(w, int | float) and w >= 0 for w in weights)):
        raise SyntheticModelError(f"{at}: weights: expected 6 numbers >= 0, found {weights!r}")
    low, high = _range(model, "window", at, low=1)
    if low != int(low) or high != int(high):
        raise SyntheticModelError(f"{at}: window: expected integers, found {model['window']!r}")
    person, p_at = table("individual")
    drives, r_at = table("reliability")
    odd, o_at = table("inconsistent")
    pr, pr_at = table("posthoc")
    spr, s_at = table("section")
    answers, a_at = table("answers")
    knob, k_at = table("knob")
    drop, d_at = table("dropout")
    leader, l_at = table("leader")
    return Population(
        weights=tuple(float(w) for w in weights),
        weight_spread=_number(model, "weight_spread", at, high=2.0),
        window=(int(low), int(high)),
        gain_sd=_number(person, "gain_sd", p_at, high=2.0),
        offset=_range(person, "offset", p_at, low=-_SCALE_MAX),
        noise_sd=_range(person, "noise_sd", p_at),
        reliability_mean=_number(drives, "mean", r_at, low=0.01, high=0.99),
        reliability_sd=_number(drives, "sd", r_at, high=0.3),
        reference_cv=_number(drives, "reference_cv", r_at, low=0.01),
        event_time_s=_number(drives, "event_time_s", r_at, low=RATING_SAMPLE_TIME),
        drift_time_s=_number(drives, "drift_time_s", r_at, low=RATING_SAMPLE_TIME),
        drift_share=_number(drives, "drift_share", r_at, high=1.0),
        trial_gain_sd=_number(drives, "trial_gain_sd", r_at, high=1.0),
        trial_offset_sd=_number(drives, "trial_offset_sd", r_at, high=_SCALE_MAX),
        borderline_fraction=_number(drives, "borderline_fraction", r_at, high=1.0),
        borderline_signal_fraction=_range(drives, "borderline_signal_fraction", r_at),
        inconsistent_fraction=_number(odd, "fraction", o_at, high=1.0),
        signal_fraction=_range(odd, "signal_fraction", o_at),
        wander_mean=_number(odd, "wander_mean", o_at, high=_SCALE_MAX),
        wander_sd=_number(odd, "wander_sd", o_at),
        wander_time_s=_number(odd, "wander_time_s", o_at, low=RATING_SAMPLE_TIME),
        posthoc_slope=_range(pr, "slope", pr_at),
        posthoc_intercept=_range(pr, "intercept", pr_at, low=-_SCALE_MAX),
        posthoc_sd=_number(pr, "sd", pr_at),
        section_mean_share=_range(spr, "mean_share", s_at),
        section_bias=_range(spr, "bias", s_at, low=-_SCALE_MAX),
        section_sd=_number(spr, "sd", s_at),
        answer_step=_number(answers, "step", a_at, low=1e-6),
        knob_resolution=_number(knob, "resolution", k_at, low=1e-12),
        dropout_probability=_number(drop, "probability", d_at, high=1.0),
        leader_consistent_r=_number(leader, "consistent_r", l_at, low=-1.0, high=1.0),
        demographics=dict(data.get("demographics", {})),
    )


# -- planted parameters --------------------------------------------------------------------


@dataclass(frozen=True)
class PlantedParameters:
    """Everything that generates one synthetic participant's ratings (stored as JSON).

    Attributes
    ----------
    participant : str
    weights : tuple of 6 float
        The participant's weights w = gain · population weights [points per m/s², rad/s].
    window : int
        Moving-average length N [5 Hz samples] (the study's).
    offset : float
        C [points].
    noise_sd : float
        Standard deviation of the white noise e at 5 Hz [points].
    consistent : bool
        False for an inconsistent rater (to be excluded by the analysis).
    kind : str
        ``consistent``, ``borderline`` or ``inconsistent`` (:data:`KINDS`).
    reliability : float
        ρ: planted correlation of two drives at the reference cv (module docstring).
    event_sd, drift_sd : float
        σ_f, σ_d of the drive's modulation [-]; event_time_s, drift_time_s their
        correlation times [s].
    trial_gain_sd, trial_offset_sd : float
        σ_g [-] of the drive's log gain and σ_c [points] of its resting level.
    signal_fraction : float
        Share of the model in the rating (1 for consistent raters; borderline and
        inconsistent raters add their own wandering impression).
    posthoc, section : dict
        PR relation (``slope``, ``intercept``, ``sd``), SPR relation (``mean_share``,
        ``bias``, ``sd``).
    dropout_at : float or None
        Fraction of the first drive after the training at which the participant gets
        motion sick and stops (None: stays).
    population_weights : tuple of 6 float
        The study's planted weights (before the individual gain).
    gain : float
    knob : dict
        ``raw_min``, ``raw_max`` (the protocol's calibration = the knob's end stops) and
        ``resolution`` [device units].
    """

    participant: str
    weights: tuple[float, ...]
    window: int
    offset: float
    noise_sd: float
    consistent: bool
    kind: str
    reliability: float
    event_sd: float
    event_time_s: float
    drift_sd: float
    drift_time_s: float
    trial_gain_sd: float
    trial_offset_sd: float
    signal_fraction: float
    wander_mean: float
    wander_sd: float
    wander_time_s: float
    posthoc: Mapping[str, float]
    section: Mapping[str, float]
    answer_step: float
    dropout_at: float | None
    population_weights: tuple[float, ...]
    gain: float
    knob: Mapping[str, float]
    leader_consistent_r: float
    version: int = MODEL_VERSION

    @property
    def calibration(self) -> KnobCalibration:
        """The knob calibration the participant's raw values refer to."""
        return KnobCalibration(self.knob["raw_min"], self.knob["raw_max"])

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object stored in ``participants.planted_json``."""
        data = asdict(self)
        data["channels"] = list(CUE_CHANNELS)
        data["rating_sample_time_s"] = RATING_SAMPLE_TIME
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> PlantedParameters:
        """Read parameters written by :meth:`to_json`.

        Raises
        ------
        SyntheticModelError
            If a key is missing or the model version is not this one.
        """
        if data.get("version") != MODEL_VERSION:
            raise SyntheticModelError(f"planted parameters: version: expected {MODEL_VERSION}, "
                                      f"found {data.get('version')!r}")
        names = cls.__dataclass_fields__
        missing = sorted(set(names) - set(data))
        if missing:
            raise SyntheticModelError(f"planted parameters: missing {', '.join(missing)}")
        values = {name: data[name] for name in names}
        values["weights"] = tuple(float(w) for w in values["weights"])
        values["population_weights"] = tuple(float(w) for w in values["population_weights"])
        return cls(**values)


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1])) if bounds[1] > bounds[0] else bounds[0]


def _beta(rng: np.random.Generator, mean: float, sd: float) -> float:
    """Draw from the Beta distribution with this mean and standard deviation."""
    if sd <= 0.0:
        return mean
    common = mean * (1.0 - mean) / sd**2 - 1.0
    if common <= 0.0:
        raise SyntheticModelError(f"reliability: sd {sd} too large for the mean {mean} of a "
                                  "Beta distribution")
    return float(rng.beta(mean * common, (1.0 - mean) * common))


def modulation_variance(reliability: float, reference_cv: float) -> float:
    """σ_f² + σ_d² that gives two drives the correlation ``reliability`` (module docstring)."""
    return float((1.0 / reliability - 1.0) / (1.0 + 1.0 / reference_cv**2))


def draw_planted(
    study_seed: int,
    participant: str,
    knob: Any,
    population: Population | None = None,
) -> PlantedParameters:
    """Draw a synthetic participant's planted parameters.

    The study's weights and window come from ``study_seed`` alone (one planted rating model
    per study, as the analysis pools participants); gain, offset, noise, consistency,
    PR/SPR relations and drop-out from (``study_seed``, ``participant``).

    Parameters
    ----------
    study_seed : int
    participant : str
    knob : KnobCalibration
        The protocol's knob calibration (``raw_min``, ``raw_max``; its range is the synthetic
        knob's end stops).
    population : Population, optional
        Default: :func:`load_population`.
    """
    population = population or load_population()
    study_rng = stream(study_seed, "study")
    spread = np.exp(study_rng.normal(0.0, population.weight_spread, len(CUE_CHANNELS)))
    base = tuple(float(w) for w in np.asarray(population.weights) * spread)
    window = int(study_rng.integers(population.window[0], population.window[1] + 1))
    rng = stream(study_seed, participant, "planted")
    gain = float(np.exp(rng.normal(0.0, population.gain_sd)))
    consistent = bool(rng.uniform() >= population.inconsistent_fraction)
    signal_fraction = 1.0 if consistent else _uniform(rng, population.signal_fraction)
    dropout = rng.uniform() < population.dropout_probability
    # model version 2's draws come from a stream of their own: every draw of version 1 stays
    variation = stream(study_seed, participant, "reliability")
    borderline = consistent and variation.uniform() < population.borderline_fraction
    kind = "borderline" if borderline else ("consistent" if consistent else "inconsistent")
    if borderline:
        signal_fraction = _uniform(variation, population.borderline_signal_fraction)
    reliability = _beta(variation, population.reliability_mean, population.reliability_sd)
    variance = modulation_variance(reliability, population.reference_cv)
    return PlantedParameters(
        participant=participant,
        weights=tuple(gain * w for w in base),
        window=window,
        offset=_uniform(rng, population.offset),
        noise_sd=_uniform(rng, population.noise_sd),
        consistent=consistent,
        kind=kind,
        reliability=reliability,
        event_sd=float(np.sqrt((1.0 - population.drift_share) * variance)),
        event_time_s=population.event_time_s,
        drift_sd=float(np.sqrt(population.drift_share * variance)),
        drift_time_s=population.drift_time_s,
        trial_gain_sd=population.trial_gain_sd,
        trial_offset_sd=population.trial_offset_sd,
        signal_fraction=signal_fraction,
        wander_mean=population.wander_mean,
        wander_sd=population.wander_sd,
        wander_time_s=population.wander_time_s,
        posthoc={"slope": _uniform(rng, population.posthoc_slope),
                 "intercept": _uniform(rng, population.posthoc_intercept),
                 "sd": population.posthoc_sd},
        section={"mean_share": _uniform(rng, population.section_mean_share),
                 "bias": _uniform(rng, population.section_bias),
                 "sd": population.section_sd},
        answer_step=population.answer_step,
        dropout_at=_uniform(rng, (0.1, 0.9)) if dropout else None,
        population_weights=base,
        gain=gain,
        knob={"raw_min": float(knob.raw_min), "raw_max": float(knob.raw_max),
              "resolution": population.knob_resolution},
        leader_consistent_r=population.leader_consistent_r,
    )


def draw_demographics(study_seed: int, participant: str,
                      population: Population | None = None) -> dict[str, Any]:
    """Draw plausible demographics (ch. 6.4's sample) for a synthetic participant.

    Returns keyword arguments of :meth:`study.store.folder.Study.enrol_participant`: ``age``,
    ``gender``, ``experience``, ``mileage_km``, ``licence``.
    """
    d = (population or load_population()).demographics
    rng = stream(study_seed, participant, "demographics")
    low, high = d.get("age_range", [23, 59])
    age = int(np.clip(round(rng.normal(d.get("age_mean", 33.0), d.get("age_sd", 10.0))),
                      low, high))
    classes = d.get("experience", {"0": 1})
    counts = np.array(list(classes.values()), dtype=float)
    experience = str(rng.choice(list(classes), p=counts / counts.sum()))
    mileage = rng.normal(d.get("mileage_mean_km", 15000.0), d.get("mileage_sd_km", 10000.0))
    return {
        "age": age,
        "gender": "female" if rng.uniform() < d.get("female_share", 0.5) else "male",
        "experience": experience,
        "mileage_km": int(max(0.0, round(mileage, -3))),
        "licence": True,
    }


# -- the rating of one drive (pure functions) ------------------------------------------------


def omi_channels(vehicle_f: ArrayLike, vehicle_omega: ArrayLike, cue_f: ArrayLike,
                 cue_omega: ArrayLike) -> np.ndarray:
    """OMI ``y_V - y_S`` (N, 6) from vehicle and simulator f [m/s²] and ω [rad/s], (N, 3) each."""
    return np.hstack([np.asarray(vehicle_f, float) - np.asarray(cue_f, float),
                      np.asarray(vehicle_omega, float) - np.asarray(cue_omega, float)])


def block_means(x: ArrayLike, block: int = BLOCK) -> np.ndarray:
    """Means of consecutive blocks of ``block`` samples along axis 0 (a last short block kept)."""
    x = np.asarray(x, dtype=float)
    full = x.shape[0] // block
    means = x[: full * block].reshape(full, block, *x.shape[1:]).mean(axis=1)
    if x.shape[0] % block:
        means = np.concatenate([means, x[full * block:].mean(axis=0, keepdims=True)])
    return means


def _ar1(innovations: np.ndarray, time_s: float) -> np.ndarray:
    """Stationary unit-variance AR(1) at 5 Hz with correlation time ``time_s`` [s]."""
    a = math.exp(-RATING_SAMPLE_TIME / time_s)
    driven = np.sqrt(1.0 - a * a) * innovations
    driven[0] = innovations[0]
    return signal.lfilter([1.0], [1.0, -a], driven)


def _wander(p: PlantedParameters, innovations: np.ndarray) -> np.ndarray:
    return p.wander_mean + p.wander_sd * _ar1(innovations, p.wander_time_s)


def drive_modulation(p: PlantedParameters, event: ArrayLike, drift: ArrayLike,
                     gain: float) -> np.ndarray:
    """Return m_t[j] of one drive (module docstring): mean-one multiplicative variation.

    Parameters
    ----------
    p : PlantedParameters
    event, drift : array_like, shape (M,)
        Standard-normal innovations of the event and drift processes.
    gain : float
        A standard-normal draw for the drive's gain g_t.
    """
    event, drift = np.asarray(event, dtype=float), np.asarray(drift, dtype=float)
    sd = math.hypot(p.event_sd, p.drift_sd)
    varied = 1.0 + p.event_sd * _ar1(event, p.event_time_s) + p.drift_sd * _ar1(drift,
                                                                                p.drift_time_s)
    # a feeling cannot turn negative: max(0, ·), divided by its mean Φ(1/sd) + sd φ(1/sd)
    mean = stats.norm.cdf(1.0 / sd) + sd * stats.norm.pdf(1.0 / sd) if sd > 0 else 1.0
    gain_factor = math.exp(p.trial_gain_sd * gain - p.trial_gain_sd**2 / 2.0)
    return np.maximum(varied, 0.0) / mean * gain_factor


def latent_rating(p: PlantedParameters, omi: ArrayLike, noise: ArrayLike,
                  wander: ArrayLike | None = None, modulation: ArrayLike | None = None,
                  offset_shift: float = 0.0) -> np.ndarray:
    """Return the participant's rating R at 5 Hz (module docstring), unbounded [points].

    Parameters
    ----------
    p : PlantedParameters
    omi : array_like, shape (N, 6)
        OMI at 100 Hz [m/s², rad/s].
    noise : array_like, shape (>= M,)
        Standard-normal draws, one per 5 Hz sample (M = ceil(N / 20)); scaled by ``noise_sd``.
    wander : array_like, shape (>= M,), optional
        Standard-normal innovations of an inconsistent rater's own impression.
    modulation : array_like, shape (>= M,), optional
        m_t of the drive (:func:`drive_modulation`); 1 when not given.
    offset_shift : float
        c_t, the drive's change of the resting level [points].
    """
    o = np.abs(block_means(omi))
    m = o.shape[0]
    noise = np.asarray(noise, dtype=float)
    if noise.shape[0] < m:
        raise SyntheticModelError(f"noise: expected at least {m} draws, found {noise.shape[0]}")
    x = o @ np.asarray(p.weights, dtype=float)
    model = signal.lfilter(np.full(p.window, 1.0 / p.window), [1.0], x)
    if modulation is not None:
        model = model * np.asarray(modulation, dtype=float)[:m]
    rating = model
    if p.signal_fraction < 1.0:
        if wander is None or len(wander) < m:
            raise SyntheticModelError("wander: an inconsistent or borderline rater needs one "
                                      "innovation per 5 Hz sample")
        own = _wander(p, np.array(wander[:m], dtype=float))
        rating = p.signal_fraction * model + (1.0 - p.signal_fraction) * own
    return rating + p.offset + offset_shift + p.noise_sd * noise[:m]


def knob_raw(p: PlantedParameters, rating: ArrayLike) -> np.ndarray:
    """Raw knob values for ratings [points]: on the knob's steps, held at its end stops.

    The knob counts ``resolution`` device units per step from its lower end stop; it cannot
    turn past either end (the highest reachable step is the last one inside the range).
    """
    cal = p.calibration
    step = p.knob["resolution"]
    low, high = sorted((cal.raw_min, cal.raw_max))
    raw = np.vectorize(cal.raw, otypes=[float])(np.asarray(rating, float))
    steps = np.clip(np.round((raw - low) / step), 0, math.floor((high - low) / step + 1e-9))
    return low + steps * step


def _step(value: float, step: float) -> float:
    return round(value / step) * step


def posthoc_rating(p: PlantedParameters, rating: ArrayLike, rng: np.random.Generator) -> float:
    """PR of a drive: ``max(0, slope · peak + intercept + e)`` in answer steps (may exceed 10).

    ``peak`` is the largest rating of the drive on the 0-10 scale (the knob showed no more).
    """
    peak = float(np.clip(np.max(rating), 0.0, _SCALE_MAX))
    value = p.posthoc["slope"] * peak + p.posthoc["intercept"] + rng.normal(0, p.posthoc["sd"])
    return max(0.0, _step(value, p.answer_step))


def section_rating(p: PlantedParameters, rating: ArrayLike, rng: np.random.Generator) -> float:
    """SPR of one section from the ratings R inside it, clipped to the 0-10 answer scale."""
    values = np.asarray(rating, dtype=float)
    share = p.section["mean_share"]
    value = (share * values.mean() + (1.0 - share) * values.max() + p.section["bias"]
             + rng.normal(0, p.section["sd"]))
    return float(min(_SCALE_MAX, max(0.0, _step(value, p.answer_step))))


# -- one drive of one participant (lifecycle) ------------------------------------------------


class SyntheticTrial:
    """A synthetic participant during one drive: sees the OMI, turns the knob, answers.

    Open loop: :meth:`rate_in_advance` with the whole OMI (the drive is pre-recorded, so the
    rating of every 0.2 s block is known when the block starts and the 5 Hz block means of the
    recorded CR equal the model). Closed loop: :meth:`observe` each sample as it is driven;
    SPR and PR are formed from what was seen so far.

    Parameters
    ----------
    planted : PlantedParameters
    study_seed : int
    trial_index, attempt : int
        Which drive (a repeated attempt is a new drive with new noise).
    samples : int
        Samples of the drive at 100 Hz (its length).
    """

    def __init__(self, planted: PlantedParameters, study_seed: int, trial_index: int,
                 attempt: int, samples: int) -> None:
        self.planted = planted
        self._key = (study_seed, planted.participant, trial_index, attempt)
        blocks = -(-samples // BLOCK)
        self._noise = stream(*self._key, "noise").standard_normal(blocks)
        self._wander = stream(*self._key, "wander").standard_normal(blocks)
        gain, shift = stream(*self._key, "drive").standard_normal(2)
        self._modulation = drive_modulation(
            planted, stream(*self._key, "event").standard_normal(blocks),
            stream(*self._key, "drift").standard_normal(blocks), float(gain))
        self._offset_shift = float(planted.trial_offset_sd * shift)
        self._omi = np.zeros((samples, len(CUE_CHANNELS)))
        self._sections = np.zeros(samples, dtype=np.int64)
        self._seen = 0
        self._raw: np.ndarray | None = None

    def rate_in_advance(self, omi: ArrayLike) -> np.ndarray:
        """Form the whole drive's rating now; return the raw knob value per 100 Hz sample."""
        omi = np.asarray(omi, dtype=float)
        self._omi[: omi.shape[0]] = omi
        self._seen = omi.shape[0]
        per_block = knob_raw(self.planted, self.rating())
        self._raw = np.repeat(per_block, BLOCK)[: omi.shape[0]]
        return self._raw

    def knob(self, t: float) -> float | None:
        """Raw knob value at trial time ``t`` [s] (the synthetic knob source's function)."""
        if self._raw is None:
            return None
        k = min(max(round(t / 0.01), 0), self._raw.size - 1)
        return float(self._raw[k])

    def knob_block(self, t: np.ndarray) -> np.ndarray:
        """Raw knob values at trial times ``t`` (n,) [s] (:meth:`knob` for an array).

        Raises
        ------
        SyntheticModelError
            The drive was not rated in advance (a block has no "no value").
        """
        if self._raw is None:
            raise SyntheticModelError(f"synthetic participant {self.planted.participant}: the "
                                      "knob of a block needs the rating formed in advance")
        k = np.clip(np.rint(np.asarray(t) / 0.01).astype(np.int64), 0, self._raw.size - 1)
        return self._raw[k]

    def observe(self, omi: ArrayLike, section: int) -> None:
        """Take the OMI (6,) of the next 100 Hz sample and the section id the car is in."""
        if self._seen >= self._omi.shape[0]:
            raise SyntheticModelError(f"synthetic participant {self.planted.participant}: more "
                                      f"samples than the {self._omi.shape[0]} of the drive")
        self._omi[self._seen] = omi
        self._sections[self._seen] = section
        self._seen += 1

    def rating(self) -> np.ndarray:
        """Return the rating R at 5 Hz of what was seen so far [points]."""
        if self._seen == 0:
            return np.zeros(0)
        return latent_rating(self.planted, self._omi[: self._seen], self._noise, self._wander,
                             self._modulation, self._offset_shift)

    def posthoc(self) -> float:
        """Return the PR of the drive seen so far."""
        rating = self.rating()
        return posthoc_rating(self.planted, rating if rating.size else [0.0],
                              stream(*self._key, "posthoc"))

    def section(self, section: int) -> float:
        """Return the SPR of ``section`` (5 Hz ratings of the blocks mostly inside it)."""
        rating = self.rating()
        labels = self._sections[: self._seen]
        full = labels.size // BLOCK * BLOCK
        blocks = labels[:full].reshape(-1, BLOCK)
        inside = list((blocks == section).mean(axis=1) >= 0.5)
        if labels.size > full:
            inside.append(bool((labels[full:] == section).mean() >= 0.5))
        values = rating[np.array(inside, dtype=bool)] if any(inside) else rating[-1:]
        return section_rating(self.planted, values if values.size else [0.0],
                              stream(*self._key, "section", section))


def correlation(a: Sequence[float], b: Sequence[float]) -> float:
    """Pearson r of two rating traces over their common length (0 for a constant trace)."""
    n = min(len(a), len(b))
    x, y = np.asarray(a[:n], float), np.asarray(b[:n], float)
    if n < 2 or np.std(x) == 0 or np.std(y) == 0:
        return 0.0
    return float(np.corrcoef(x, y)[0, 1])
