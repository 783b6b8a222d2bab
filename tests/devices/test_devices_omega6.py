"""The omega6 driver against a fake Force Dimension SDK (built with the C compiler at test time): a CG-H
trial renders the force (logged) within the safe limit, and the force is zero after the end of the trial,
a stall, an exception, Ctrl-C, bad data, an SDK error and at interpreter exit."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from devicekit import short

from experiment.devices.base import DeviceFaultError, TrialAborted
from experiment.devices.live import open_live_device
from experiment.devices.mapping import DeviceConfig
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.trial import run_trial

ZERO = (0.0, 0.0, 0.0)


def omega6(sdk, cfg=None):
    return open_live_device("omega6", cfg or DeviceConfig(ramp_in_s=0.2, ramp_out_s=0.1), {"library": sdk.path})


def forces_logged(path: Path) -> np.ndarray:
    return np.array([p["force"] for _, p in read_trial(path).messages[lf.TOPIC_OPERATOR_COMMAND]])


def assert_force_off(sdk):
    force, enabled = sdk.last_force()
    assert force == ZERO and not enabled and not sdk.is_open


def spoiled(dev, at_step: int, action):
    """``dev`` with ``action()`` run in place of its ``at_step``-th read (a stall, an exception ...)."""
    read, n = dev.read, [0]

    def spoilt(obs):
        n[0] += 1
        if n[0] == at_step:
            action()
        return read(obs)

    dev.read = spoilt
    return dev


def test_a_cg_h_trial_renders_the_force_within_the_safe_limit_and_ends_with_the_force_off(fake_sdk, tmp_path):
    fake_sdk.set_position(0.0, 0.03, 0.0)
    res = run_trial(short("power_grid", 2.0), "CG-H", 1, omega6(fake_sdk), out=tmp_path / "t.mcap")
    assert res.outcome["ended_by"] == "time_limit" and res.path.exists()
    logged = np.hypot(*forces_logged(res.path).T)
    assert logged.max() > 1.0 and logged.max() <= 5.0 + 1e-12  # [feedback] force_max
    assert 0.0 < fake_sdk.max_norm <= logged.max() + 1e-9  # rendered: the logged force, ramped
    assert fake_sdk.cap == 6.0  # dhdSetMaxForce at the safe limit
    assert_force_off(fake_sdk)
    log = read_trial(res.path)
    timing = [p for _, p in log.messages[lf.TOPIC_LIVE_TIMING]]
    assert timing and all(p["device_rate_hz"] == 1000.0 for p in timing)
    for p in timing:
        lf.validate(lf.TOPIC_LIVE_TIMING, p)
    assert log.metadata["operator"] == "omega6"
    u = np.array([p["u_h"] for _, p in log.messages[lf.TOPIC_OPERATOR_COMMAND]])
    assert np.allclose(u, [6.0 * (0.03 - 0.004), 0.0])  # the handle to the right: the point moves right


def test_the_device_never_renders_more_than_its_safe_limit(fake_sdk, tmp_path):
    fake_sdk.set_position(0.0, 0.03, 0.0)
    dev = omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0, force_limit_n=1.0))
    res = run_trial(short("power_grid", 1.5), "CG-H", 1, dev, out=tmp_path / "t.mcap")
    assert np.hypot(*forces_logged(res.path).T).max() > 1.5
    assert 0.9 < fake_sdk.max_norm <= 1.0 + 1e-12 and fake_sdk.cap == 1.0
    assert_force_off(fake_sdk)


def test_a_stall_zeroes_the_force_and_ends_the_trial_marked_stall_with_its_file_kept(fake_sdk, tmp_path):
    dev = spoiled(omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0)), 20, lambda: time.sleep(0.3))
    says = r"the control loop stalled: device 'omega6' heard nothing from it for \d+ ms"
    with pytest.raises(DeviceFaultError, match=says) as info:
        run_trial(short("power_grid", 3.0), "CG-H", 1, dev, out=tmp_path / "t.mcap")
    assert info.value.kind == "stall"
    assert_force_off(fake_sdk)
    assert dev.thread.zeroed_at >= dev.thread.fault_beat  # zero force after the last command
    assert not (tmp_path / "t.mcap").exists()
    log = read_trial(tmp_path / "t.mcap.partial")
    (_, outcome), = log.messages[lf.TOPIC_OUTCOME]
    assert outcome["ended_by"] == "stall" and not outcome["completed"] and "loop stalled" in outcome["reason"]
    assert len(log.messages[lf.TOPIC_OPERATOR_COMMAND]) == 19


def test_an_exception_in_the_control_loop_switches_the_force_off(fake_sdk, tmp_path):
    def boom():
        raise RuntimeError("a bug in the loop")

    dev = spoiled(omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0)), 15, boom)
    with pytest.raises(RuntimeError, match="a bug in the loop"):
        run_trial(short("power_grid", 3.0), "CG-H", 1, dev, out=tmp_path / "t.mcap")
    assert fake_sdk.max_norm > 0  # a force had been rendered
    assert_force_off(fake_sdk)
    assert (tmp_path / "t.mcap.partial").exists()


@pytest.mark.parametrize("answer", ["a", "r"])
def test_ctrl_c_pauses_with_the_force_off_then_aborts_or_resumes(fake_sdk, tmp_path, answer):
    asked, seen = [], []

    def prompt(question):
        asked.append(question)
        seen.append(fake_sdk.last_force()[0])  # what the hand feels while the question is up
        return answer

    # Ctrl-C at the 10th step, while the trial runs (the loop's handler is in place)
    dev = spoiled(omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0)), 10, lambda: os.kill(os.getpid(), signal.SIGINT))
    proto = short("power_grid", 1.5)
    if answer == "a":
        with pytest.raises(TrialAborted, match="the experimenter aborted the trial at t = "):
            run_trial(proto, "CG-H", 1, dev, out=tmp_path / "t.mcap", pause_prompt=prompt)
        (_, outcome), = read_trial(tmp_path / "t.mcap.partial").messages[lf.TOPIC_OUTCOME]
        assert outcome["ended_by"] == "aborted"
    else:
        res = run_trial(proto, "CG-H", 1, dev, out=tmp_path / "t.mcap", pause_prompt=prompt)
        assert res.outcome["ended_by"] == "time_limit" and res.timing["steps"] == 30
        paused = [p["paused_s_total"] for _, p in read_trial(res.path).messages[lf.TOPIC_LIVE_TIMING]]
        assert paused[-1] > 0
    assert len(asked) == 1 and "paused at t = " in asked[0] and "[r]esume or [a]bort" in asked[0]
    assert seen == [ZERO]
    assert_force_off(fake_sdk)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize(("spoil", "says"), [
    (lambda sdk: sdk.fail_after(30), "device 'omega6' could not be read: dhdGetPosition failed: communication error"),
    (lambda sdk: sdk.nan_after(30), r"device 'omega6' reported the handle at \[nan, 0.03, 0.0\] m: not three finite"),
    (lambda sdk: threading.Timer(0.4, sdk.set_position, (0.0, 0.2, 0.0)).start(),
     r"device 'omega6' reported the handle at \[0.0000, 0.2000, 0.0000\] m: outside its workspace"),
])
def test_bad_device_data_ends_the_trial_naming_device_and_value_with_the_force_off(fake_sdk, tmp_path, spoil, says):
    fake_sdk.set_position(0.0, 0.03, 0.0)
    dev = omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0))
    spoil(fake_sdk)
    with pytest.raises(DeviceFaultError, match=says):
        run_trial(short("power_grid", 3.0), "CG-H", 1, dev, out=tmp_path / "t.mcap")
    assert_force_off(fake_sdk)
    (_, outcome), = read_trial(tmp_path / "t.mcap.partial").messages[lf.TOPIC_OUTCOME]
    assert outcome["ended_by"] == "device_fault" and "omega6" in outcome["reason"]


def _cli(*args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "experiment.app.cli", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, **kw)


def test_navstudy_trial_with_the_omega6_and_the_force_is_off_at_the_end(fake_sdk_path, tmp_path):
    from experiment.protocol import protocols_dir

    (tmp_path / "p.toml").write_text((protocols_dir() / "power_grid.toml").read_text().replace(
        "time_limit_s = 90.0", "time_limit_s = 1.5"))
    log = tmp_path / "fake.log"
    env = {"FAKE_DHD_POSITION": "0,0.03,0", "FAKE_DHD_LOG": str(log)}
    r = _cli("trial", "--scenario", "power_grid", "--condition", "CG-H", "--device", "omega6", "--device-option",
             f"library={fake_sdk_path}", "--protocol", str(tmp_path / "p.toml"), "--out", str(tmp_path), env=env)
    assert r.returncode == 0, r.stderr
    calls, max_norm, fx, fy, fz, enabled, is_open = log.read_text().split()
    assert int(calls) > 1000 and 0 < float(max_norm) <= 5.0 + 1e-9  # ~1 kHz; the CG-H force (≤ force_max)
    assert (float(fx), float(fy), float(fz), enabled, is_open) == (0.0, 0.0, 0.0, "0", "0")
    r = _cli("devices", "--device", "omega6", env={"NAVSTUDY_DHD_LIBRARY": str(fake_sdk_path)})
    assert r.returncode == 0 and "omega6  yes" in r.stdout and "1 device(s) connected" in r.stdout
    r = _cli("devices", "--device", "omega6", env={"NAVSTUDY_DHD_LIBRARY": str(fake_sdk_path), "FAKE_DHD_DEVICES": "0"})
    assert "omega6  no" in r.stdout and "no device is connected" in r.stdout


def test_the_force_is_switched_off_at_interpreter_exit(fake_sdk_path, tmp_path):
    log = tmp_path / "fake.log"
    code = ("import numpy as np, time; from experiment.devices.live import open_live_device; "
            "from experiment.devices.mapping import DeviceConfig; "
            f"d = open_live_device('omega6', DeviceConfig(ramp_in_s=0.0), {{'library': {str(fake_sdk_path)!r}}}); "
            "d.thread.arm(); "
            "d.render_force(np.array([3.0, 0.0])); time.sleep(0.2); print('leaving without close')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "FAKE_DHD_LOG": str(log)})
    assert r.returncode == 0 and "leaving" in r.stdout, r.stderr
    calls, max_norm, fx, fy, fz, enabled, is_open = log.read_text().split()
    assert float(max_norm) == pytest.approx(3.0)  # the force was on
    assert (float(fx), float(fy), float(fz), enabled, is_open) == (0.0, 0.0, 0.0, "0", "0")


def test_a_trial_that_cannot_start_still_releases_the_device(fake_sdk, tmp_path):
    (tmp_path / "t.mcap").write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="never overwritten"):
        run_trial(short("power_grid", 1.0), "CG-H", 1, omega6(fake_sdk), out=tmp_path / "t.mcap")
    assert_force_off(fake_sdk)
    assert (tmp_path / "t.mcap").read_bytes() == b"precious"


def test_live_trials_verify_identical_whether_finished_or_stopped(fake_sdk, tmp_path):
    """Replay re-simulates a live trial from its logged commands: /live/timing (the wall clock's) and the
    closing lines of a stopped trial are set aside, everything else is bit for bit."""
    from experiment.replay.verify import verify

    fake_sdk.set_position(0.0, 0.03, 0.0)
    done = run_trial(short("power_grid", 1.5), "CG-H", 1, omega6(fake_sdk), out=tmp_path / "done.mcap")
    res = verify(done.path)
    assert res.identical and not res.prefix_only, res.report()
    assert any("/live/timing" in n for n in res.notes)
    dev = spoiled(omega6(fake_sdk, DeviceConfig(ramp_in_s=0.0)), 20, lambda: time.sleep(0.3))
    with pytest.raises(DeviceFaultError):
        run_trial(short("power_grid", 3.0), "CG-H", 1, dev, out=tmp_path / "stall.mcap")
    res = verify(tmp_path / "stall.mcap.partial")
    assert res.identical and res.prefix_only, res.report()
    assert any("stopped (stall" in n for n in res.notes)
