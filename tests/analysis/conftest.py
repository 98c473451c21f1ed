"""Fixtures of the analysis tests: one planted study folder, loaded and analysed once."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from analysis.data.load import load_study
from analysis.study_analysis import analyze_study
from tests.analysis.planted_study import build_planted_study


@pytest.fixture(scope="session")
def planted(tmp_path_factory):
    """The planted study (tests.analysis.planted_study), built once per test session.

    On tmpfs where there is one: the recorder and study.db fsync every second of data and
    every transaction, which on a busy disk costs more than writing the fixture.
    """
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        root = Path(tempfile.mkdtemp(prefix="cuelab-planted-", dir=shm))
        try:
            yield build_planted_study(root / "study")
        finally:
            shutil.rmtree(root, ignore_errors=True)
    else:
        yield build_planted_study(tmp_path_factory.mktemp("planted") / "study")


@pytest.fixture(scope="session")
def planted_data(planted):
    return load_study(planted.directory)


@pytest.fixture(scope="session")
def planted_analysis(planted_data):
    return analyze_study(planted_data)


@pytest.fixture
def study_copy(planted, tmp_path):
    """A private copy of the planted study folder (with its analysis cache) to alter."""

    def copy(name: str = "copy") -> Path:
        target = tmp_path / name
        shutil.copytree(planted.directory, target)
        return target

    return copy
