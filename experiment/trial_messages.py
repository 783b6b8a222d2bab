"""The messages a trial writes to its log at each control step: the poses, the covariance, the operator's
command, the controller's state and diagnostics, /path and /scene at their own rates, the task events.

What each payload holds is defined by :mod:`experiment.log.format`; this module takes them from the trial
loop's state (:mod:`experiment.trial`), so the loop itself stays about stepping.
"""

from __future__ import annotations

import math

import numpy as np

from experiment.control.conditions import Condition
from experiment.control.controller import Controller
from experiment.log import format as lf
from experiment.log.writer import TrialWriter
from experiment.world.scenarios import PowerGridState


def scene_update(t_ns, protocol, scenario_state, ctrl, state, usr, arrow, full: bool) -> dict:
    """The /scene update: static things only when ``full``; the moving ones every time."""
    grey, green, red, blue = lf.color(0.5, 0.5, 0.5), lf.color(0.1, 0.7, 0.2), lf.color(0.85, 0.1, 0.1), lf.color(
        0.1, 0.3, 0.9)
    ents = []
    if full:
        ents.append(lf.scene_entity(t_ns, "markers", spheres=[
            lf.sphere(x, y, 0.12, lf.color(0, 0, 0)) for x, y in ctrl.config.sensor.markers]))
    if isinstance(scenario_state, PowerGridState):
        disp = scenario_state.display()
        cubes = []
        for i, (x, y) in enumerate(disp.positions):
            col = green if disp.activated[i] else (red if i == disp.next_index else grey)
            cubes.append(lf.cube(x, y, (0.3, 0.3, 0.02), col))
        ents.append(lf.scene_entity(t_ns, "switches", cubes=cubes))
    elif full or t_ns == 0:
        disp = scenario_state.display()
        ents.append(lf.scene_entity(t_ns, "tiles", cubes=[
            lf.cube(x, y, (0.45, 0.45, 0.01), red if v else lf.color(0.8, 0.8, 0.8, 0.6))
            for (x, y), v in zip(disp.tile_centres, disp.visited, strict=True)],
            metadata={"shown": "tiles visited by the estimated robot"}))
    q_hat, q = state.ekf.q, state.q_true
    ents.append(lf.scene_entity(t_ns, "path", lines=[lf.line(ctrl.path_samples(state.ctrl), blue, closed=True)]))
    ents.append(lf.scene_entity(t_ns, "estimated_robot", arrows=[lf.arrow(q_hat[0], q_hat[1], q_hat[2], 0.3, blue)],
                                metadata={"shown": "yes"}))
    ents.append(lf.scene_entity(t_ns, "true_robot", arrows=[
        lf.arrow(q[0], q[1], q[2], 0.3, lf.color(0.9, 0.5, 0.0, 0.6))], metadata={"shown": "no (hidden)"}))
    ents.append(lf.scene_entity(t_ns, "controlled_point", spheres=[lf.sphere(usr[0], usr[1], 0.1, green)]))
    if arrow is not None:
        size = float(np.hypot(*arrow))
        ents.append(lf.scene_entity(t_ns, "arrow", arrows=[
            lf.arrow(usr[0], usr[1], math.atan2(arrow[1], arrow[0]), size, green)]))
    return lf.scene_update(t_ns, *ents)


def _values(v) -> list:
    """The numbers of a vector as Python numbers: ``ndarray.tolist()`` (what ``float(v[i])`` gives, at once)."""
    return v.tolist() if isinstance(v, np.ndarray) else list(v)


def write_step(writer: TrialWriter, t_ns: int, state, ctrl: Controller, condition: Condition, lam: float,
                u_h: np.ndarray, device_name: str, shown_force: np.ndarray, ended: bool) -> None:
    """The per-step topics (poses, covariance, the operator's command, the controller's state)."""
    q, qh, o = _values(state.q_true), _values(state.ekf.q), state.last_output
    writer.write(lf.TOPIC_TRUTH_POSE, t_ns, lf.pose_in_frame(t_ns, q[0], q[1], q[2]))
    writer.write(lf.TOPIC_ESTIMATE_POSE, t_ns, lf.pose_in_frame(t_ns, qh[0], qh[1], qh[2]))
    writer.write(lf.TOPIC_COVARIANCE, t_ns, lf.covariance(state.ekf.P, lam))
    writer.write(lf.TOPIC_OPERATOR_COMMAND, t_ns, lf.operator_command(u_h, device_name, shown_force, ended))
    v, omega = _values(state.last_inputs)
    writer.write(lf.TOPIC_CONTROLLER_STATE, t_ns, lf.controller_state(
        s=state.ctrl.s, usr=o.usr, usr_desired=state.ctrl.usr_desired, feedback=o.feedback,
        feedback_mode=condition.feedback, schatten_norm=math.exp(o.log_schatten),
        v=v, omega=omega, loop_length=o.loop_length))
    if state.quality is not None:
        writer.write(lf.TOPIC_DIAGNOSTICS, t_ns, lf.diagnostics(state.quality, o.cap_task, o.cap_scale, o.substeps))


def write_events(writer: TrialWriter, t_ns: int, events) -> None:
    for ev in events:
        writer.write(lf.TOPIC_TASK_EVENTS, t_ns, lf.task_event(ev.kind, ev.index, ev.by, ev.x, ev.y))
        what = "switch" if ev.kind == "switch_activated" else "tile"
        writer.write(lf.TOPIC_EVENTS, t_ns, lf.log_message(
            t_ns, "INFO", f"{what} {ev.index} {ev.kind.split('_')[1]} by the {ev.by} robot", what))
    if events:
        writer.event_flush()


def record_step(loop, u_h: np.ndarray, shown_force: np.ndarray, ended: bool, events: list) -> None:
    """One step's messages of the trial loop ``loop`` (a :class:`experiment.trial._Loop` with a writer): the
    per-step topics, /path and /scene at their rates, the events, /live/timing when due."""
    w, k, r = loop.writer, loop.k, loop.rates
    t_ns = loop.t_ns
    write_step(w, t_ns, loop.state, loop.ctrl, loop.condition, loop.tally.lam[k - 1], u_h, loop.device.name,
               shown_force, ended)
    if k % r.path_every == 0:
        ctrl_state = loop.state.ctrl
        w.write(lf.TOPIC_PATH, t_ns, lf.path(ctrl_state.control_points, loop.ctrl.path_samples(ctrl_state)))
    if k % r.scene_every == 0 or events:
        w.write(lf.TOPIC_SCENE, t_ns, scene_update(t_ns, loop.protocol, loop.scen, loop.ctrl, loop.state, loop.usr,
                                                   loop.arrow, k % r.static_every == 0))
    write_events(w, t_ns, events)
    if loop.live is not None and loop.live.report_due(k):
        w.write(lf.TOPIC_LIVE_TIMING, t_ns, loop.live.report())
