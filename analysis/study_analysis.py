"""The whole statistical analysis of a loaded study, in the order of the thesis chapters.

:func:`analyze_study` runs, for the :class:`~analysis.data.load.StudyData` of a study folder:
reliability and inclusion (:mod:`analysis.reliability`), then with the included
participants validity (:mod:`analysis.validity`), the tests between conditions
(:mod:`analysis.condition_tests`), the OMI tables (:mod:`analysis.omi_report`), the rating model
(:mod:`analysis.rating_fits`) and, for synthetic participants, the checks against the planted
truth (:mod:`analysis.planted`). :mod:`analysis.report.html` writes the result.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from analysis._background import Background
from analysis.condition_tests import ConditionTests, condition_tests
from analysis.data.load import StudyData
from analysis.omi_report import omi_pmi_correlation, omi_rms
from analysis.planted import planted_checks
from analysis.rating_fits import RatingFits, fit_study_models
from analysis.rating_model import DEFAULT_N_MAX
from analysis.reliability import Reliability, assess_reliability
from analysis.validity import validity
from mca_runtime.process_tuning import frozen_gc, single_threaded_blas

__all__ = ["AnalysisOptions", "StudyAnalysis", "analyze_study", "demographics"]


@dataclass(frozen=True)
class AnalysisOptions:
    """Choices of the analysis (defaults as the thesis where it says).

    Attributes
    ----------
    alpha : float
        Level of every test and assumption check (0.05, ch. 6.6).
    n_max : int
        Largest moving-average length of the rating-model grid search (10, ch. 6.6.4).
    offset : str
        Rating-model offset C: ``free`` (default), ``zero`` (ch. 6.6.4) or ``nonnegative``.
    reference : str or None
        OMI reference condition for τ_OMI (default: the condition with the smallest OMI).
    overrides : tuple of study.protocol.exclusion.Override
        Inclusion decisions added by the analysis.
    """

    alpha: float = 0.05
    n_max: int = DEFAULT_N_MAX
    offset: str = "free"
    reference: str | None = None
    overrides: tuple = field(default_factory=tuple)


@dataclass(frozen=True)
class StudyAnalysis:
    """Every result table of a study (each a tidy DataFrame; see the modules)."""

    data: StudyData
    options: AnalysisOptions
    included: tuple[str, ...]
    reliability: Reliability
    validity: pd.DataFrame
    tests: ConditionTests
    omi_rms: pd.DataFrame
    omi_pmi: pd.DataFrame
    fits: RatingFits
    checks: pd.DataFrame
    demographics: pd.DataFrame


def demographics(participants: pd.DataFrame) -> pd.DataFrame:
    """Sample description as ch. 6.4 gives it (analysed participants): quantity, value.

    Mean and σ use eq. 6.4-6.5 (divisor N).
    """
    own = participants[participants["analysed"]]
    rows = [("participants analysed", len(own)),
            ("participants enrolled", len(participants)),
            ("synthetic (analysed)", int(own["synthetic"].sum()))]
    for gender, count in own["gender"].fillna("not recorded").value_counts().items():
        rows.append((f"gender: {gender}", int(count)))
    for name, column, unit in (("age", "age", "years"), ("annual mileage", "mileage_km", "km")):
        values = own[column].dropna().to_numpy(dtype=float)
        if values.size:
            rows += [(f"{name} mean [{unit}]", round(float(values.mean()), 1)),
                     (f"{name} σ [{unit}]", round(float(values.std()), 1)),
                     (f"{name} range [{unit}]", f"{values.min():g}-{values.max():g}")]
    for experience, count in own["experience"].fillna("not recorded").value_counts().items():
        rows.append((f"simulator experience: {experience} times", int(count)))
    licence = own["licence"].dropna()
    if len(licence):
        rows.append(("driving licence", f"{int(licence.astype(bool).sum())} of {len(licence)}"))
    return pd.DataFrame(rows, columns=["quantity", "value"]).astype({"value": str})


def _included(data: StudyData, reliability: Reliability) -> tuple[str, ...]:
    analysed = list(data.participants.loc[data.participants["analysed"], "participant"])
    rated = set(reliability.table["participant"])
    decided = set(reliability.included)
    return tuple(p for p in analysed if p in decided or p not in rated)


def analyze_study(data: StudyData, options: AnalysisOptions | None = None, *,
                  progress: bool = False) -> StudyAnalysis:
    """Run every analysis of the study (see the module docstring).

    Participants rated by CR whose reliability excludes them are left out of everything
    else; analysed participants without CR trials (a study without CR) are all included.
    """
    from tqdm import tqdm

    options = options or AnalysisOptions()
    bar = tqdm(total=6, desc="analysis", unit="step", disable=not progress, leave=False)
    # statsmodels' Holm procedure runs gc.collect(): spare it the loaded frames; the rating
    # model's thousands of small QR factorisations are 2-10x slower with BLAS threads
    try:
        with frozen_gc(), single_threaded_blas():
            return _analyze(data, options, bar)
    finally:
        bar.close()


def _analyze(data: StudyData, options: AnalysisOptions, bar) -> StudyAnalysis:

    def step(name: str) -> None:
        bar.set_postfix_str(name)
        bar.update()

    reliability = assess_reliability(data, options.overrides)
    step("reliability")
    included = _included(data, reliability)
    # the rating model (the longest step) is fitted in a forked child meanwhile
    with Background(fit_study_models, data, included, n_max=options.n_max,
                    offset=options.offset) as rating_model:
        valid = validity(data, included)
        step("validity")
        tests = condition_tests(data, included, options.alpha)
        step("tests")
        rms = omi_rms(data, options.reference)
        pmi = omi_pmi_correlation(data, included)
        step("OMI")
        fits = rating_model.result()
    step("rating model")
    checks = planted_checks(data, reliability, tests, fits, included)
    step("checks")
    return StudyAnalysis(data=data, options=options, included=included,
                         reliability=reliability, validity=valid, tests=tests,
                         omi_rms=rms, omi_pmi=pmi, fits=fits, checks=checks,
                         demographics=demographics(data.participants))

