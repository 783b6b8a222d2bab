"""Fixtures of the hostile-input corpus: one real short trial file (and its uncompressed copy), one
synthetic study data folder; the damaged variants are made from these in each test's temporary folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hostilekit import navstudy, rewrite, short_protocol


@pytest.fixture
def cli(capsys):
    """``cli("inspect", path)`` → :class:`hostilekit.Outcome` (in-process ``navstudy``)."""
    return lambda *argv: navstudy(capsys, *argv)


@pytest.fixture(scope="session")
def hostile_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hostile")


@pytest.fixture(scope="session")
def short_protocol_file(hostile_root) -> Path:
    """The shipped power-grid protocol with a 3 s time limit (60 control steps)."""
    path = hostile_root / "pg3.toml"
    path.write_text(short_protocol("power_grid", 3.0))
    return path


@pytest.fixture(scope="session")
def trial_file(hostile_root, short_protocol_file) -> Path:
    """A real 3 s power-grid CG-H trial (seed 3, simulated operator), zstd chunks flushed every second."""
    from experiment.app.cli import main

    out = hostile_root / "trial"
    assert main(["trial", "--scenario", "power_grid", "--condition", "CG-H", "--seed", "3",
                 "--protocol", str(short_protocol_file), "--out", str(out), "--json"]) == 0
    (path,) = out.glob("*.mcap")
    return path


@pytest.fixture(scope="session")
def plain_trial_file(hostile_root, trial_file) -> Path:
    """The same trial written again with uncompressed chunks."""
    return rewrite(trial_file, hostile_root / "plain" / trial_file.name, compression="none")


@pytest.fixture(scope="session")
def good_study(hostile_root):
    """A synthetic study (tests/analysis/studykit.py): 5 participants × 2 scenarios × 4 conditions of 2 s
    trials in a registry, with questionnaires."""
    import studykit

    root = hostile_root / "study"
    root.mkdir()
    return studykit.make_study(root, n_participants=5, seconds=2.0)


@pytest.fixture
def study_copy(good_study, tmp_path) -> Path:
    """A fresh copy of the study's data folder (no report in it)."""
    data = tmp_path / "DATA"
    shutil.copytree(good_study.data, data, ignore=shutil.ignore_patterns("report", "backups"))
    return data
