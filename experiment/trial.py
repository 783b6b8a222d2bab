"""The trial loop: one participant (real or simulated), one scenario, one condition, one MCAP file.

A trial is a pure function of (protocol, condition, seed, operator input stream): the plant's noise
(actuation and sensor) comes from ``numpy.random.default_rng(seed)``; everything the operator does
comes through the input device. Replaying the logged ``/operator/command`` stream under the same
protocol, condition and seed reproduces every logged message bit for bit (wall-clock metadata aside).

One control step of dt (the protocol's control rate), simulated time t → t + dt:
1. the operator sees what a participant sees — the *estimated* robot, the path, the controlled point,
   the scenario's display (next switch; tiles shown visited), the arrow (CG-V) or the force on the hand
   (CG-H) computed at the previous step — and the device returns u_h (and whether the operator ends it);
2. :func:`experiment.world.plant.advance`: robot, sensor, EKF, controller (the control points move);
3. the scenario applies its rules to the real and the estimated robot's step segments (events);
4. the step's messages are written (the low-rate /path and /scene at their own rates; events flush);
5. the trial ends when the scenario is done (the fourth switch; the operator ending #2), or at the time
   limit.

With a paced (live) device the loop runs under :class:`experiment.live.LiveLoop`: it waits for the wall
clock before each step, logs its own timing on /live/timing, and Ctrl-C pauses it (force off, resume or
abort). A device fault or a stall (:class:`~experiment.devices.base.DeviceFaultError`, raised by the
device's ``read``) or an abort ends the trial early: /trial/outcome says ``ended_by`` "device_fault",
"stall" or "aborted" with the ``reason``, and the file is kept as ``.partial``. Unpaced trials log exactly
what they logged before live devices existed.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from experiment import build_id
from experiment import trial_messages as messages
from experiment.control.conditions import Condition, get_condition
from experiment.control.controller import Controller
from experiment.control.ekf import lambda_min_information
from experiment.devices.base import DeviceDataError, DeviceFaultError, InputDevice, TrialAborted
from experiment.live import LiveLoop
from experiment.log import format as lf
from experiment.log import metrics
from experiment.log.writer import TrialWriter
from experiment.operators.model import Observation, shown_task
from experiment.protocol import Protocol
from experiment.world.configure import controller_config, plant_config
from experiment.world.plant import advance, initial_state
from experiment.world.scenarios import make_state


@dataclass(frozen=True)
class TrialInfo:
    """Who and what: identifies a trial in its metadata (pseudonyms only, never names)."""

    pseudonym: str = "SIM"
    attempt: int = 1
    counterfactual_of: str = ""


@dataclass
class TrialResult:
    """The outcome (the /trial/outcome payload), the file written (if any), and run statistics."""

    outcome: dict
    path: Path | None
    steps: int
    wall_seconds: float
    lambda_series: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    timing: dict | None = None  # a paced trial's own timing (experiment.live.LiveLoop.summary)

    @property
    def realtime_factor(self) -> float:
        return self.outcome["duration_s"] / self.wall_seconds if self.wall_seconds > 0 else math.inf


@dataclass(frozen=True)
class _Shown:
    """How a condition shows the feedback f_usr of eq. (5) (the protocol's ``[feedback]``, taken once)."""

    mode: str
    arrow_scale: float
    force_gain: float
    force_max: float

    @classmethod
    def of(cls, protocol: Protocol, condition: Condition) -> _Shown:
        fb = protocol.feedback
        return cls(condition.feedback, fb.arrow_scale, fb.force_gain, fb.force_max)

    def render(self, feedback: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(arrow, force): ``feedback * arrow_scale``; ``feedback * force_gain`` scaled down to ``force_max``
        when longer (its length by ``np.hypot``, needed only when the squared length is near or above it)."""
        if self.mode == "arrow":
            return np.array((feedback[0] * self.arrow_scale, feedback[1] * self.arrow_scale)), None
        if self.mode == "force":
            fx, fy = float(feedback[0]) * self.force_gain, float(feedback[1]) * self.force_gain
            force = np.array((fx, fy))
            if fx * fx + fy * fy < self.force_max * self.force_max * (1.0 - 1e-9):
                return None, force  # surely within force_max
            size = float(np.hypot(fx, fy))
            if size > self.force_max:
                force = force * (self.force_max / size)
            return None, force
        return None, None


def rendered_feedback(protocol: Protocol, condition: Condition, feedback: np.ndarray) -> tuple[np.ndarray | None,
                                                                                            np.ndarray | None]:
    """(arrow, force) shown to the participant for the feedback f_usr (2,) of eq. (5) under ``condition``."""
    return _Shown.of(protocol, condition).render(feedback)


@dataclass
class _Tally:
    """The per-step columns behind the outcome's metrics (computed by :mod:`experiment.log.metrics`, the
    same functions that recompute them from the log): λ_min(P⁻¹) in an array (the log and the station read
    it per step), the true and estimated positions and u_h as rows (x, y, x̂, ŷ, u_x, u_y) until the end."""

    lam: np.ndarray
    lam_start: float = float("nan")  # λ_min(P⁻¹) of the prior: the outcome's value when no step was taken
    rows: list = field(default_factory=list)

    @classmethod
    def for_steps(cls, n: int, lam_start: float) -> _Tally:
        return cls(np.empty(n), lam_start)

    def add(self, k: int, state, u_h: np.ndarray) -> None:
        quality = state.quality  # λ_min(P⁻¹) of the step's estimate, when the plant has computed it
        self.lam[k - 1] = quality.lambda_min_info if quality is not None else lambda_min_information(state.ekf.P)
        q, e = state.q_true, state.ekf.q
        self.rows.append((q[0], q[1], e[0], e[1], u_h[0], u_h[1]))

    def metrics(self, k: int, dt: float) -> dict:
        """The outcome's estimation and motion metrics over the first ``k`` steps."""
        cols = np.array(self.rows[:k], dtype=float).reshape(-1, 6)
        true_xy, est_xy, u_h = cols[:, 0:2], cols[:, 2:4], cols[:, 4:6]
        return {
            "lambda_min_info_mean": float(self.lam[:k].mean()) if k else self.lam_start,
            "estimation_error_mean_m": metrics.mean_estimation_error(true_xy, est_xy) if k else 0.0,
            "path_length_m": metrics.path_length(true_xy),
            "operator_effort": metrics.operator_effort(u_h, np.full(k, dt)),
        }


def _outcome(protocol: Protocol, condition: Condition, scen, k: int, dt: float, tally: _Tally, ended_by: str,
             completion: float | None) -> dict:
    """The /trial/outcome payload (call after ``scen.finish()``)."""
    ct = protocol.time_limit if completion is None else float(completion)
    outcome = {
        "scenario": protocol.scenario,
        "condition": condition.name,
        "completed": ended_by in ("completed", "operator"),
        "ended_by": ended_by,
        "completion_time_s": ct,
        "time_limit_s": protocol.time_limit,
        "completion_time_normalized": min(ct / protocol.time_limit, 1.0),
        "duration_s": k * dt,
        **tally.metrics(k, dt),
    }
    outcome.update(scen.outcome())
    return outcome


def _end_device(device: InputDevice) -> None:
    """The trial ended normally: a live device ramps its force out (before it is closed)."""
    end = getattr(device, "end_trial", None)
    if callable(end):
        end()


def _mark_stopped(writer: TrialWriter | None, exc: BaseException, outcome: Callable[[str], dict], t_ns: int,
                  live: LiveLoop | None) -> None:
    """A trial stopped by a device fault, a stall or the experimenter: say so on /events and in the outcome
    (``ended_by`` the kind, ``reason`` the message), then keep the file as ``.partial``."""
    if writer is None:
        return
    kind = "aborted" if isinstance(exc, TrialAborted) else exc.kind
    try:
        writer.write(lf.TOPIC_EVENTS, t_ns, lf.log_message(t_ns, "ERROR", f"trial stopped ({kind}): {exc}", "trial"))
        if live is not None:
            writer.write(lf.TOPIC_LIVE_TIMING, t_ns, live.report())
        writer.write(lf.TOPIC_OUTCOME, t_ns, {**outcome(kind), "reason": str(exc)})
    finally:
        writer.abort(f"{kind}: {exc}")


def run_trial(
    protocol: Protocol,
    condition: Condition | str,
    seed: int,
    device: InputDevice,
    *,
    out: Path | None = None,
    info: TrialInfo = TrialInfo(),
    progress: Callable[[float, float], None] | None = None,
    wall_clock_start: str | None = None,
    fsync: bool = True,
    pause_prompt: Callable[[str], str] | None = None,
    station=None,
) -> TrialResult:
    """Run one trial; write it to ``out`` (an ``.mcap`` path, never overwritten) when given.

    A paced device runs under a :class:`~experiment.live.LiveLoop` (wall-clock pacing, /live/timing,
    Ctrl-C pauses and asks ``pause_prompt``). A device fault, a stall or an abort by the experimenter ends
    the trial with its file kept as ``.partial`` and marked (see :func:`_mark_stopped`); the exception
    (:class:`~experiment.devices.base.DeviceFaultError`, :class:`~experiment.devices.base.TrialAborted`) is
    raised on.
    """
    try:
        condition = get_condition(condition) if isinstance(condition, str) else condition
        writer = _open_writer(protocol, condition, seed, device, out, info, wall_clock_start, fsync)
        return _drive(_Loop(protocol, condition, seed, device, writer, station, pause_prompt), progress)
    finally:
        device.close()  # force off, whatever happened (closing twice is harmless)


@dataclass(frozen=True)
class _Rates:
    """How often the low-rate topics are written, in control steps."""

    n_max: int
    path_every: int
    scene_every: int
    static_every: int  # markers and tiles in full (for late joiners)

    @classmethod
    def of(cls, protocol: Protocol, dt: float) -> _Rates:
        scene_every = max(1, int(round(1.0 / (protocol.recording.scene_hz * dt))))
        return cls(int(round(protocol.time_limit / dt)), max(1, int(round(1.0 / (protocol.recording.path_hz * dt)))),
                   scene_every, max(scene_every, int(round(10.0 / dt))))


def _open_writer(protocol: Protocol, condition: Condition, seed: int, device: InputDevice, out: Path | None,
                 info: TrialInfo, wall_clock_start: str | None, fsync: bool) -> TrialWriter | None:
    if out is None:
        return None
    md = lf.trial_metadata(
        pseudonym=info.pseudonym, scenario=protocol.scenario, condition=condition.name, seed=int(seed),
        attempt=info.attempt, operator=device.name, protocol_toml=protocol.text,
        software_version=build_id(), time_limit_s=protocol.time_limit, wall_clock_start=wall_clock_start,
        counterfactual_of=info.counterfactual_of,
    )
    return TrialWriter(Path(out), md, fsync=fsync)


class _Loop:
    """One trial's state between steps: the controller and the world, the scenario, the log, the tally."""

    def __init__(self, protocol: Protocol, condition: Condition, seed: int, device: InputDevice,
                 writer: TrialWriter | None, station, pause_prompt) -> None:
        self.protocol, self.condition, self.device, self.writer, self.station = (
            protocol, condition, device, writer, station)
        self.ctrl = Controller(controller_config(protocol))
        self.plant = plant_config(protocol)
        self.dt = self.plant.dt
        self.rng = np.random.default_rng(int(seed))
        self.state = initial_state(self.ctrl, self.plant)
        self.scen = make_state(protocol)
        self.rates = _Rates.of(protocol, self.dt)
        self.time_limit = float(protocol.time_limit)
        self._display, self._shown_task = None, shown_task(None)  # the last display and its observed part
        # the outputs before the first step (dt = 0: nothing moves) give the first observation
        _, out0 = self.ctrl.step(self.state.ctrl, self.state.ekf.q, self.state.ekf.P, np.zeros(2), 0.0, condition)
        self.usr = out0.usr
        self.shown = _Shown.of(protocol, condition)
        self.arrow, self.force = self.shown.render(out0.feedback)
        self.tally = _Tally.for_steps(self.rates.n_max, lambda_min_information(self.state.ekf.P))
        checkpoint = station.checkpoint if station is not None else None
        self.live = LiveLoop(self.dt, device, prompt=pause_prompt, checkpoint=checkpoint) if device.paced else None
        self.k = 0
        self.ended_by, self.completion = "time_limit", None

    @property
    def t_ns(self) -> int:
        return int(round(self.state.t * 1e9))

    def write_start(self) -> None:
        w, protocol = self.writer, self.protocol
        if w is None:
            return
        w.write(lf.TOPIC_TASK_EVENTS, 0, lf.task_event("trial_started", by=""))
        w.write(lf.TOPIC_EVENTS, 0, lf.log_message(0, "INFO", f"trial started: {protocol.scenario}, "
                                                   f"condition {self.condition.name}", "trial"))
        w.write(lf.TOPIC_SCENE, 0, messages.scene_update(0, protocol, self.scen, self.ctrl, self.state, self.usr,
                                                         self.arrow, True))

    def observe(self) -> Observation:
        """What the participant sees now (and the station's pages, when there is one); the display's part is
        taken again only when the display changed."""
        s = self.state
        display = self.scen.display()
        if display is not self._display:
            self._display, self._shown_task = display, shown_task(display)
        obs = Observation.build(s.t, self.dt, s.ekf.q.copy(), self.usr, self.ctrl.path_samples(s.ctrl), display,
                                self.arrow, self.force, self.time_limit - s.t, shown=self._shown_task)
        if self.station is not None:
            lam = self.tally.lam[self.k - 1] if self.k else self.tally.lam_start
            self.station.publish(obs, true_pose=s.q_true, lambda_min=lam,
                                 real_tiles=getattr(self.scen, "visited_real", None))
        return obs

    def read(self, obs: Observation):
        cmd = self.device.read(obs)
        u_h = np.asarray(cmd.u_h, dtype=float)
        if u_h.shape != (2,) or not (math.isfinite(u_h[0]) and math.isfinite(u_h[1])):
            raise DeviceDataError(f"device {self.device.name!r} gave the command u_h = {u_h.tolist()!r} at t = "
                                  f"{self.state.t:.3f} s: expected two finite numbers (m/s)", device=self.device.name)
        return cmd, u_h

    def advance(self, u_h: np.ndarray) -> list:
        """One control step (eq. (6) for the robot, the EKF, the controller); the scenario's events."""
        s = self.state
        true_prev, est_prev = s.q_true.tolist(), s.ekf.q.tolist()  # (x, y, θ) as floats, before the step
        advance(self.ctrl, self.plant, s, u_h, self.condition, self.rng)
        self.k += 1
        o = s.last_output
        self.usr = o.usr
        self.arrow, self.force = self.shown.render(o.feedback)
        if self.force is not None:
            self.device.render_force(self.force)
        if self.live is not None:
            self.live.after_step()
        events = self.scen.step_xy(s.t, true_prev, s.q_true.tolist(), est_prev, s.ekf.q.tolist())
        self.tally.add(self.k, s, u_h)
        return events

    def record(self, u_h: np.ndarray, shown_force: np.ndarray | None, ended: bool, events: list) -> None:
        """The step's messages (``shown_force``: the force on the hand during the step, None for none)."""
        if self.writer is not None:
            messages.record_step(self, u_h, np.zeros(2) if shown_force is None else shown_force, ended, events)

    def done(self, ended: bool) -> bool:
        """True when the scenario is done (the switches) or the operator ended a scenario that allows it."""
        if self.scen.completed:
            self.ended_by, self.completion = "completed", self.scen.completion_time
            return True
        if ended and self.scen.operator_may_end:
            self.scen.end(self.state.t)
            self.ended_by, self.completion = "operator", self.state.t
            if self.writer is not None:
                self.writer.write(lf.TOPIC_TASK_EVENTS, self.t_ns, lf.task_event("operator_ended", by="operator"))
            return True
        return False

    def run_steps(self, progress: Callable[[float, float], None] | None) -> None:
        limit = self.protocol.time_limit
        while self.k < self.rates.n_max:
            if self.live is not None:
                self.live.before_step(self.k, self.state.t)
            cmd, u_h = self.read(self.observe())
            shown_force = self.force
            events = self.advance(u_h)
            self.record(u_h, shown_force, cmd.ended, events)
            if progress is not None and self.k % 200 == 0:
                progress(self.state.t, limit)
            if self.done(cmd.ended):
                break

    def outcome(self, ended_by: str, completion: float | None) -> dict:
        self.scen.finish()
        return _outcome(self.protocol, self.condition, self.scen, self.k, self.dt, self.tally, ended_by, completion)

    def finish(self) -> tuple[dict, Path | None]:
        """The trial ended normally: the closing messages, the file closed (renamed from .partial)."""
        w = self.writer
        t_ns = int(round(self.k * self.dt * 1e9))
        if self.ended_by == "time_limit" and w is not None:
            w.write(lf.TOPIC_TASK_EVENTS, t_ns, lf.task_event("time_limit", by=""))
        outcome = self.outcome(self.ended_by, self.completion)
        if w is None:
            return outcome, None
        if self.live is not None:
            w.write(lf.TOPIC_LIVE_TIMING, t_ns, self.live.report())
        w.write(lf.TOPIC_OUTCOME, t_ns, outcome)
        w.write(lf.TOPIC_EVENTS, t_ns, lf.log_message(t_ns, "INFO", f"trial ended: {self.ended_by}", "trial"))
        return outcome, w.close()


def _drive(loop: _Loop, progress: Callable[[float, float], None] | None) -> TrialResult:
    """Run the loop to its end and close its file; a stopped trial is marked (:func:`_mark_stopped`)."""
    writer, device = loop.writer, loop.device
    wall0 = time.perf_counter()
    try:
        with loop.live if loop.live is not None else contextlib.nullcontext():
            loop.write_start()
            loop.run_steps(progress)
            _end_device(device)
        outcome, final = loop.finish()
    except (DeviceFaultError, TrialAborted) as exc:
        _mark_stopped(writer, exc, lambda kind: loop.outcome(kind, None), int(round(loop.k * loop.dt * 1e9)),
                      loop.live)
        raise
    except BaseException as exc:
        if writer is not None:
            writer.abort(f"{type(exc).__name__}: {exc}")
        raise
    timing = loop.live.summary() if loop.live is not None else None
    return TrialResult(outcome, final, loop.k, time.perf_counter() - wall0, loop.tally.lam[:loop.k].copy(), timing)
