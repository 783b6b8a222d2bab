"""Fixtures for the participants tests (helpers are in participants_testkit.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from participants_testkit import STUDY_FILE

from participants.registry import Registry
from participants.study import Study, load_study


@pytest.fixture
def study() -> Study:
    return load_study(STUDY_FILE)


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return tmp_path / "study"


@pytest.fixture
def registry(data: Path) -> Registry:
    return Registry(data, create=True)


@pytest.fixture
def world_readable_dir():
    """A folder under the system's temp dir (pytest's tmp_path is mode 700: 'nobody' cannot enter it)."""
    import os
    import shutil
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="navstudy-ro-"))
    os.chmod(base, 0o755)
    yield base
    for p in (base, *base.rglob("*")):
        if p.is_dir():
            os.chmod(p, 0o755)
    shutil.rmtree(base)
