"""The device thread and its watchdog: a handle driver run at its own rate, apart from the control loop.

Every tick (1 kHz for the Omega.6) the thread reads the handle, keeps the newest good reading for the
control loop, and renders the newest force the control loop asked for — clamped to the safe limit,
ramped in after :meth:`DeviceThread.arm` and out after :meth:`DeviceThread.begin_ramp_out`. The watchdog
is part of the same tick, so it runs as long as the thread does:

* a **stall** — the control loop has not been heard from (:meth:`DeviceThread.heartbeat`: at each
  step, and every 10 ms while it waits for the wall clock) for ``stall_timeout_s`` — or
* a **device fault** — the driver raised, returned a reading that is not a number or is outside its
  workspace, or has returned nothing new for ``silence_timeout_s``

latches :attr:`DeviceThread.fault` and renders zero force from that tick on (so within one tick of the
timeout). The control loop sees the fault at its next step and ends the trial. Whatever happens, the
thread's last act is a zero force.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable

from experiment.devices.base import DeviceFaultError, FaultKind, HandleDriver, HandleState
from experiment.devices.mapping import clamp_force, outside_workspace, ramp

ZERO = (0.0, 0.0, 0.0)


def state_problem(state: HandleState, workspace: tuple[float, float, float]) -> str | None:
    """What is wrong with a handle reading (None: nothing)."""
    p = state.position
    if len(p) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) for v in p):
        return f"reported the handle at {list(p)!r} m: not three finite numbers"
    if outside_workspace(p, workspace):
        box = ", ".join(f"±{h:.3f}" for h in workspace)
        return f"reported the handle at [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}] m: outside its workspace ({box} m)"
    return None


REALTIME_PRIORITY = 10
"""SCHED_FIFO priority the device thread asks for (Linux; granted to root or with CAP_SYS_NICE / an
rtprio limit, as haptics labs usually set up): the thread then runs on time even on a busy machine. It
sleeps between ticks, so it takes a few per cent of one core."""


def _realtime_priority() -> bool:
    """Ask for real-time scheduling for the calling thread; False when not allowed (it then runs as is)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (AttributeError, OSError):
        return False
    return True


class DeviceThread:
    """Runs ``driver`` at ``driver.rate_hz`` in a daemon thread (module docstring)."""

    def __init__(self, driver: HandleDriver, *, limit_n: float, ramp_in_s: float, ramp_out_s: float,
                 stall_timeout_s: float, silence_timeout_s: float, clock: Callable[[], float] = time.monotonic):
        self.driver = driver
        self.limit_n = float(limit_n)
        self.ramp_in_s, self.ramp_out_s = float(ramp_in_s), float(ramp_out_s)
        self.stall_timeout_s, self.silence_timeout_s = float(stall_timeout_s), float(silence_timeout_s)
        self.clock = clock
        self.state: HandleState | None = None
        self.fault: DeviceFaultError | None = None
        self.fault_beat: float | None = None  # the last heartbeat before a stall (when the stall began)
        self.zeroed_at: float | None = None  # clock time of the first zero force after the fault
        self.rendered = ZERO
        self.ticks = 0
        self.overruns = 0
        self.realtime = False  # whether the thread got real-time scheduling
        self._target = ZERO
        self._fresh_at: float | None = None
        self._beat: float | None = None
        self._ramp_in_at: float | None = None
        self._ramp_out_at: float | None = None
        self._level_out = 0.0
        self._paused = False
        self._periods: list[float] = []
        self._got_state = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"navstudy-device-{driver.name}", daemon=True)

    # -- the control loop's side -----------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def wait_for_state(self, timeout_s: float) -> bool:
        """Wait until the first good reading (or a fault); True if a reading came."""
        self._got_state.wait(timeout_s)
        return self.state is not None

    def arm(self) -> None:
        """The trial starts: the force ramps in, the stall watchdog is armed."""
        now = self.clock()
        self._beat = now
        self._ramp_in_at = now

    def heartbeat(self) -> None:
        """The control loop is alive (called once per control step; counts from :meth:`arm` on)."""
        if self._ramp_in_at is not None:
            self._beat = self.clock()

    def set_force(self, force: tuple[float, float, float]) -> None:
        """The newest force the controller wants, N, device frame (clamped and ramped by the thread)."""
        if not all(math.isfinite(f) for f in force):
            self._trip("device_fault", f"the controller asked device {self.driver.name!r} for the force "
                                       f"{list(force)!r} N: not finite (zero rendered)")
        self._target = tuple(float(f) for f in force)

    def pause(self) -> None:
        """Force zero at once; the stall watchdog sleeps until :meth:`resume`."""
        self._paused = True

    def resume(self) -> None:
        now = self.clock()
        self._beat = now
        self._ramp_in_at = now
        self._paused = False

    def begin_ramp_out(self) -> None:
        """The trial ended: ramp the force out from where it is; the stall watchdog is off from now."""
        now = self.clock()
        self._level_out = self._level(now)
        self._ramp_out_at = now

    def take_periods(self) -> list[float]:
        """The tick periods (s) since the last call."""
        out, self._periods = self._periods, []
        return out

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the thread (its last act is a zero force) and wait for it."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    # -- the thread ------------------------------------------------------------------------------

    def _level(self, now: float) -> float:
        if self.fault is not None or self._paused or self._ramp_in_at is None:
            return 0.0
        level = ramp((now - self._ramp_in_at) / self.ramp_in_s) if self.ramp_in_s > 0 else 1.0
        if self._ramp_out_at is not None:
            x = (now - self._ramp_out_at) / self.ramp_out_s if self.ramp_out_s > 0 else 1.0
            level = min(level, self._level_out * (1.0 - ramp(x)))
        return level

    def _trip(self, kind: FaultKind, message: str) -> None:
        if self.fault is None:
            self.fault_beat = self._beat
            self.fault = DeviceFaultError(message, kind=kind, device=self.driver.name)

    def _read(self, now: float) -> None:
        name = self.driver.name
        try:
            st = self.driver.read()
        except Exception as exc:  # the driver's error, whatever it is, is a device fault
            self._trip("device_fault", f"device {name!r} could not be read: {exc}")
            return
        if st is not None:
            problem = state_problem(st, self.driver.workspace)
            if problem is not None:
                self._trip("device_fault", f"device {name!r} {problem}")
                return
            self.state, self._fresh_at = st, now
            self._got_state.set()
        elif self._fresh_at is not None and now - self._fresh_at > self.silence_timeout_s:
            self._trip("device_fault", f"device {name!r} went silent: nothing for {(now - self._fresh_at) * 1e3:.0f} "
                                       f"ms (limit {self.silence_timeout_s * 1e3:.0f} ms)")

    def _tick(self, now: float) -> None:
        self._read(now)
        beat = self._beat
        if beat is not None and not self._paused and self._ramp_out_at is None and now - beat > self.stall_timeout_s:
            self._trip("stall", f"the control loop stalled: device {self.driver.name!r} heard nothing from it for "
                                f"{(now - beat) * 1e3:.0f} ms (limit {self.stall_timeout_s * 1e3:.0f} ms)")
        level = self._level(now)
        if level > 0.0:
            t = self._target
            force = clamp_force((t[0] * level, t[1] * level, t[2] * level), self.limit_n)
        else:
            force = ZERO
        try:
            self.driver.render(force)
        except Exception as exc:
            self._trip("device_fault", f"device {self.driver.name!r} could not render a force: {exc}")
            force = ZERO
            self._zero()
        self.rendered = force
        if self.fault is not None and self.zeroed_at is None:
            self.zeroed_at = self.clock()

    def _zero(self) -> None:
        try:
            self.driver.render(ZERO)
            self.rendered = ZERO
        except Exception:  # the driver's close() switches forces off as well
            pass

    def _run(self) -> None:
        self.realtime = _realtime_priority()
        period = 1.0 / float(self.driver.rate_hz)
        due = self.clock()
        last = None
        try:
            while not self._stop.is_set():
                now = self.clock()
                if last is not None:
                    self._periods.append(now - last)
                last = now
                self.ticks += 1
                self._tick(now)
                if self.fault is not None:
                    self._got_state.set()  # nobody waits for a reading that will not come
                due += period
                delay = due - self.clock()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -period:  # fell a whole tick behind: start counting again from now
                    self.overruns += 1
                    due = self.clock()
        except BaseException as exc:  # noqa: BLE001 - whatever stops the thread, the force goes to zero
            self._trip("device_fault", f"the device thread of {self.driver.name!r} failed: {type(exc).__name__}: {exc}")
        finally:
            self._zero()
