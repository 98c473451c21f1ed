"""Fixtures of the study tests: protocol files and study folders in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest

from study.store.folder import Study
from tests.study.study_helpers import BASE_PROTOCOL, manoeuvre_exists


@pytest.fixture
def write_protocol(tmp_path: Path):
    def write(text: str = BASE_PROTOCOL, name: str = "unit.toml") -> Path:
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        return path

    return write


@pytest.fixture
def make_study(tmp_path: Path, write_protocol):
    """Create a study folder; by default the external motion file is put in place."""
    opened: list[Study] = []

    def make(text: str = BASE_PROTOCOL, *, with_motion: bool = True, name: str = "study") -> Study:
        study = Study.create(write_protocol(text), tmp_path / name,
                             manoeuvre_exists=manoeuvre_exists)
        if with_motion:
            for _, path in study.missing_motion_files():
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(b"precomputed motion")
        opened.append(study)
        return study

    yield make
    for study in opened:
        study.close()
