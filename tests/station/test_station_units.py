"""The station without a browser: the views' contents, the input mapping, the hub, the session flow."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from stationkit import Background, wait_until

from experiment.control.conditions import CONDITIONS, get_condition
from experiment.devices.base import TrialAborted
from experiment.devices.mapping import DeviceConfig, axis_matrix, handle_to_rate
from experiment.operators.model import Observation
from experiment.protocol import load_protocol
from experiment.station.device import InputState, WebDevice
from experiment.station.flow import SessionFlow, StationClosedError
from experiment.station.hub import History, Latest
from experiment.station.mapping import deflection_to_rate, reach, world_frame
from experiment.station.views import PARTICIPANT_KEYS, TrialHeader, experimenter_view, participant_view
from experiment.trial import rendered_feedback
from experiment.world.scenarios import MonitoringState, PowerGridState


def _obs(protocol, condition, t=1.0):
    """An observation as the trial loop builds it, with the condition's rendered feedback."""
    scen = PowerGridState(protocol.task) if protocol.scenario == "power_grid" else MonitoringState(protocol.task)
    arrow, force = rendered_feedback(protocol, get_condition(condition), np.array([0.3, -0.2]))
    path = np.c_[np.cos(np.linspace(0, 6.2, 64)), np.sin(np.linspace(0, 6.2, 64))]
    return Observation.build(t, protocol.dt, np.array([0.5, 0.2, 0.3]), np.array([1.0, 0.1]), path, scen.display(),
                             arrow, force)


def _strings(obj) -> set[str]:
    if isinstance(obj, str):
        return {obj}
    if isinstance(obj, dict):
        return set().union(set(), *(_strings(v) for v in obj.values()))
    if isinstance(obj, list):
        return set().union(set(), *(_strings(v) for v in obj))
    return set()


def _keys(obj) -> set[str]:
    if isinstance(obj, dict):
        return set(obj) | set().union(*(_keys(v) for v in obj.values()))
    if isinstance(obj, list):
        return set().union(set(), *(_keys(v) for v in obj))
    return set()


@pytest.mark.parametrize("scenario", ["power_grid", "infrastructure_monitoring"])
@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_participant_view_holds_no_real_robot_lambda_or_condition(scenario, condition):
    protocol = load_protocol(scenario)
    header = TrialHeader.from_protocol(protocol, condition, "P03 · trial 2 of 4")
    view = participant_view(header, _obs(protocol, condition))
    assert set(view) <= PARTICIPANT_KEYS
    assert ("arrow" in view) == (condition == "CG-V")  # eq. (5) on the screen in CG-V only
    keys, strings = _keys(view), _strings(view)
    assert not {k for k in keys if any(h in k for h in ("true", "real", "lambda", "condition", "plan", "force"))}
    assert not strings & {"P03 · trial 2 of 4", *CONDITIONS}
    ev = experimenter_view(header, _obs(protocol, condition), np.array([9.0, 8.0, 0.1]), 12.5)
    assert ev["true_robot"] == [9.0, 8.0, 0.1] and ev["lambda_min"] == 12.5 and ev["condition"] == condition
    assert ("force" in ev) == (condition == "CG-H")


def test_switch_states_follow_the_activation_order():
    """The robot drives over the switches in their order: the page shows those before the next one green."""
    protocol = load_protocol("power_grid")
    header = TrialHeader.from_protocol(protocol, "N")
    scen = PowerGridState(protocol.task)
    order = list(protocol.task.activation_order)
    for k in range(len(order) + 1):
        disp = scen.display()
        obs = Observation.build(float(k), 0.05, np.zeros(3), np.zeros(2), np.zeros((3, 2)), disp)
        states = [s for _, _, s in participant_view(header, obs)["switches"]]
        expected = ["done" if i in order[:k] else ("next" if k < len(order) and i == order[k] else "off")
                    for i in range(len(order))]
        assert states == expected and states.count("done") == int(np.count_nonzero(disp.activated))
        if k < len(order):
            c = np.asarray(protocol.task.switch_positions[order[k]], dtype=float)
            a, b = c - (0.2, 0.0), c + (0.2, 0.0)
            scen.step(k + 0.5, a, b, a, b)  # the real (and the estimated) robot passes over its centre


def test_web_mapping_is_the_handles_mapping():
    """A deflection d gives the rate the Omega.6 gives for the handle displaced by d · reach along the
    same world direction (its own axes, dead band, gain and top rate)."""
    cfg = DeviceConfig()
    web = world_frame(cfg)
    a = axis_matrix(cfg.axes)
    rng = np.random.default_rng(4)
    for d in [*rng.uniform(-1, 1, (40, 2)), (0.0, 0.0), (1.0, 0.0), (0.02, 0.01)]:
        d = np.asarray(d, dtype=float)
        if np.hypot(*d) > 1:
            continue
        handle = np.linalg.lstsq(a, d * reach(cfg), rcond=None)[0]  # the device-frame displacement
        assert np.allclose(deflection_to_rate(*d, web), handle_to_rate(handle, cfg), atol=1e-12)
    assert np.allclose(deflection_to_rate(1.0, 0.0, web), [cfg.max_rate_m_s, 0.0])
    assert np.allclose(deflection_to_rate(0.0, -3.0, web), [0.0, -cfg.max_rate_m_s])  # clipped to the disc
    assert np.allclose(deflection_to_rate(float("nan"), 0.5, web), deflection_to_rate(0.0, 0.5, web))
    assert np.allclose(deflection_to_rate(0.01, 0.0, web), 0.0)  # inside the dead band


def test_web_device_reads_the_newest_input_and_drops_stale_input():
    now = [100.0]
    inputs = InputState(clock=lambda: now[0])
    shown = []
    dev = WebDevice(inputs, shown.append, stale_after=0.25)
    obs = _obs(load_protocol("power_grid"), "N")
    inputs.update(1.0, 0.0, "keyboard")
    inputs.update(0.0, 1.0, "keyboard")  # replaces the first: latest only
    cmd = dev.read(obs)
    assert shown == [obs] and np.allclose(cmd.u_h, [0.0, 0.5]) and not cmd.ended
    now[0] += 0.3
    assert np.allclose(dev.read(obs).u_h, 0.0)  # nothing for 0.3 s: no input
    inputs.update("x", None, "keyboard")
    assert np.allclose(dev.read(obs).u_h, 0.0)
    inputs.request_finish()
    assert not dev.read(obs).ended  # #1 is not ended by the participant (and the request is used up)
    inputs.request_finish()
    assert dev.read(_obs(load_protocol("infrastructure_monitoring"), "N")).ended


def test_latest_keeps_only_the_newest_and_serialises_once_per_change():
    latest = Latest(flow=None, live=None)
    for i in range(1000):
        latest.set("live", {"i": i})
    v, text = latest.text()
    assert json.loads(text) == {"flow": None, "live": {"i": 999}}
    assert latest.text() is latest.text()  # cached until the next change
    latest.set("flow", {"phase": "trial"})
    assert latest.text()[0] == v + 1


def test_history_samples_and_sends_each_row_once():
    h = History(("t", "v"), every=0.1)
    h.reset(1)
    for k in range(21):
        h.add(k * 0.05, [k * 0.05, k])
    trial, start, rows = h.since(-1, 0)
    assert (trial, start) == (1, 0) and [r[1] for r in rows] == list(range(0, 21, 2))
    h.add(1.1, [1.1, 99])
    assert h.since(1, len(rows)) == (1, len(rows), [[1.1, 99]])
    h.reset(2)
    assert h.since(1, 12) == (2, 0, [])  # a new trial: start again


def _flow():
    p, e = Latest(flow=None, live=None), Latest(flow=None, live=None)
    return SessionFlow(p, e), p, e


def _flow_of(latest):
    return json.loads(latest.text()[1])["flow"]


def test_checkpoint_blocks_while_paused_and_reports_the_pause():
    flow, p, e = _flow()
    flow.participant_connected(+1)
    flow.trial_started()
    assert flow.checkpoint() == 0.0
    assert flow.command("pause") is None
    calls = []
    bg = Background(flow.checkpoint, lambda: calls.append("paused"))
    time.sleep(0.3)
    assert bg.thread.is_alive() and calls == ["paused"]
    assert _flow_of(p)["pause_text"] == "The experimenter has paused the trial."
    assert _flow_of(e)["pause_text"] == "paused by the experimenter"
    flow.command("resume")
    assert bg.result(5) >= 0.29
    flow.command("abort")
    with pytest.raises(TrialAborted):
        flow.checkpoint()


def test_a_lost_participant_page_pauses_and_its_return_resumes():
    flow, p, e = _flow()
    flow.trial_started()  # no participant page yet: paused from the start
    assert flow.paused and _flow_of(e)["participant"]["connected"] is False
    flow.participant_connected(+1)
    assert not flow.paused and flow.checkpoint() == 0.0
    flow.participant_connected(-1)
    assert flow.paused
    assert "connection to this screen was lost" in _flow_of(p)["pause_text"]
    bg = Background(flow.checkpoint)
    time.sleep(0.2)
    flow.participant_connected(+1)
    assert bg.result(5) > 0.1
    flow.command("pause")
    flow.participant_connected(-1)
    flow.participant_connected(+1)
    assert flow.paused  # the experimenter's pause still holds
    flow.trial_ended("done")
    assert flow.command("pause") == "no trial is running to pause"


def test_waits_end_with_start_and_break_counts_down():
    flow, p, e = _flow()
    assert flow.command("start") == "nothing is waiting to be started"
    bg = Background(flow.wait_for_experimenter, "P03: trial 1 — press Start")
    wait_until(lambda: _flow_of(e)["waiting"] == "P03: trial 1 — press Start")
    assert flow.command("start") is None
    bg.result(5)
    assert _flow_of(e)["waiting"] is None
    t0 = time.monotonic()
    bg = Background(flow.break_screen, 30, "rest")
    wait_until(lambda: _flow_of(p)["phase"] == "break")
    assert _flow_of(p)["screen"]["seconds_left"] == 30
    flow.command("start")  # the experimenter ends it early
    bg.result(5)
    assert time.monotonic() - t0 < 10 and _flow_of(p)["phase"] == "waiting"


def test_questionnaire_asks_again_until_the_answers_are_accepted():
    flow, p, e = _flow()
    got = []

    def check(a):
        got.append(a)
        return None if a.get("ok") else "Please answer every question."

    bg = Background(flow.questionnaire, {"question": "?"}, check)
    wait_until(lambda: _flow_of(p)["phase"] == "questionnaire")
    assert _flow_of(e)["screen"] == {"title": "Questionnaire"}  # the answers are the participant's
    flow.submit_answers({"ok": False})
    wait_until(lambda: _flow_of(p)["form_error"] == "Please answer every question.")
    flow.submit_answers({"ok": True})
    assert bg.result(5) == {"ok": True} and len(got) == 2
    assert _flow_of(p)["phase"] == "done"


def test_closing_the_station_ends_a_wait():
    flow, _, _ = _flow()
    bg = Background(flow.wait_for_experimenter, "x")
    time.sleep(0.1)
    flow.close()
    with pytest.raises(StationClosedError):
        bg.result(5)
