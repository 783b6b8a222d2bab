"""The live loop: a trial paced to the wall clock, timing itself, paused by Ctrl-C.

:class:`LiveLoop` is what :func:`experiment.trial.run_trial` adds for a paced device. Before control
step k it waits until ``wall0 + k·dt`` (``wall0`` the wall time of the first step); a step that starts
more than one period late is an *overrun* and the schedule is re-based (simulated time never jumps).
It measures, per step, the *latency* (step start → the force handed to the device) and the *jitter*
(|time between two step starts − dt|), and reports them with the device thread's tick period once a
second of simulated time on ``/live/timing`` (:data:`experiment.log.format.TOPIC_LIVE_TIMING`).

Ctrl-C during a trial does not kill it: the force goes to zero at once, the loop stops stepping and
asks "[r]esume or [a]bort?" (a second Ctrl-C, or end of input, is abort). Resume ramps the force in again
and re-bases the schedule (the pause is not counted as jitter); abort raises
:class:`~experiment.devices.base.TrialAborted`, the trial loop marks the file and keeps it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable

import numpy as np

from experiment.devices.base import TrialAborted

Prompt = Callable[[str], str]
HEARTBEAT_S = 0.01
"""While it waits for the wall clock the loop tells the device's watchdog it is alive this often, so a
stall is the loop not running (a slow step, the process not scheduled), not the wait between steps."""


LOOP_PRIORITY = 5
"""SCHED_FIFO priority of the paced loop's thread during a live trial (below the device thread's), where
the system allows it (Linux, root or CAP_SYS_NICE / an rtprio limit): its steps then start on time on a
busy machine. It sleeps between steps (a step takes about 1 ms of the 50)."""


def _raise_priority() -> tuple[int, int] | None:
    """Real-time scheduling for the calling thread; returns the old (policy, priority), None if not allowed."""
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(LOOP_PRIORITY))
    except (AttributeError, OSError):
        return None
    return old


def _restore_priority(old: tuple[int, int] | None) -> None:
    if old is not None:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, old[0], os.sched_param(old[1]))


def _ms(samples: list[float]) -> tuple[float, float, float]:
    if not samples:
        return 0.0, 0.0, 0.0
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


class LiveLoop:
    """Paces a trial loop of step ``dt`` to the wall clock for ``device`` (module docstring)."""

    def __init__(self, dt: float, device, *, prompt: Prompt | None = None,
                 clock: Callable[[], float] = time.perf_counter, report_every_s: float = 1.0,
                 checkpoint: Callable[[Callable[[], None] | None], float] | None = None):
        self.dt = float(dt)
        self.device = device
        # the station's pause/abort (experiment.station TrialLink.checkpoint): blocks while paused, returns
        # the seconds spent paused, raises TrialAborted on abort
        self.checkpoint = checkpoint
        self.prompt = prompt or input
        self.clock = clock
        self.every = max(1, int(round(report_every_s / self.dt)))
        self.latency: list[float] = []
        self.jitter: list[float] = []
        self.overruns = 0
        self.paused_s = 0.0
        self._mark = (0, 0, 0)  # (latency, jitter, overruns) counts at the last report
        self._wall0: float | None = None
        self._first: float | None = None
        self._last_start: float | None = None
        self._step_start = 0.0
        self._interrupted = threading.Event()
        self._old_handler = None
        self._old_policy: tuple[int, int] | None = None

    # -- Ctrl-C ------------------------------------------------------------------------------------

    def __enter__(self) -> LiveLoop:
        if threading.current_thread() is threading.main_thread():
            self._old_handler = signal.signal(signal.SIGINT, self._on_sigint)
        self._old_policy = _raise_priority()
        return self

    def __exit__(self, *exc) -> None:
        if self._old_handler is not None:
            signal.signal(signal.SIGINT, self._old_handler)
            self._old_handler = None
        _restore_priority(self._old_policy)

    def _on_sigint(self, signum, frame) -> None:
        pause = getattr(self.device, "pause", None)
        if callable(pause):
            pause()  # force zero from the device thread's next tick, before anything else
        self._interrupted.set()

    def _ask(self, t: float) -> str:
        question = (f"\npaused at t = {t:.1f} s (the force is off): [r]esume or [a]bort the trial? ")
        saved = signal.signal(signal.SIGINT, signal.default_int_handler) if self._old_handler is not None else None
        try:
            while True:
                try:
                    answer = self.prompt(question).strip().lower()
                except (EOFError, KeyboardInterrupt):
                    return "abort"
                if answer in ("r", "resume"):
                    return "resume"
                if answer in ("a", "abort"):
                    return "abort"
        finally:
            if saved is not None:
                signal.signal(signal.SIGINT, saved)

    def _pause(self, t: float) -> None:
        self._interrupted.clear()
        began = self.clock()
        if self._ask(t) == "abort":
            raise TrialAborted(f"the experimenter aborted the trial at t = {t:.3f} s (Ctrl-C, then abort)")
        self._resumed(self.clock() - began)

    def _resumed(self, seconds: float) -> None:
        resume = getattr(self.device, "resume", None)
        if callable(resume):
            resume()
        self.paused_s += seconds
        self._wall0 = self._last_start = None  # re-base: the pause is neither lateness nor jitter

    # -- pacing ------------------------------------------------------------------------------------

    def before_step(self, k: int, t: float) -> None:
        """Wait for step ``k`` (``k`` steps done, simulated time ``t``); pause if Ctrl-C was pressed."""
        if self._interrupted.is_set():
            self._pause(t)
        if self.checkpoint is not None:
            paused = self.checkpoint(getattr(self.device, "pause", None))
            if paused > 0:
                self._resumed(paused)
        now = self.clock()
        if self._wall0 is None:
            self._wall0 = now - k * self.dt
        if self._first is None:
            self._first = now
        lag = self._wall0 + k * self.dt - now
        if lag > 0:
            self._sleep(lag)
            now = self.clock()
        elif -lag > self.dt:  # more than a period behind: count it, and keep time from here
            self.overruns += 1
            self._wall0 = now - k * self.dt
        if self._last_start is not None:
            self.jitter.append(abs(now - self._last_start - self.dt))
        self._last_start = self._step_start = now
        if self._interrupted.is_set():  # Ctrl-C while waiting: before this step, not after it
            self._pause(t)
            self.before_step(k, t)

    def _sleep(self, seconds: float) -> None:
        """Sleep, telling the device's watchdog every 10 ms that the loop is alive (only waiting)."""
        end = self.clock() + seconds
        while True:
            left = end - self.clock()
            if left <= 0:
                return
            time.sleep(min(left, HEARTBEAT_S))
            self._beat()

    def _beat(self) -> None:
        beat = getattr(self.device, "heartbeat", None)
        if callable(beat):
            beat()

    def after_step(self) -> None:
        """The step's force is with the device: its latency is measured."""
        self.latency.append(self.clock() - self._step_start)
        self._beat()

    def report_due(self, k: int) -> bool:
        return k % self.every == 0

    def report(self) -> dict:
        """The /live/timing payload for the steps since the last report (and the device thread's ticks)."""
        n_lat, n_jit, n_over = self._mark
        lat = _ms(self.latency[n_lat:])
        jit = _ms(self.jitter[n_jit:])
        self._mark = (len(self.latency), len(self.jitter), self.overruns)
        out = {
            "wall_time_s": (self.clock() - self._first) if self._first is not None else 0.0,
            "steps": len(self.latency) - n_lat,
            "step_latency_ms_median": lat[0], "step_latency_ms_p99": lat[1], "step_latency_ms_max": lat[2],
            "jitter_ms_median": jit[0], "jitter_ms_p99": jit[1], "jitter_ms_max": jit[2],
            "overruns": self.overruns - n_over, "overruns_total": self.overruns, "paused_s_total": self.paused_s,
        }
        timing = getattr(self.device, "timing", None)
        device = timing() if callable(timing) else {}
        out.update({"device_rate_hz": 0.0, "device_ticks": 0, "device_period_us_median": 0.0,
                    "device_period_us_p99": 0.0, "device_period_us_max": 0.0, "force_rendered_n": [0.0, 0.0, 0.0],
                    **device})
        return out

    def summary(self) -> dict:
        """The whole trial: jitter and latency percentiles (ms), overruns; the device thread's periods (µs)."""
        lat, jit = _ms(self.latency), _ms(self.jitter)
        out = {"steps": len(self.latency), "step_latency_ms_median": lat[0], "step_latency_ms_p99": lat[1],
               "jitter_ms_median": jit[0], "jitter_ms_p99": jit[1], "jitter_ms_max": jit[2],
               "overruns": self.overruns}
        periods = getattr(self.device, "all_periods", None)
        if callable(periods):
            p = periods() * 1e6
            if p.size:
                out.update(device_period_us_median=float(np.median(p)), device_period_us_p99=float(
                    np.percentile(p, 99)), device_period_us_max=float(p.max()), device_ticks=int(p.size))
        return out


def timing_summary(payloads: list[dict]) -> dict | None:
    """A live trial's ``/live/timing`` messages in one (the worst window's p99s, the maxima, the totals);
    None for a trial that has none (an unpaced one)."""
    if not payloads:
        return None
    windows = [p for p in payloads if p.get("steps", 0) > 0] or payloads
    ticks = [p for p in payloads if p.get("device_ticks", 0) > 0]
    last = payloads[-1]
    out = {
        "wall_time_s": last.get("wall_time_s", 0.0),
        "step_latency_ms_p99_worst": max(p.get("step_latency_ms_p99", 0.0) for p in windows),
        "step_latency_ms_max": max(p.get("step_latency_ms_max", 0.0) for p in windows),
        "jitter_ms_p99_worst": max(p.get("jitter_ms_p99", 0.0) for p in windows),
        "jitter_ms_max": max(p.get("jitter_ms_max", 0.0) for p in windows),
        "overruns_total": last.get("overruns_total", 0),
        "paused_s_total": last.get("paused_s_total", 0.0),
        "device_rate_hz": last.get("device_rate_hz", 0.0),
    }
    if ticks:
        out["device_period_us_p99_worst"] = max(p["device_period_us_p99"] for p in ticks)
        out["device_period_us_max"] = max(p["device_period_us_max"] for p in ticks)
    counters = {k: v for k, v in last.items() if k.startswith("device_") and k not in out and "period" not in k
                and k not in ("device_ticks",)}
    return {**out, **counters}


def format_timing(summary: dict) -> list[str]:
    """The lines ``navstudy inspect`` shows for :func:`timing_summary`."""
    s = summary
    lines = [f"paced to the wall clock: {s['wall_time_s']:.1f} s of wall time, {s['overruns_total']} overrun(s), "
             f"paused {s['paused_s_total']:.1f} s",
             f"step latency p99 ≤ {s['step_latency_ms_p99_worst']:.2f} ms (max {s['step_latency_ms_max']:.2f} ms), "
             f"jitter p99 ≤ {s['jitter_ms_p99_worst']:.2f} ms (max {s['jitter_ms_max']:.2f} ms)"]
    if "device_period_us_p99_worst" in s:
        lines.append(f"device thread {s['device_rate_hz']:.0f} Hz: period p99 ≤ {s['device_period_us_p99_worst']:.0f}"
                     f" µs (max {s['device_period_us_max']:.0f} µs)")
    extra = {k[len("device_"):]: v for k, v in s.items() if k.startswith("device_") and k != "device_rate_hz"
             and "period" not in k}
    if extra:
        lines.append("device: " + ", ".join(f"{k} {v}" for k, v in extra.items()))
    return lines
