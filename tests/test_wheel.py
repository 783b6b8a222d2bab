"""The built wheel works on its own: installed (not editable) and run from an empty folder elsewhere,
`navstudy trial`, `navstudy demo --quick` and `navstudy report` find everything they need (the protocols
are package data); it ships numba's cache of the kernels, so its first trial compiles nothing (issue #15)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from experiment.app.precompile import NOTICE

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """The wheel, built from this checkout and installed with --target into a folder of its own (the
    dependencies come from the running environment, so no network is needed); PYTHONPATH puts that folder
    ahead of the checkout's editable install. NUMBA_CACHE_DIR is unset: numba uses the cache beside the
    installed sources, the one the wheel ships."""
    base = tmp_path_factory.mktemp("wheel")
    dist, target, work, source = base / "dist", base / "site", base / "elsewhere", base / "source"
    work.mkdir()
    # a clean copy of the sources: a stale build/ of the checkout must not slip into the wheel
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        "build", "dist", ".venv", "venv", ".git", "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-v",
                            "-w", str(dist), str(source)], capture_output=True, text=True,
                           env={k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"})
    assert build.returncode == 0, build.stderr[-3000:]
    build_notes = "\n".join(line for line in (build.stdout + build.stderr).splitlines() if "navstudy:" in line)
    wheel = next(dist.glob("navstudy-*.whl"))
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                              str(wheel)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    env["PYTHONPATH"] = str(target)
    return {"wheel": wheel, "target": target, "cwd": work, "env": env, "build_notes": build_notes}


def _navstudy(installed: dict, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "experiment.app.cli", *args], cwd=installed["cwd"],
                          env=installed["env"], capture_output=True, text=True, timeout=timeout)


def test_wheel_ships_the_protocols_and_page_files(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for name in ("power_grid", "infrastructure_monitoring", "study"):
        assert f"protocols/{name}.toml" in names
    assert any(n.startswith("experiment/log/schemas/") and n.endswith(".json") for n in names)
    assert not any(n.startswith("tests/") for n in names)


# A new process's first trial from the installed wheel: every numba compilation counted (numba's event API;
# a kernel loaded from the cache raises no "numba:compile" event), and the cache hits of this package.
FIRST_TRIAL = """
import json
from numba.core import event
from numba.core.registry import CPUDispatcher
compiled = []

class Count(event.Listener):
    def on_start(self, ev):
        compiled.append(getattr(ev.data["dispatcher"].py_func, "__qualname__", "?"))

    def on_end(self, ev):
        pass

event.register("numba:compile", Count())
import experiment
from experiment.app.precompile import compile_trial_kernels
compile_trial_kernels()
hits = {}
import sys
for name, module in list(sys.modules.items()):
    if name.startswith("experiment."):
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == name:
                hits[name + "." + attr] = sum(value.stats.cache_hits.values())
print(json.dumps({"file": experiment.__file__, "compiled": compiled, "hits": hits}))
"""


def test_wheel_ships_the_numba_cache(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    indexes = [n for n in names if n.endswith(".nbi")]
    assert any(n.startswith("experiment/control/__pycache__/kernel.control_step-") for n in indexes), \
        installed["build_notes"]
    assert any(n.startswith("experiment/world/__pycache__/") for n in indexes)
    for index in indexes:  # every index names compiled code that is in the wheel
        assert any(n.startswith(index.removesuffix(".nbi") + ".") and n.endswith(".nbc") for n in names), index
    assert not any(n.endswith(".pyc") for n in names)


def test_first_trial_after_install_compiles_nothing(installed):
    probe = subprocess.run([sys.executable, "-c", FIRST_TRIAL], cwd=installed["cwd"], env=installed["env"],
                           capture_output=True, text=True, timeout=600)
    assert probe.returncode == 0, probe.stderr[-3000:]
    result = json.loads(probe.stdout.splitlines()[-1])
    assert Path(result["file"]).resolve().is_relative_to(installed["target"].resolve())
    assert result["compiled"] == []
    assert result["hits"]["experiment.control.kernel.control_step"] >= 1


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
    assert NOTICE not in trial.stderr  # the shipped cache was used: nothing to compile, nothing announced
    demo = _navstudy(installed, "demo", "--quick", "--out", "demo")
    assert demo.returncode == 0, demo.stderr[-3000:]
    data = installed["cwd"] / "demo"
    assert len(list(data.rglob("*.mcap"))) == 4 * 8
    report = _navstudy(installed, "report", str(data), "--out", "again")
    assert report.returncode == 0, report.stderr[-3000:]
    results = json.loads((installed["cwd"] / "again" / "results.json").read_text())
    assert results



# A process that compiles: a kernel of another package says nothing, the first of this package says it once.
ANNOUNCED = """
from numba import njit
from experiment.app.precompile import announce_compilation

def jitted(module):
    def twice(x):
        return 2.0 * x

    twice.__module__ = module  # as if it were defined there
    return njit(twice)

announce_compilation()
announce_compilation()  # asking again adds no second listener
assert jitted("someone_else")(1.5) == 3.0
print("-- this package --", file=__import__("sys").stderr, flush=True)
assert jitted("experiment.control.fake")(1.5) == 3.0
assert jitted("experiment.world.fake")(2.5) == 5.0
"""


def test_a_first_compilation_of_this_package_is_announced_once():
    run = subprocess.run([sys.executable, "-c", ANNOUNCED], capture_output=True, text=True, timeout=300,
                         env={k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"})
    assert run.returncode == 0, run.stderr[-3000:]
    before, after = run.stderr.split("-- this package --")
    assert NOTICE not in before
    assert after.count(NOTICE) == 1
