"""Study protocols: the TOML format (``docs/protocol-format.md``) and its validating loader.

A protocol fixes everything about a within-subject motion-cueing study that must not change
while it runs: the conditions (MCA and parameters, or a precomputed motion file for an
external MCA such as the manufacturer's MCA_BM), the phases (training with its repeat policy,
randomized blocks of trials with loop type, manoeuvre, rating methods, sections and breaks),
the seed policy, the knob calibration, the inclusion rules of the analysis and the section
groups (Table 7.6). The thesis' three experiments ship as ``thesis-ch6``, ``thesis-ch7`` and
``thesis-ch8`` in ``protocols/studies/``.

:func:`load_protocol` validates the whole file and reports every problem at once, each as
``file:line: key: expected …, found …`` (:class:`study.exceptions.ProtocolError`).
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import protocols
from ratings.scale import KnobCalibration
from study.exceptions import ProtocolError
from study.protocol._checks import (
    KNOWN_KEYS,
    MCA_KINDS,
    OPEN_LOOP_ONLY,
    RATING_METHODS,
    SCHEMES,
    Checker,
    read_exclusion,
)
from study.protocol.exclusion import ExclusionRules

__all__ = [
    "MCA_KINDS",
    "RATING_METHODS",
    "SCHEMES",
    "Block",
    "Breaks",
    "Condition",
    "LinkSettings",
    "Phase",
    "Protocol",
    "QualityThresholds",
    "SeedPolicy",
    "SessionSettings",
    "TrainingPhase",
    "TrialPolicy",
    "load_protocol",
    "manoeuvre_base",
    "resolve_protocol",
    "shipped_manoeuvre_exists",
]

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
_MANOEUVRE = re.compile(r"^([A-Za-z0-9][A-Za-z0-9_.-]*?)(?:@(\d+))?$")


@dataclass(frozen=True)
class SeedPolicy:
    """Where the study seed comes from."""

    policy: str
    """``fixed`` (the ``value`` below) or ``random`` (drawn once at ``study init``, stored)."""
    value: int | None = None
    """The study seed for ``fixed`` (0 ≤ value < 2**63)."""


@dataclass(frozen=True)
class Condition:
    """One level of the independent variable: an MCA with its parameters."""

    name: str
    """Condition name used in file names and the analysis (``MCA_BM``)."""
    code: str
    """Blinded code shown to the experiment leader and participant (``A``)."""
    mca: str
    """MCA kind: one of :data:`MCA_KINDS`."""
    params: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    """Parameters passed to the MCA (read-only: tables are mappings, arrays tuples)."""
    motion_file: str | None = None
    """``external`` only: precomputed motion (a trial recording with ``/sim/command``),
    relative to the study folder."""


@dataclass(frozen=True)
class Breaks:
    """Breaks within a phase."""

    duration_s: float
    """Length of each break [s]."""
    every: int
    """A break follows every ``every``-th trial of the phase (1: after each trial); none after
    the last trial of the session."""


@dataclass(frozen=True)
class TrainingPhase:
    """Familiarisation drives before the experiment (ch. 6.4.2)."""

    name: str
    manoeuvre: str
    """Manoeuvre name (``NAME`` or driver variant ``NAME@K``)."""
    condition: str
    """Name of the condition that provides the motion."""
    loop: str
    """``open`` (passive, pre-recorded) or ``closed`` (participant drives)."""
    ratings: tuple[str, ...]
    """Rating methods asked for (subset of CR, PR, SPR)."""
    sections: tuple[int, ...]
    """Section ids rated by SPR (empty without SPR)."""
    repetitions: int
    """Training drives always run (2 in ch. 6.4.2)."""
    max_extra: int
    """Further drives the leader may add by marking the training inconsistent (1 in ch. 6.4.2)."""
    breaks: Breaks | None = None
    kind: str = "training"


@dataclass(frozen=True)
class Block:
    """Randomized trials: every condition ``repetitions`` times (ch. 6.4.2, 7.3.1, 8.5.5)."""

    name: str
    conditions: tuple[str, ...]
    repetitions: int
    loop: str
    manoeuvre: str
    ratings: tuple[str, ...]
    sections: tuple[int, ...]
    randomization: str
    """Order scheme: one of :data:`SCHEMES` (see :mod:`study.protocol.randomize`)."""
    breaks: Breaks | None = None
    kind: str = "block"


Phase = TrainingPhase | Block


@dataclass(frozen=True)
class TrialPolicy:
    """What happens to trials that did not end normally."""

    interrupted: str = "repeat"
    """A trial found running at resume (crash, kill -9): ``repeat`` (a new attempt) or ``skip``."""
    technical: str = "repeat"
    """Default after a technical abort: ``repeat`` or ``skip`` (the leader may override)."""
    max_attempts: int = 3
    """Attempts per trial slot, counting every start."""


@dataclass(frozen=True)
class SessionSettings:
    """How the leader runs a session (``[session]``)."""

    start_countdown_s: float | None = None
    """How a drive starts: None (``start = "enter"``, the default): the leader starts each drive
    with Enter; a number: a countdown of that many seconds, which the leader may cut short or
    stop."""


@dataclass(frozen=True)
class LinkSettings:
    """Time-outs of the simulator link (``[link]``; docs/bridge-udp.md)."""

    vehicle_timeout_s: float = 0.2
    """Real time: no vehicle state for this long ends the drive as a technical failure [s].
    Default 200 ms: the host of this machine stalls both vCPUs for 10-40 ms now and then,
    and a driving simulation that sent nothing for 0.2 s has failed the drive (20 states)."""
    lockstep_timeout_s: float = 2.0
    """Lockstep (fast synthetic sessions): the longest wait for the next vehicle state [s]."""
    ack_timeout_s: float = 2.0
    """The wait for the simulator's acknowledgement of START, STOP or RESET [s]."""


@dataclass(frozen=True)
class QualityThresholds:
    """When a drive's data quality makes the console propose to repeat it (``[quality]``)."""

    max_missing_samples_pct: float = 0.1
    """Vehicle states the simulator sent that are not in the recording [% of the drive]."""
    max_deadline_misses_pct: float = 1.0
    """Closed loop: cycles answered with the MCA's fallback [% of the drive]."""
    max_supervision_stops: int = 10
    """Workspace supervision stops (the MCA hit a limit and stopped a DoF)."""
    max_knob_invalid_pct: float = 1.0
    """CR trials: knob samples without a valid value (none, not finite, out of range) [%]."""


@dataclass(frozen=True)
class Protocol:
    """A validated study protocol (immutable)."""

    study_id: str
    title: str
    description: str
    seed: SeedPolicy
    knob: KnobCalibration
    conditions: tuple[Condition, ...]
    phases: tuple[Phase, ...]
    exclusion: ExclusionRules
    section_groups: Mapping[str, tuple[int, ...]]
    """Named groups of section ids (Table 7.6), read-only mapping."""
    policy: TrialPolicy
    source: Path
    """The file it was loaded from."""
    sha256: str
    """sha256 of the file's bytes (hex)."""
    session: SessionSettings = SessionSettings()
    link: LinkSettings = LinkSettings()
    quality: QualityThresholds = QualityThresholds()

    def condition(self, name: str) -> Condition:
        """Return the condition called ``name``."""
        for condition in self.conditions:
            if condition.name == name:
                return condition
        raise KeyError(name)

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The randomized blocks, in protocol order."""
        return tuple(p for p in self.phases if isinstance(p, Block))


def manoeuvre_base(name: str) -> str:
    """Return the course of a manoeuvre reference (``thesis-urban-7@5`` → ``thesis-urban-7``)."""
    return name.split("@", 1)[0]


def shipped_manoeuvre_exists(name: str) -> bool:
    """Check that ``protocols/manoeuvres/BASE.toml`` or ``BASE.csv`` is shipped (NAME@K → BASE)."""
    shipped = set(protocols.list_names("manoeuvres"))
    base = manoeuvre_base(name)
    return f"{base}.toml" in shipped or f"{base}.csv" in shipped


def resolve_protocol(source: str | Path) -> Path:
    """Return the file of a protocol given as a shipped name (``thesis-ch7``) or a path.

    Raises
    ------
    ProtocolError
        If ``source`` is neither an existing file nor a shipped study name.
    """
    path = Path(source)
    if path.is_file():
        return path
    shipped = [n.removesuffix(".toml") for n in protocols.list_names("studies", ".toml")]
    if str(source) in shipped:
        return protocols.data_path("studies", f"{source}.toml")
    raise ProtocolError(
        [
            f"{source}: protocol: expected an existing .toml file or a shipped study "
            f"({', '.join(shipped) or 'none shipped'}), found neither"
        ]
    )


def load_protocol(
    path: str | Path,
    *,
    manoeuvre_exists: Callable[[str], bool] | None = shipped_manoeuvre_exists,
) -> Protocol:
    """Load and validate a protocol file.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    manoeuvre_exists : callable or None
        ``manoeuvre_exists(name) -> bool`` checks each manoeuvre reference (default: the shipped
        manoeuvres, :func:`shipped_manoeuvre_exists`); ``None`` skips the check (a study folder
        re-opened after ``study init`` was checked then).

    Raises
    ------
    ProtocolError
        Listing every problem, one ``file:line: key: expected …, found …`` line each.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ProtocolError([f"{path}: cannot read protocol: {error.strerror or error}"]) from error
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ProtocolError(
            [f"{path}: protocol: expected UTF-8 text, found byte {raw[error.start]:#04x} "
             f"at offset {error.start}"]
        ) from error
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        message = str(error)
        where = re.search(r"\(at line (\d+), column (\d+)\)", message)
        reason = re.sub(r"\s*\(at .*?\)$", "", message)
        location = f"{where.group(1)}:{where.group(2)}" if where else "?"
        raise ProtocolError([f"{path}:{location}: not valid TOML: {reason}"]) from error
    protocol = _build(Checker(path, text), data, manoeuvre_exists, path, raw)
    return protocol


def _build(
    check: Checker,
    data: dict,
    manoeuvre_exists: Callable[[str], bool] | None,
    path: Path,
    raw: bytes,
) -> Protocol:
    check.known(data, (), KNOWN_KEYS["top"])
    study = check.table(data, ("study",))
    study_id = check.string(study, ("study", "id"), pattern=_NAME, pattern_text="a name of "
                            "letters, digits, '_', '.', '+', '-' (at most 64)")
    title = check.string(study, ("study", "title"))
    description = check.string(study, ("study", "description"), required=False) or ""
    check.known(study, ("study",), KNOWN_KEYS["study"])

    seed_table = check.table(data, ("seed",))
    check.known(seed_table, ("seed",), KNOWN_KEYS["seed"])
    policy = check.choice(seed_table, ("seed", "policy"), ("fixed", "random"))
    seed_value = None
    if policy == "fixed":
        seed_value = check.integer(seed_table, ("seed", "value"), minimum=0, maximum=2**63 - 1)
    elif policy == "random" and "value" in seed_table:
        check.issue(("seed", "value"), "no value with policy 'random' (drawn at study init)",
                    seed_table["value"])

    knob_table = check.table(data, ("knob",))
    check.known(knob_table, ("knob",), KNOWN_KEYS["knob"])
    raw_min = check.number(knob_table, ("knob", "raw_min"))
    raw_max = check.number(knob_table, ("knob", "raw_max"))
    if raw_min is not None and raw_max is not None and not raw_max > raw_min:
        check.issue(("knob", "raw_max"), f"a value greater than raw_min = {knob_table['raw_min']}",
                    knob_table["raw_max"])

    conditions = _conditions(check, data)
    by_name = {c.name: c for c in conditions}
    phases = _phases(check, data, by_name, manoeuvre_exists)

    policy_table = check.table(data, ("policy",), required=False) or {}
    check.known(policy_table, ("policy",), KNOWN_KEYS["policy"])
    trial_policy = TrialPolicy(
        interrupted=check.choice(policy_table, ("policy", "interrupted"), ("repeat", "skip"),
                                 default="repeat"),
        technical=check.choice(policy_table, ("policy", "technical"), ("repeat", "skip"),
                               default="repeat"),
        max_attempts=check.integer(policy_table, ("policy", "max_attempts"), minimum=1,
                                   maximum=20, default=3),
    )
    exclusion = read_exclusion(check, data)
    groups = _section_groups(check, data)
    session, link, quality = _session(check, data), _link(check, data), _quality(check, data)

    check.raise_if_any()
    return Protocol(
        study_id=study_id,
        title=title,
        description=description,
        seed=SeedPolicy(policy, seed_value),
        knob=KnobCalibration(float(raw_min), float(raw_max)),
        conditions=conditions,
        phases=phases,
        exclusion=exclusion,
        section_groups=MappingProxyType(groups),
        policy=trial_policy,
        source=path,
        sha256=hashlib.sha256(raw).hexdigest(),
        session=session,
        link=link,
        quality=quality,
    )


def _session(check: Checker, data: dict) -> SessionSettings:
    at = ("session",)
    table = check.table(data, at, required=False) or {}
    check.known(table, at, KNOWN_KEYS["session"])
    start = table.get("start", "enter")
    if start == "enter":
        return SessionSettings()
    if isinstance(start, bool) or not isinstance(start, int | float) or not 0 < start <= 600:
        check.issue((*at, "start"), '"enter" or a countdown of 1-600 s', start)
        return SessionSettings()
    return SessionSettings(float(start))


def _link(check: Checker, data: dict) -> LinkSettings:
    at = ("link",)
    table = check.table(data, at, required=False) or {}
    check.known(table, at, KNOWN_KEYS["link"])
    default = LinkSettings()
    vehicle_ms = check.number(table, (*at, "vehicle_timeout_ms"), minimum=20, maximum=10_000,
                              default=default.vehicle_timeout_s * 1e3)
    lockstep_s = check.number(table, (*at, "lockstep_timeout_s"), minimum=0.1, maximum=600,
                              default=default.lockstep_timeout_s)
    ack_ms = check.number(table, (*at, "ack_timeout_ms"), minimum=50, maximum=60_000,
                          default=default.ack_timeout_s * 1e3)
    if None in (vehicle_ms, lockstep_s, ack_ms):
        return default
    return LinkSettings(vehicle_ms / 1e3, float(lockstep_s), ack_ms / 1e3)


def _quality(check: Checker, data: dict) -> QualityThresholds:
    at = ("quality",)
    table = check.table(data, at, required=False) or {}
    check.known(table, at, KNOWN_KEYS["quality"])
    d = QualityThresholds()
    values = {
        "max_missing_samples_pct": check.number(table, (*at, "max_missing_samples_pct"),
                                                minimum=0, maximum=100,
                                                default=d.max_missing_samples_pct),
        "max_deadline_misses_pct": check.number(table, (*at, "max_deadline_misses_pct"),
                                                minimum=0, maximum=100,
                                                default=d.max_deadline_misses_pct),
        "max_supervision_stops": check.integer(table, (*at, "max_supervision_stops"), minimum=0,
                                               maximum=1_000_000,
                                               default=d.max_supervision_stops),
        "max_knob_invalid_pct": check.number(table, (*at, "max_knob_invalid_pct"), minimum=0,
                                             maximum=100, default=d.max_knob_invalid_pct),
    }
    if None in values.values():
        return d
    return QualityThresholds(**values)


def _conditions(check: Checker, data: dict) -> tuple[Condition, ...]:
    items = check.array_of_tables(data, ("conditions",))
    conditions: list[Condition] = []
    names: set[str] = set()
    codes: set[str] = set()
    for i, item in enumerate(items):
        at = ("conditions", i)
        check.known(item, at, KNOWN_KEYS["condition"])
        name = check.string(item, (*at, "name"), pattern=_NAME,
                            pattern_text="a name of letters, digits, '_', '.', '+', '-'")
        code = check.string(item, (*at, "code"), pattern=re.compile(r"^[A-Za-z0-9]{1,8}$"),
                            pattern_text="1-8 letters or digits")
        mca = check.choice(item, (*at, "mca"), MCA_KINDS)
        params = check.table(item, (*at, "params"), required=False) or {}
        motion_file = check.string(item, (*at, "motion_file"), required=mca == "external")
        if name in names:
            check.issue((*at, "name"), "a condition name not used before", name)
        if code in codes:
            check.issue((*at, "code"), "a blinded code not used before", code)
        names.add(name)
        codes.add(code)
        if mca is not None and mca != "external" and "motion_file" in item:
            check.issue((*at, "motion_file"), "no motion_file unless mca = 'external'",
                        item["motion_file"])
        if mca == "external" and params:
            check.issue((*at, "params"), "no params for mca = 'external' (the motion is "
                        "precomputed)", params)
        if motion_file is not None and (
            Path(motion_file).is_absolute() or ".." in Path(motion_file).parts
        ):
            check.issue((*at, "motion_file"), "a path relative to the study folder, inside it",
                        motion_file)
        conditions.append(Condition(name, code, mca, _freeze(params), motion_file))
    for i, condition in enumerate(conditions):
        if condition.code in names:
            check.issue(("conditions", i, "code"), "a blinded code that is not a condition "
                        "name (it would reveal the condition)", condition.code)
        elif condition.code[:1].upper() in _hints(condition):
            check.issue(("conditions", i, "code"), "a blinded code that does not begin with the "
                        f"first letter of the condition's name or MCA kind ({condition.name}, "
                        f"{condition.mca}: it would hint at the condition)", condition.code)
    return tuple(conditions)


def _hints(condition: Condition) -> set[str]:
    """First letters a blinded code must not begin with: of the MCA kind and of the name."""
    name = re.sub(r"^MCA[_-]?", "", condition.name, flags=re.IGNORECASE)
    return {x[:1].upper() for x in (condition.mca or "", name) if x}


def _freeze(value: object) -> object:
    """Return a read-only copy of a TOML value: tables become mappings, arrays tuples."""
    if isinstance(value, dict):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _phases(
    check: Checker,
    data: dict,
    conditions: dict[str, Condition],
    manoeuvre_exists: Callable[[str], bool] | None,
) -> tuple[Phase, ...]:
    items = check.array_of_tables(data, ("phases",))
    phases: list[Phase] = []
    names: set[str] = set()
    external_use: dict[str, tuple[str, tuple]] = {}
    for i, item in enumerate(items):
        at = ("phases", i)
        kind = check.choice(item, (*at, "kind"), ("training", "block"))
        if kind is None:
            continue
        check.known(item, at, KNOWN_KEYS[kind])
        name = check.string(item, (*at, "name"), pattern=_NAME,
                            pattern_text="a name of letters, digits, '_', '.', '+', '-'")
        if name in names:
            check.issue((*at, "name"), "a phase name not used before", name)
        names.add(name)
        loop = check.choice(item, (*at, "loop"), ("open", "closed"), default="open")
        manoeuvre = _manoeuvre(check, item, (*at, "manoeuvre"), manoeuvre_exists)
        ratings = check.string_list(item, (*at, "ratings"), choices=RATING_METHODS)
        sections = _sections(check, item, at, ratings)
        if loop == "closed" and ratings and "CR" in ratings:
            check.issue((*at, "ratings"), "no CR in a closed-loop phase (the participant "
                        "drives; ch. 8.5.4)", list(ratings))
        breaks = _breaks(check, item, at)
        repetitions = check.integer(item, (*at, "repetitions"), minimum=1, maximum=100)
        if kind == "training":
            used = [check.choice(item, (*at, "condition"), tuple(conditions))]
            max_extra = check.integer(item, (*at, "max_extra"), minimum=0, maximum=20, default=0)
            phase: Phase = TrainingPhase(name, manoeuvre, used[0], loop, ratings, sections,
                                         repetitions, max_extra, breaks)
        else:
            used = check.string_list(item, (*at, "conditions"), choices=tuple(conditions))
            if used and len(set(used)) != len(used):
                check.issue((*at, "conditions"), "each condition once", list(used))
            scheme = check.choice(item, (*at, "randomization"), SCHEMES)
            if scheme == "pairwise" and used and len(used) != 2:
                check.issue((*at, "conditions"), "exactly 2 conditions for randomization "
                            "'pairwise'", list(used))
            if scheme == "williams" and used and len(used) < 2:
                check.issue((*at, "conditions"), "at least 2 conditions for randomization "
                            "'williams'", list(used))
            phase = Block(name, used, repetitions, loop, manoeuvre, ratings, sections, scheme,
                          breaks)
        for condition_name in used or ():
            condition = conditions.get(condition_name)
            if condition is None:
                continue
            if loop == "closed" and condition.mca in OPEN_LOOP_ONLY:
                check.issue((*at, "loop"), f"'open' for condition {condition.name} (mca = "
                            f"'{condition.mca}' needs the whole manoeuvre in advance)", loop)
            if condition.mca == "external" and manoeuvre is not None:
                first = external_use.setdefault(condition.name, (manoeuvre, at))
                if first[0] != manoeuvre:
                    check.issue((*at, "manoeuvre"), f"manoeuvre '{first[0]}' (external "
                                f"condition {condition.name} has one motion_file, computed "
                                f"for {format_at(first[1])})", manoeuvre)
        phases.append(phase)
    if items and not any(isinstance(p, Block) for p in phases) and not check.issues:
        check.issue(("phases",), "at least one phase with kind = 'block'",
                    [p.kind for p in phases])
    return tuple(phases)


def format_at(at: tuple) -> str:
    """Render a phase position for a message (``phases[1]``)."""
    return f"phases[{at[1]}]"


def _manoeuvre(
    check: Checker, item: dict, at: tuple, exists: Callable[[str], bool] | None
) -> str | None:
    name = check.string(item, at, pattern=_MANOEUVRE,
                        pattern_text="a manoeuvre NAME or driver variant NAME@K")
    if name is not None and exists is not None and not exists(name):
        check.issue(at, f"a shipped manoeuvre (protocols/manoeuvres/{manoeuvre_base(name)}"
                    ".toml or .csv)", name)
    return name


def _sections(check: Checker, item: dict, at: tuple, ratings: tuple | None) -> tuple[int, ...]:
    wants_spr = bool(ratings) and "SPR" in ratings
    if "sections" not in item:
        if wants_spr:
            check.missing((*at, "sections"), "the section ids rated by SPR")
        return ()
    sections = check.int_list(item, (*at, "sections"), minimum=1)
    if not wants_spr and ratings is not None:
        check.issue((*at, "sections"), "no sections unless ratings include 'SPR'",
                    item["sections"])
    return sections or ()


def _breaks(check: Checker, item: dict, at: tuple) -> Breaks | None:
    table = check.table(item, (*at, "breaks"), required=False)
    if table is None:
        return None
    check.known(table, (*at, "breaks"), KNOWN_KEYS["breaks"])
    duration = check.number(table, (*at, "breaks", "duration_s"), minimum=0.0)
    every = check.integer(table, (*at, "breaks", "every"), minimum=1, maximum=1000)
    if duration is None or every is None:
        return None
    return Breaks(float(duration), every)


def _section_groups(check: Checker, data: dict) -> dict[str, tuple[int, ...]]:
    table = check.table(data, ("section_groups",), required=False) or {}
    groups: dict[str, tuple[int, ...]] = {}
    for name in table:
        sections = check.int_list(table, ("section_groups", name), minimum=1)
        if sections is not None:
            groups[name] = sections
    return groups
