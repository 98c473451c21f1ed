"""Exceptions of ``study``.

Every message names the file (study folder, protocol) and the key, trial or participant it is
about, what was expected and what was found — in one line.
"""


class StudyError(Exception):
    """Base class of all ``study`` errors reported to the user."""


class ProtocolError(StudyError, ValueError):
    """A protocol file is not valid TOML or violates the protocol format.

    ``issues`` holds one self-contained line per problem (``file:line: key: expected …,
    found …``); ``str(error)`` is those lines joined by newlines.
    """

    def __init__(self, issues: list[str]) -> None:
        self.issues = list(issues)
        super().__init__("\n".join(self.issues))


class StudyFolderError(StudyError, ValueError):
    """A study folder is missing, not empty where it must be, or inconsistent with study.db."""


class StoreError(StudyError, RuntimeError):
    """study.db cannot be opened or written (permissions, corruption, busy)."""


class MigrationError(StoreError):
    """A schema migration failed (it was rolled back) or the schema is newer than this cuelab."""


class UnknownParticipantError(StudyError, KeyError):
    """No participant with this pseudonymous id is enrolled in the study."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class DuplicateParticipantError(StudyError, ValueError):
    """A participant with this pseudonymous id is already enrolled."""


class ParticipantDataError(StudyError, ValueError):
    """A participant's id or demographic value is malformed."""


class IllegalTransitionError(StudyError, RuntimeError):
    """A trial or participant cannot make the requested state transition from its state."""


class TrainingRepeatLimitError(IllegalTransitionError):
    """The training was already repeated as often as the protocol allows."""


class RatingError(StudyError, ValueError):
    """A post-hoc or section rating is out of range, not part of the trial, or a duplicate."""


class RecordingFileError(StudyError, FileNotFoundError):
    """A trial's recording or an external motion file is missing or its sha256 differs."""


class PlanError(StudyError, ValueError):
    """A randomization scheme cannot order the given conditions, or a stored plan is stale."""


class SyntheticModelError(StudyError, ValueError):
    """The synthetic-participant model file or a planted parameter set is malformed."""


class MotionPreparationError(StudyError, RuntimeError):
    """A condition's simulator motion cannot be computed, loaded or played on a manoeuvre."""


class ConsoleInputError(StudyError, EOFError):
    """The leader's console has no more input (end of file or an exhausted script)."""


class SessionError(StudyError, RuntimeError):
    """A session cannot run: wrong participant type, nothing to resume, simulator refused."""


class SessionLockedError(SessionError):
    """Another process runs this participant's session (the message names it)."""
