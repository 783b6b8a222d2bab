"""A handle driver as the trial loop's input device: device thread, mapping, watchdog, force off.

:class:`LiveDevice` opens a :class:`~experiment.devices.base.HandleDriver`, runs it in a
:class:`~experiment.devices.thread.DeviceThread` and, once per control step, turns the newest handle
reading into u_h (eq. (10), :func:`~experiment.devices.mapping.handle_to_rate`) and the controller's force
(eq. (5), world frame) into a device force. The force is off — zero, forces disabled — after
:meth:`LiveDevice.close`, which runs on every way out: the trial's end (after a ramp-out), an exception,
Ctrl-C (the trial loop's ``finally``) and interpreter exit (``atexit``).
"""

from __future__ import annotations

import atexit
import sys
import time

import numpy as np

from experiment.devices.base import DeviceError, DeviceFaultError, HandleDriver
from experiment.devices.mapping import DeviceConfig, force_to_device, handle_to_rate
from experiment.devices.thread import DeviceThread
from experiment.operators.model import Command, Observation

SWITCH_INTERVAL_S = 0.0002
"""While a device thread runs, the interpreter hands the GIL over every 0.2 ms (instead of 5 ms), so the
thread's 1 kHz tick is not held up by the control loop's Python code."""


def _stats_us(samples: list[float]) -> tuple[float, float, float]:
    if not samples:
        return 0.0, 0.0, 0.0
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


class LiveDevice:
    """A handle driver behind the :class:`~experiment.devices.base.InputDevice` protocol (paced)."""

    paced = True

    def __init__(self, driver: HandleDriver, config: DeviceConfig | None = None, *, connect_timeout_s: float = 5.0):
        self.driver = driver
        self.config = config or DeviceConfig()
        self.name = driver.name
        self.limit_n = min(float(self.config.force_limit_n), float(driver.force_limit_n))
        self._closed = False
        self._armed = False
        self._reads = 0
        self._periods: list[float] = []
        set_limit = getattr(driver, "set_safe_limit", None)
        if callable(set_limit):  # the driver caps the force itself too (the Omega.6's dhdSetMaxForce)
            set_limit(self.limit_n)
        driver.open()
        atexit.register(self.close)
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, SWITCH_INTERVAL_S))
        c = self.config
        self.thread = DeviceThread(driver, limit_n=self.limit_n, ramp_in_s=c.ramp_in_s, ramp_out_s=c.ramp_out_s,
                                   stall_timeout_s=c.stall_timeout_ms / 1e3,
                                   silence_timeout_s=c.silence_timeout_ms / 1e3)
        self.thread.start()
        if not self.thread.wait_for_state(connect_timeout_s):
            fault = self.thread.fault
            self.close()
            if fault is not None:
                raise DeviceError(str(fault))
            raise DeviceError(f"device {self.name!r} sent no handle reading within {connect_timeout_s:g} s"
                              + (f" ({driver.waiting_for})" if hasattr(driver, "waiting_for") else ""))

    # -- the InputDevice protocol ----------------------------------------------------------------

    def read(self, obs: Observation) -> Command:
        fault = self.thread.fault
        if fault is not None:
            raise DeviceFaultError(f"{fault} at trial time t = {obs.t:.3f} s; the force was zeroed",
                              kind=fault.kind, device=self.name)
        self._reads += 1
        if self._reads == 2:  # after the first step (which may load compiled code): ramp in, watch for stalls
            self.thread.arm()
            self._armed = True
        self.thread.heartbeat()
        st = self.thread.state
        u_h = handle_to_rate(st.position, self.config)
        b = self.config.end_button
        return Command(u_h, b >= 0 and bool((st.buttons >> b) & 1))

    def render_force(self, force: np.ndarray) -> None:
        self.thread.set_force(force_to_device(force, self.config))

    def close(self) -> None:
        """Force off and release the device (idempotent; also the ``atexit`` hook)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.thread.stop()
        finally:
            try:
                self.driver.close()
            finally:
                sys.setswitchinterval(self._switch)
                atexit.unregister(self.close)

    # -- the live loop's side ----------------------------------------------------------------------

    def heartbeat(self) -> None:
        """The control loop is alive (it calls this while it waits for the wall clock)."""
        self.thread.heartbeat()

    def pause(self) -> None:
        """Ctrl-C: force zero at once, the stall watchdog sleeps."""
        self.thread.pause()

    def resume(self) -> None:
        self.thread.resume()

    def end_trial(self) -> None:
        """The trial ended normally: ramp the force out (``ramp_out_s``) before :meth:`close`."""
        if self._armed and self.thread.fault is None:
            self.thread.begin_ramp_out()
            time.sleep(self.config.ramp_out_s + 2.0 / self.driver.rate_hz)

    def timing(self) -> dict:
        """The device thread since the last call: rate, ticks, tick period (µs), the force it renders now."""
        periods = self.thread.take_periods()
        self._periods.extend(periods)
        med, p99, mx = _stats_us(periods)
        out = {"device_rate_hz": float(self.driver.rate_hz), "device_ticks": len(periods),
               "device_period_us_median": med, "device_period_us_p99": p99, "device_period_us_max": mx,
               "device_overruns_total": int(self.thread.overruns),
               "force_rendered_n": [float(f) for f in self.thread.rendered]}
        stats = getattr(self.driver, "stats", None)
        if callable(stats):
            out.update({f"device_{k}": v for k, v in stats().items()})
        return out

    def all_periods(self) -> np.ndarray:
        """Every tick period (s) collected by :meth:`timing` so far."""
        return np.asarray(self._periods)


def open_live_device(name: str, config: DeviceConfig | None = None, options: dict[str, str] | None = None, *,
                     connect_timeout_s: float = 5.0) -> LiveDevice:
    """The registered handle driver ``name`` with ``options``, opened and running (DeviceError if it cannot)."""
    from experiment.devices.registry import open_handle_driver

    return LiveDevice(open_handle_driver(name, options), config, connect_timeout_s=connect_timeout_s)
