"""Trial metadata (the MCAP metadata record ``trial``) and recording attachments.

The ``trial`` record identifies a recording without the study database: who, which trial,
which condition under which blinded code, which protocol and simulator files (sha256), which
software, when, and whether the participant was synthetic. MCAP metadata maps strings to
strings: integers are written in decimal, booleans as ``true``/``false``, and "not part of a
study" (a plain ``cuelab mca run``) as the empty string.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from ratings.exceptions import MetadataError, RecordingNotFoundError
from ratings.recording.topics import WALL_TIME_PATTERN

__all__ = [
    "MCA_CONFIG",
    "SHOWN_BLINDED",
    "TRIAL_RECORD",
    "Attachment",
    "TrialMetadata",
    "mca_config_extra",
    "software_version",
    "wall_clock_now",
]

TRIAL_RECORD = "trial"
"""Name of the MCAP metadata record holding :class:`TrialMetadata`."""

MCA_CONFIG = "mca_config"
"""Extra key of the MCA's resolved configuration (a JSON object as text)."""

SHOWN_BLINDED = ("phase", "kind", "attempt", "loop", "manoeuvre", "simulator", "link",
                 "drive_process_priority", "cpu_latency_us")
"""Trial metadata extras a blinded view keeps (none of them names the condition)."""

_SHA256 = re.compile(r"^([0-9a-f]{64})?$")
_INTEGER_FIELDS = ("session", "trial_index", "repetition")


def software_version() -> str:
    """Return the installed cuelab version (``cuelab x.y.z``), or ``cuelab unknown``."""
    try:
        return f"cuelab {version('cuelab')}"
    except PackageNotFoundError:
        return "cuelab unknown"


def wall_clock_now() -> str:
    """Return the wall-clock time now as ISO 8601 in UTC (``2025-03-01T09:15:02.5+00:00``)."""
    return datetime.now(UTC).isoformat()


def mca_config_extra(mca: object) -> dict[str, str]:
    """Return the :data:`MCA_CONFIG` extra of an MCA: its ``resolved_config()`` as JSON."""
    config = mca.resolved_config()  # type: ignore[attr-defined]
    return {MCA_CONFIG: json.dumps(config, sort_keys=True)}


@dataclass(frozen=True)
class TrialMetadata:
    """Who, what and when of one trial recording (metadata record ``trial``).

    Attributes
    ----------
    study : str
        Study id ("" outside a study).
    participant : str
        Pseudonymous participant id.
    session : int or None
        Session number of the participant (1-based).
    trial_index : int or None
        Position of the trial in the participant's plan (1-based).
    condition : str
        Condition name (e.g. ``mpc``), known to the analysis, not to the participant.
    blinded_code : str
        The code the condition runs under in the session (what the leader's console shows).
    repetition : int or None
        Repetition of the condition (1-based).
    protocol_sha256 : str
        sha256 (hex) of the protocol file, "" if none.
    simulator_sha256 : str
        sha256 (hex) of the simulator definition file, "" if unknown.
    software_version : str
        Software that recorded the trial (default: the installed cuelab version).
    wall_clock_start : str
        Wall-clock time of trial start, ISO 8601 with UTC offset (default: now).
    synthetic : bool
        True for simulated participants (demos and tests), never for real data.
    extra : Mapping of str to str
        Further string entries (e.g. ``mca``, ``manoeuvre``), stored as they are.
    """

    study: str = ""
    participant: str = ""
    session: int | None = None
    trial_index: int | None = None
    condition: str = ""
    blinded_code: str = ""
    repetition: int | None = None
    protocol_sha256: str = ""
    simulator_sha256: str = ""
    software_version: str = field(default_factory=software_version)
    wall_clock_start: str = field(default_factory=wall_clock_now)
    synthetic: bool = False
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problems = []
        for name in _INTEGER_FIELDS:
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or value < 0
            ):
                problems.append(f"{name}: expected a non-negative integer or None, got {value!r}")
        for name in ("protocol_sha256", "simulator_sha256"):
            if not isinstance(getattr(self, name), str) or not _SHA256.match(getattr(self, name)):
                problems.append(
                    f"{name}: expected 64 lower-case hex digits or '', got {getattr(self, name)!r}"
                )
        if not re.match(WALL_TIME_PATTERN, str(self.wall_clock_start)):
            problems.append(
                "wall_clock_start: expected ISO 8601 with seconds and UTC offset, "
                f"got {self.wall_clock_start!r}"
            )
        if not isinstance(self.synthetic, bool):
            problems.append(f"synthetic: expected true/false, got {self.synthetic!r}")
        own = {f.name for f in fields(self)} | {"format_version"}
        extra = dict(self.extra)
        for key, value in extra.items():
            if key in own or not isinstance(key, str) or not isinstance(value, str):
                problems.append(f"extra: {key!r}: expected a new string key with a string value")
        if problems:
            raise MetadataError("trial metadata: " + "; ".join(problems))
        object.__setattr__(self, "extra", extra)

    @property
    def mca_config(self) -> dict | None:
        """The MCA's resolved configuration (:data:`MCA_CONFIG`), or ``None`` if not stored.

        Raises
        ------
        MetadataError
            The stored text is not a JSON object.
        """
        text = self.extra.get(MCA_CONFIG)
        if not text:
            return None
        try:
            config = json.loads(text)
        except json.JSONDecodeError as error:
            raise MetadataError(f"trial metadata: {MCA_CONFIG}: not JSON ({error})") from None
        if not isinstance(config, dict):
            raise MetadataError(f"trial metadata: {MCA_CONFIG}: expected a JSON object, got "
                                f"{type(config).__name__}")
        return config

    @property
    def in_study(self) -> bool:
        """Whether the trial belongs to a study (its condition then runs under a code)."""
        return bool(self.study)

    def blinded(self) -> TrialMetadata:
        """Return the metadata a leader may see during a study: no condition, no MCA.

        For a study trial the condition is replaced by ``"(blinded)"`` and only the extras in
        :data:`SHOWN_BLINDED` are kept (``mca``, ``mca_params``, ``mca_config``, the motion
        file would name the condition); any other trial is returned unchanged.
        """
        if not self.in_study:
            return self
        return replace(self, condition="(blinded)",
                       extra={k: v for k, v in self.extra.items() if k in SHOWN_BLINDED})

    def to_record(self) -> dict[str, str]:
        """Return the string map written as the MCAP metadata record ``trial``."""
        record: dict[str, str] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "extra":
                continue
            if value is None:
                record[f.name] = ""
            elif isinstance(value, bool):
                record[f.name] = "true" if value else "false"
            else:
                record[f.name] = str(value)
        return record | dict(self.extra)

    @classmethod
    def from_record(cls, record: Mapping[str, str]) -> TrialMetadata:
        """Parse a ``trial`` metadata record (unknown keys go to :attr:`extra`).

        Raises
        ------
        MetadataError
            A key is missing or a value malformed (the message names them).
        """
        known = {f.name for f in fields(cls)} - {"extra"}
        missing = sorted(known - set(record))
        if missing:
            raise MetadataError(f"trial metadata: missing keys {', '.join(missing)}")
        values: dict = {}
        for name in known:
            text = record[name]
            if name in _INTEGER_FIELDS:
                if text and not text.isdigit():
                    raise MetadataError(
                        f"trial metadata: {name}: expected an integer, got {text!r}"
                    )
                values[name] = int(text) if text else None
            elif name == "synthetic":
                if text not in ("true", "false"):
                    raise MetadataError(
                        f"trial metadata: synthetic: expected true/false, got {text!r}"
                    )
                values[name] = text == "true"
            else:
                values[name] = text
        extra = {k: v for k, v in record.items() if k not in known and k != "format_version"}
        return cls(**values, extra=extra)


@dataclass(frozen=True)
class Attachment:
    """A file stored inside a recording (e.g. the protocol), as an MCAP attachment.

    Attributes
    ----------
    name : str
        File name, e.g. ``protocol.toml``.
    media_type : str
        Media type, e.g. ``application/toml``.
    data : bytes
        The file content.
    create_time_ns : int
        Creation time of the file [ns since the Unix epoch], 0 if unknown.
    log_time_ns : int
        Trial time the attachment belongs to [ns since trial start].
    """

    name: str
    media_type: str
    data: bytes
    create_time_ns: int = 0
    log_time_ns: int = 0

    @property
    def sha256(self) -> str:
        """sha256 (hex) of :attr:`data`."""
        return hashlib.sha256(self.data).hexdigest()

    @classmethod
    def from_file(cls, path: str | Path, media_type: str = "") -> Attachment:
        """Read a file into an attachment (media type from the suffix unless given)."""
        path = Path(path)
        if not path.is_file():
            raise RecordingNotFoundError(f"{path}: attachment file not found")
        types = {
            ".toml": "application/toml",
            ".json": "application/json",
            ".csv": "text/csv",
            ".txt": "text/plain",
            ".md": "text/markdown",
        }
        return cls(
            name=path.name,
            media_type=media_type or types.get(path.suffix, "application/octet-stream"),
            data=path.read_bytes(),
            create_time_ns=path.stat().st_mtime_ns,
        )
