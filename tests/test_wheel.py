"""The built wheel works on its own: installed (not editable) and run from an empty folder elsewhere,
`navstudy trial`, `navstudy demo --quick` and `navstudy report` find everything they need (the protocols
are package data)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """The wheel, built from this checkout and installed with --target into a folder of its own (the
    dependencies come from the running environment, so no network is needed); PYTHONPATH puts that folder
    ahead of the checkout's editable install."""
    base = tmp_path_factory.mktemp("wheel")
    dist, target, work, source = base / "dist", base / "site", base / "elsewhere", base / "source"
    work.mkdir()
    # a clean copy of the sources: a stale build/ of the checkout must not slip into the wheel
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        "build", "dist", ".venv", "venv", ".git", "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(dist), str(source)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = next(dist.glob("navstudy-*.whl"))
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                              str(wheel)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr[-3000:]
    env = {**os.environ, "PYTHONPATH": str(target), "NUMBA_CACHE_DIR": str(base / "numba-cache")}
    return {"wheel": wheel, "target": target, "cwd": work, "env": env}


def _navstudy(installed: dict, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "experiment.app.cli", *args], cwd=installed["cwd"],
                          env=installed["env"], capture_output=True, text=True, timeout=timeout)


def test_wheel_ships_the_protocols_and_page_files(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for name in ("power_grid", "infrastructure_monitoring", "study"):
        assert f"protocols/{name}.toml" in names
    assert any(n.startswith("experiment/log/schemas/") and n.endswith(".json") for n in names)
    assert not any(n.startswith("tests/") for n in names)


def test_installed_package_is_the_one_that_runs(installed):
    probe = subprocess.run([sys.executable, "-c", "import experiment, protocols; print(experiment.__file__); "
                            "print(protocols.folder())"], cwd=installed["cwd"], env=installed["env"],
                           capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    for line in probe.stdout.split():
        assert Path(line).resolve().is_relative_to(installed["target"].resolve())


def test_trial_demo_and_report_from_an_empty_folder(installed):
    out = installed["cwd"] / "one"
    trial = _navstudy(installed, "trial", "--scenario", "power_grid", "--condition", "CG-H", "--seed", "3",
                      "--out", str(out), "--json")
    assert trial.returncode == 0, trial.stderr[-3000:]
    outcome = json.loads(trial.stdout)
    assert Path(outcome["file"]).is_file() and outcome["scenario"] == "power_grid"
    demo = _navstudy(installed, "demo", "--quick", "--out", "demo")
    assert demo.returncode == 0, demo.stderr[-3000:]
    data = installed["cwd"] / "demo"
    assert len(list(data.rglob("*.mcap"))) == 4 * 8
    report = _navstudy(installed, "report", str(data), "--out", "again")
    assert report.returncode == 0, report.stderr[-3000:]
    results = json.loads((installed["cwd"] / "again" / "results.json").read_text())
    assert results
