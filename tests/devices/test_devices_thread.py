"""The device thread and its watchdog, on a pure-Python handle: stall, silence, bad readings, the force's
bound, ramps, pause, and force off on every way out."""

import math
import re
import threading
import time

import numpy as np
import pytest
from devicekit import PythonHandle

from experiment.devices.base import DeviceError, DeviceFaultError
from experiment.devices.live import LiveDevice
from experiment.devices.mapping import DeviceConfig
from experiment.operators.model import Observation

CFG = DeviceConfig(ramp_in_s=0.05, ramp_out_s=0.05)


def obs(t=0.0):
    return Observation.build(t, 0.05, np.zeros(3), np.zeros(2), np.zeros((4, 2)))


def norm(f):
    return math.sqrt(sum(x * x for x in f))


def wait_for(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        time.sleep(0.005)
    return cond()


def started(handle, cfg=CFG):
    dev = LiveDevice(handle, cfg)
    dev.read(obs())
    dev.read(obs(0.05))  # armed from the second step on
    return dev


def test_the_handle_maps_to_u_h_and_the_force_is_rendered_clamped_after_a_ramp():
    h = PythonHandle(position=(0.0, 0.03, 0.0))
    dev = started(h, DeviceConfig(ramp_in_s=0.05, force_limit_n=4.0))
    try:
        cmd = dev.read(obs(0.1))
        assert cmd.u_h[0] == pytest.approx(6.0 * (0.03 - 0.004)) and cmd.u_h[1] == 0.0 and not cmd.ended
        dev.render_force(np.array([0.0, 100.0]))  # far above the limit
        assert wait_for(lambda: h.forces and norm(h.forces[-1]) > 3.99)
        sizes = [norm(f) for f in h.forces]
        assert max(sizes) <= 4.0 + 1e-12
        rising = [s for s in sizes if 0 < s < 4.0]
        assert rising and rising == sorted(rising)  # ramped in, not a step
        assert h.forces[-1][0] < 0  # up the screen = away from the participant
    finally:
        dev.close()
    assert h.closed and h.forces[-1] == (0.0, 0.0, 0.0)


def test_a_stalled_control_loop_zeroes_the_force_and_ends_the_trial_with_a_stall():
    h = PythonHandle()
    dev = started(h, DeviceConfig(ramp_in_s=0.0))
    try:
        dev.render_force(np.array([3.0, 0.0]))
        assert wait_for(lambda: h.forces and norm(h.forces[-1]) > 2.9)
        # no more steps: the watchdog fires
        assert wait_for(lambda: dev.thread.fault is not None)
        assert wait_for(lambda: h.forces[-1] == (0.0, 0.0, 0.0))
        fault = dev.thread.fault
        assert fault.kind == "stall" and "the control loop stalled" in str(fault) and "limit 80 ms" in str(fault)
        assert dev.thread.zeroed_at is not None and dev.thread.fault_beat is not None
        says = r"stalled: device 'pyhandle' heard nothing .* at trial time t = 1.000 s"
        with pytest.raises(DeviceFaultError, match=says) as info:
            dev.read(obs(1.0))
        assert info.value.kind == "stall"
        dev.render_force(np.array([3.0, 0.0]))  # the fault is latched: nothing is rendered any more
        time.sleep(0.02)
        assert h.forces[-1] == (0.0, 0.0, 0.0)
    finally:
        dev.close()


@pytest.mark.parametrize(("spoil", "says"), [
    (lambda h: setattr(h, "silent", True), r"went silent: nothing for \d+ ms \(limit 30 ms\)"),
    (lambda h: setattr(h, "position", (math.nan, 0.0, 0.0)), r"reported the handle at \[nan, 0.0, 0.0\] m: not three"),
    (lambda h: setattr(h, "position", (0.0, 0.3, 0.0)), r"\[0.0000, 0.3000, 0.0000\] m: outside its workspace"),
    (lambda h: setattr(h, "raise_on_read", OSError("USB unplugged")), "could not be read: USB unplugged"),
])
def test_bad_device_data_is_a_device_fault_naming_device_and_value_and_the_force_goes_to_zero(spoil, says):
    h = PythonHandle()
    dev = started(h, DeviceConfig(ramp_in_s=0.0, silence_timeout_ms=30.0))
    raised = []

    def control_loop():  # steps at 50 Hz until the device fails
        try:
            while True:
                dev.read(obs(2.0))
                time.sleep(0.02)
        except DeviceFaultError as exc:
            raised.append(exc)

    loop = threading.Thread(target=control_loop, daemon=True)
    try:
        dev.render_force(np.array([2.0, 0.0]))
        loop.start()
        assert wait_for(lambda: h.forces and norm(h.forces[-1]) > 1.9)
        spoil(h)
        assert wait_for(lambda: raised)
        assert h.forces[-1] == (0.0, 0.0, 0.0)
        assert raised[0].kind == "device_fault"
        assert re.search("device 'pyhandle' " + ".*" + says, str(raised[0])), str(raised[0])
    finally:
        dev.close()


def test_pause_zeroes_the_force_without_a_stall_and_resume_ramps_it_in_again():
    h = PythonHandle()
    dev = started(h, DeviceConfig(ramp_in_s=0.05))
    try:
        dev.render_force(np.array([2.0, 0.0]))
        assert wait_for(lambda: norm(h.forces[-1]) > 1.99)
        dev.pause()
        assert wait_for(lambda: h.forces[-1] == (0.0, 0.0, 0.0))
        time.sleep(0.2)  # far over the stall timeout: paused is not stalled
        assert dev.thread.fault is None
        n = len(h.forces)
        dev.resume()
        dev.read(obs(1.0))
        assert wait_for(lambda: norm(h.forces[-1]) > 1.99)
        after = [norm(f) for f in h.forces[n:]]
        assert any(0 < s < 1.9 for s in after)  # ramped, not switched on
    finally:
        dev.close()


def test_the_end_of_a_trial_ramps_the_force_out_and_close_leaves_it_zero():
    h = PythonHandle()
    dev = started(h, DeviceConfig(ramp_in_s=0.0, ramp_out_s=0.1))
    dev.render_force(np.array([2.0, 0.0]))
    assert wait_for(lambda: norm(h.forces[-1]) > 1.99)
    n = len(h.forces)
    dev.end_trial()
    out = [norm(f) for f in h.forces[n:]]
    assert out[-1] == 0.0 and any(0 < s < 1.9 for s in out) and out == sorted(out, reverse=True)
    assert dev.thread.fault is None  # the ramp-out is not a stall
    dev.close()
    dev.close()  # idempotent
    assert h.closed and h.forces[-1] == (0.0, 0.0, 0.0)


def test_a_device_that_never_answers_cannot_be_opened():
    h = PythonHandle()
    h.silent = True
    with pytest.raises(DeviceError, match=r"'pyhandle' sent no handle reading within 0.2 s"):
        LiveDevice(h, CFG, connect_timeout_s=0.2)
    assert h.closed


def test_a_non_finite_force_from_the_controller_is_never_rendered():
    h = PythonHandle()
    dev = started(h, DeviceConfig(ramp_in_s=0.0))
    try:
        dev.render_force(np.array([math.nan, 1.0]))
        assert wait_for(lambda: dev.thread.fault is not None)
        assert all(all(math.isfinite(x) for x in f) for f in h.forces)
        assert "not finite" in str(dev.thread.fault)
    finally:
        dev.close()
