"""A simulated trial paced to the wall clock, driving the station's pages — to look at them, and for tests.

:func:`run_paced_trial` steps the same parts the trial loop (:mod:`experiment.trial`) steps — controller,
plant, scenario rules — in step with the wall clock, and calls the station's hook each step exactly as
the live loop must (:class:`experiment.station.station.TrialLink`). It writes no log: it is a viewer's
loop, not a trial of the study (trials are run and logged by :func:`experiment.trial.run_trial` and the
live loop of :mod:`experiment.devices`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from experiment.control.conditions import get_condition
from experiment.control.controller import Controller
from experiment.control.ekf import lambda_min_information
from experiment.devices import InputDevice
from experiment.operators.model import Observation
from experiment.protocol import Protocol
from experiment.station.station import Station, TrialLink
from experiment.station.views import TrialHeader
from experiment.trial import rendered_feedback
from experiment.world.configure import controller_config, plant_config
from experiment.world.plant import advance, initial_state
from experiment.world.scenarios import MonitoringState, make_state


@dataclass(frozen=True)
class PacedResult:
    """How a paced trial went: simulated seconds, steps, why it ended, and the u_h it was given."""

    duration: float
    steps: int
    ended_by: str  # "completed" | "operator" | "time_limit"
    commands: np.ndarray  # (steps, 2) u_h per step


def run_paced_trial(link: TrialLink, protocol: Protocol, condition: str, seed: int, device: InputDevice,
                    *, max_steps: int | None = None) -> PacedResult:
    """One trial of ``protocol`` under ``condition`` in real time, the pages following it (module docstring).
    The pacing shifts by the time spent paused; an abort raises TrialAbortedError."""
    cond = get_condition(condition)
    ctrl = Controller(controller_config(protocol))
    plant, dt = plant_config(protocol), protocol.dt
    rng = np.random.default_rng(int(seed))
    state = initial_state(ctrl, plant)
    scen = make_state(protocol)
    _, out0 = ctrl.step(state.ctrl, state.ekf.q, state.ekf.P, np.zeros(2), 0.0, cond)
    usr = out0.usr
    arrow, force = rendered_feedback(protocol, cond, out0.feedback)
    lam = lambda_min_information(state.ekf.P)
    n_max = int(round(protocol.time_limit / dt)) if max_steps is None else int(max_steps)
    commands = np.zeros((n_max, 2))
    ended_by, k = "time_limit", 0
    wall0 = time.perf_counter()
    try:
        while k < n_max:
            wall0 += link.checkpoint(on_pause=lambda: device.render_force(np.zeros(2)))
            lag = wall0 + k * dt - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
            elif -lag > dt:  # more than a step late (the first step compiles the controller): keep time from here
                wall0 = time.perf_counter() - k * dt
            obs = Observation.build(state.t, dt, state.ekf.q.copy(), usr, ctrl.path_samples(state.ctrl),
                                    scen.display(), arrow, force)
            real = scen.visited_real.copy() if isinstance(scen, MonitoringState) else None
            link.publish(obs, true_pose=state.q_true.copy(), lambda_min=lam, real_tiles=real)
            cmd = device.read(obs)
            commands[k] = cmd.u_h
            true_prev, est_prev = state.q_true.copy(), state.ekf.q.copy()
            advance(ctrl, plant, state, np.asarray(cmd.u_h, dtype=float), cond, rng)
            k += 1
            usr = state.last_output.usr
            arrow, force = rendered_feedback(protocol, cond, state.last_output.feedback)
            if force is not None:
                device.render_force(force)
            lam = lambda_min_information(state.ekf.P)
            scen.step(state.t, true_prev[:2], state.q_true[:2], est_prev[:2], state.ekf.q[:2])
            if scen.completed:
                ended_by = "completed"
                break
            if cmd.ended and scen.operator_may_end:
                ended_by = "operator"
                break
    finally:
        device.close()
    return PacedResult(k * dt, k, ended_by, commands[:k].copy())


@dataclass(frozen=True)
class DemoTrial:
    """One trial of the demo session and what the participant is told before it."""

    protocol: Protocol
    condition: str
    seed: int
    title: str  # the scenario's title
    scenario_text: str  # shown before the scenario's first trial
    condition_text: str  # shown before this trial
    plan: str = ""  # for the experimenter, e.g. "DEMO · scenario 1 of 1 · trial 2 of 4"


def run_demo_session(station: Station, trials: Sequence[DemoTrial], make_device, *, break_s: float = 5.0,
                     input_hint: str = "", max_steps: int | None = None) -> list[PacedResult]:
    """Instructions, the trials (started from the experimenter's page), breaks between them.
    ``make_device(trial)`` gives each trial's input device."""
    ui = station.ui(input_hint)
    shown, results = None, []
    for i, tr in enumerate(trials):
        if tr.title != shown:
            ui.instructions(tr.title, tr.scenario_text)
            shown = tr.title
        same = [t for t in trials if t.title == tr.title]
        pos = same.index(tr) + 1
        ui.instructions(f"{tr.title} — trial {pos} of {len(same)}", tr.condition_text)
        ui.wait_for_experimenter(f"{tr.plan or tr.title} ({tr.condition}) — press Start to begin the trial")
        with station.trial(TrialHeader.from_protocol(tr.protocol, tr.condition, tr.plan)) as link:
            res = run_paced_trial(link, tr.protocol, tr.condition, tr.seed, make_device(tr), max_steps=max_steps)
        results.append(res)
        ui.progress(i + 1, len(trials), f"{tr.condition}: {res.ended_by} after {res.duration:.1f} s")
        if i + 1 < len(trials):
            ui.break_screen(break_s, "rest before the next trial")
    return results
