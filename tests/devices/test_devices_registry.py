"""The driver registry: the built-in drivers, a lab's driver through the ``navstudy.devices`` entry point
(listed by ``navstudy devices``, usable by ``--device``), a broken one listed with its error, and the one
message for an unknown device."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.devices.registry import drivers, unknown_device_message
from experiment.protocol import protocols_dir

LAB_MODULE = '''
from experiment.devices.base import HandleState, Probe


class LabHandle:
    """A lab's own handle (a test double)."""

    name = "labhandle"
    rate_hz = 200.0
    workspace = (0.1, 0.1, 0.1)
    force_limit_n = 3.0

    def __init__(self, options):
        self.y = float(options.get("y", "0.02"))

    @classmethod
    def probe(cls, options):
        return Probe(True, "the lab's handle is here")

    def open(self):
        pass

    def read(self):
        return HandleState((0.0, self.y, 0.0))

    def render(self, force):
        pass

    def close(self):
        pass
'''


@pytest.fixture
def lab_env(tmp_path: Path) -> dict:
    """An installed 'package' with three entry points: a driver, a broken one, one with a built-in's name."""
    site = tmp_path / "site"
    dist = site / "mylab_haptics-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mylab-haptics\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[navstudy.devices]\nlabhandle = mylab_haptics:LabHandle\n"
                                           "broken = mylab_missing:Nope\nudp = mylab_haptics:LabHandle\n")
    (site / "mylab_haptics.py").write_text(LAB_MODULE)
    return {**os.environ, "PYTHONPATH": str(site) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "experiment.app.cli", *args], capture_output=True, text=True,
                          env=env)


def test_the_built_in_drivers_and_the_unknown_device_message():
    found = drivers()
    assert list(found)[:4] == ["simulated", "replay", "udp", "omega6"]
    assert {found[n].kind for n in ("udp", "omega6")} == {"handle"}
    assert unknown_device_message("nosuch", ["simulated", "udp"]) == \
        "unknown device 'nosuch'; the drivers are: simulated, udp"


def test_a_lab_driver_from_an_entry_point_is_listed_and_runs_a_trial(lab_env, tmp_path):
    r = cli("devices", "--json", env=lab_env)
    assert r.returncode == 0, r.stderr
    rows = {row["name"]: row for row in json.loads(r.stdout)}
    assert list(rows) == ["simulated", "replay", "udp", "omega6", "broken", "labhandle"]
    lab = rows["labhandle"]
    assert lab["available"] and lab["detail"] == "the lab's handle is here"
    assert lab["summary"] == "A lab's own handle (a test double)." and "mylab-haptics 1.0" in lab["origin"]
    assert not rows["broken"]["available"] and "ModuleNotFoundError" in rows["broken"]["detail"]
    assert rows["udp"]["origin"] == "built-in"  # the lab's 'udp' does not replace the built-in one
    text = cli("devices", env=lab_env).stdout
    assert "note: the entry point udp (mylab_haptics:LabHandle) has a built-in driver's name and is ignored" in text
    (tmp_path / "p.toml").write_text((protocols_dir() / "power_grid.toml").read_text().replace(
        "time_limit_s = 90.0", "time_limit_s = 1.0"))
    r = cli("trial", "--scenario", "power_grid", "--condition", "CG-H", "--device", "labhandle", "--device-option",
            "y=0.03", "--protocol", str(tmp_path / "p.toml"), "--out", str(tmp_path), "--json", env=lab_env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["ended_by"] == "time_limit"


def test_an_unknown_device_names_the_drivers_there_are(lab_env, tmp_path):
    r = cli("trial", "--scenario", "power_grid", "--condition", "N", "--device", "nosuch", env=lab_env)
    assert r.returncode == 2
    assert ("unknown device 'nosuch'; the drivers are: simulated, replay, udp, omega6, broken, labhandle "
            "(replay: use navstudy replay)") in r.stderr
    r = cli("devices", "--device", "nosuch", env=lab_env)
    assert r.returncode == 2 and "the drivers are: simulated, replay, udp, omega6, broken, labhandle" in r.stderr
    r = cli("trial", "--scenario", "power_grid", "--condition", "N", "--device", "broken", "--out", str(tmp_path),
            env=lab_env)
    assert r.returncode == 2 and "device 'broken' (mylab_missing:Nope from mylab-haptics 1.0) cannot be loaded: " \
                                 "ModuleNotFoundError" in r.stderr
    r = cli("trial", "--scenario", "power_grid", "--condition", "N", "--device", "udp", "--device-option", "port",
            env=lab_env)
    assert r.returncode == 2 and "--device-option expects KEY=VALUE, got 'port'" in r.stderr
