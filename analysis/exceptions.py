"""Exceptions of ``analysis``.

Every error caused by bad input names the argument (and file, if any), what was expected and
what was found, in one line.
"""


class AnalysisError(Exception):
    """Base class of all ``analysis`` errors reported to the user."""


class AnalysisInputError(AnalysisError, ValueError):
    """Arrays, labels or tables given to an analysis function have the wrong shape or values."""


class StatisticsInputError(AnalysisInputError):
    """Data given to a statistic has the wrong shape, missing values or too few observations."""


class SphericityUndefinedError(StatisticsInputError):
    """Mauchly's test is undefined: fewer subjects than conditions (n − 1 < k − 1)."""


class StudyDataError(AnalysisError, ValueError):
    """A study folder cannot be analysed as it is (participant, trial, file, what is wrong)."""


class IncompleteStudyError(StudyDataError):
    """Sessions are still in progress (participants enrolled or active)."""


class MixedParticipantsError(StudyDataError):
    """The study has real and synthetic participants and no selection says which to analyse."""
