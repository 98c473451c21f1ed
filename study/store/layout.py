"""The files of a study folder: their names, creating a new folder, opening an existing one.

``DIR/protocol.toml`` (frozen copy; its sha256 in study.db), ``DIR/study.db`` and
``DIR/recordings/<participant>/`` (DESIGN.md "Study folder"), and beside the recordings the store
journal and its base copy (:mod:`study.store.journal`). :func:`create_folder` is
``study init``: the folder is assembled under a temporary name and renamed into place, so a
failed init leaves nothing behind. :func:`open_folder` checks an existing folder and opens its
database. :class:`study.store.folder.Study` is the open folder built on them.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
import sqlite3
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

from mca_runtime.simulator.definition import load_simulator
from ratings.recording.recorder import fsync_directory
from study.exceptions import ProtocolError, StudyFolderError
from study.protocol.definition import Protocol, load_protocol, resolve_protocol
from study.protocol.mca_params import params_problems
from study.store.database import now, open_store, transaction
from study.store.files import write_durably
from study.store.journal import JOURNAL_NAME, StoreJournal, reconcile

__all__ = ["DB_NAME", "PROTOCOL_NAME", "RECORDINGS", "create_folder", "open_folder"]

PROTOCOL_NAME = "protocol.toml"
DB_NAME = "study.db"
RECORDINGS = "recordings"


def create_folder(
    protocol: str | Path,
    directory: Path,
    *,
    seed: int | None,
    manoeuvre_exists: Callable[[str], bool] | None,
) -> None:
    """Create a study folder from a protocol (shipped name or path).

    Parameters
    ----------
    protocol : str or Path
        Shipped study name or path of a protocol file; validated completely first.
    directory : Path
        The new folder (it may exist if it is empty).
    seed : int or None
        The study seed, 0 ≤ seed < 2**63; None: the protocol's seed policy.
    manoeuvre_exists : callable or None
        Checks the protocol's manoeuvre names (:func:`study.protocol.definition.load_protocol`).

    Raises
    ------
    ProtocolError
        If the protocol is invalid, or a condition's ``params`` fail its MCA's own checks
        (against the shipped simulator; a session checks again against the one it drives).
    StudyFolderError
        If ``directory`` exists and is not an empty folder, or the seed is out of range.
    """
    if directory.exists() and (not directory.is_dir() or any(directory.iterdir())):
        raise StudyFolderError(f"{directory}: study folder: expected a new or empty folder, "
                               "found existing content (refusing to overwrite a study)")
    source = resolve_protocol(protocol)
    checked = load_protocol(source, manoeuvre_exists=manoeuvre_exists)
    problems = params_problems(checked, load_simulator())  # the shipped one; sessions check theirs
    if problems:
        raise ProtocolError(problems)
    if seed is None:
        seed = checked.seed.value if checked.seed.policy == "fixed" else secrets.randbits(63)
    if not 0 <= seed < 2**63:
        raise StudyFolderError(f"study seed: expected 0 ≤ seed < 2**63, found {seed}")
    directory.parent.mkdir(parents=True, exist_ok=True)
    staging = directory.with_name(f".{directory.name}.init-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        raw = source.read_bytes()
        if hashlib.sha256(raw).hexdigest() != checked.sha256:
            raise StudyFolderError(f"{source}: protocol changed while it was being copied; "
                                   "run study init again")
        write_durably(staging / PROTOCOL_NAME, raw)
        (staging / RECORDINGS).mkdir()
        conn = open_store(staging / DB_NAME)
        conn.journal = StoreJournal(staging / DB_NAME, staging / RECORDINGS)
        try:
            with transaction(conn):
                conn.execute(
                    "INSERT INTO study (singleton, id, title, protocol_sha256, seed, created,"
                    " software_version) VALUES (1, ?, ?, ?, ?, ?, ?)",
                    (checked.study_id, checked.title, checked.sha256, seed, now(),
                     version("cuelab")),
                )
                conn.execute(
                    "INSERT INTO events (wall_time, kind, detail_json) VALUES (?, ?, ?)",
                    (now(), "study_created", json.dumps(
                        {"protocol": str(source), "sha256": checked.sha256, "seed": seed})),
                )
        finally:
            conn.close()
        if directory.exists():
            directory.rmdir()
        staging.rename(directory)
        fsync_directory(directory.parent)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        free = shutil.disk_usage(directory.parent).free
        raise StudyFolderError(f"{directory}: the study folder could not be created "
                               f"({error.strerror}; {free / 1e6:.1f} MB free on its disk); "
                               "nothing was left behind") from error
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def open_folder(directory: Path) -> tuple[sqlite3.Connection, Protocol, int]:
    """Check a study folder and open its database (migrated to the current schema).

    Returns
    -------
    tuple
        The database connection, the frozen protocol and the study seed.

    Raises
    ------
    StudyFolderError
        If the folder, its protocol or its database is missing, or the protocol file no
        longer has the sha256 recorded at ``study init``.
    """
    for name in (PROTOCOL_NAME, DB_NAME):
        if not (directory / name).is_file():
            hint = (f"; it can be rebuilt from the store journal: cuelab study repair "
                    f"{directory}" if name == DB_NAME and
                    (directory / RECORDINGS / JOURNAL_NAME).is_file() else "")
            raise StudyFolderError(f"{directory}: study folder: expected {name} (created by "
                                   f"`cuelab study init`), found none{hint}")
    conn = open_store(directory / DB_NAME)
    conn.journal = StoreJournal(directory / DB_NAME, directory / RECORDINGS)
    try:
        reconcile(conn)
        row = conn.execute("SELECT protocol_sha256, seed FROM study").fetchone()
        if row is None:
            raise StudyFolderError(f"{directory / DB_NAME}: study: expected the study record"
                                   ", found an empty table")
        protocol = load_protocol(directory / PROTOCOL_NAME, manoeuvre_exists=None)
        if protocol.sha256 != row["protocol_sha256"]:
            raise StudyFolderError(
                f"{directory / PROTOCOL_NAME}: sha256: expected {row['protocol_sha256']} "
                f"(recorded at study init), found {protocol.sha256}; the frozen protocol "
                "must not be edited"
            )
    except BaseException:
        conn.close()
        raise
    return conn, protocol, int(row["seed"])
