"""Both pages in a real browser (the distribution's Chromium, headless, through Playwright)."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from stationkit import Background, short_protocol, wait_until

from experiment.control.conditions import CONDITIONS
from experiment.devices import SimulatedDevice, TrialAborted
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.operators.model import Observation, OperatorParams
from experiment.station import TrialHeader
from experiment.station.demo import run_paced_trial
from experiment.trial import run_trial

GAMEPAD_STUB = """
window.__pad = {id: "stub pad", index: 0, connected: true, mapping: "standard", timestamp: 0,
                axes: [0, 0, 0, 0], buttons: Array.from({length: 17}, () => ({pressed: false, value: 0}))};
navigator.getGamepads = () => [window.__pad, null, null, null];
"""


@contextlib.contextmanager
def running_trial(station, protocol, condition, device=None, steps=2000, plan="P03 · trial 1 of 4"):
    """A paced trial in the background with the pages following it; aborted when the block ends."""
    device = device or SimulatedDevice(OperatorParams(), "power_grid" if protocol.scenario == "power_grid"
                                       else "monitoring", 7, paced=True)

    def run():
        with station.trial(TrialHeader.from_protocol(protocol, condition, plan)) as link:
            return run_paced_trial(link, protocol, condition, 3, device, max_steps=steps)

    bg = Background(run)
    try:
        yield bg
    finally:
        if bg.thread.is_alive():
            station.flow.command("abort")
        with contextlib.suppress(TrialAborted):
            bg.result(10)


def drawn(page) -> set[str]:
    return set((page.get_attribute("#scene", "data-drawn") or "").split())


def live(station, who="participant"):
    core = station.core
    return (core.participant if who == "participant" else core.experimenter).get("live")


def test_participant_page_draws_the_estimated_robot_never_the_real_one(station, pages):
    frames = []
    page = pages(station.urls.participant)
    page.on("websocket", lambda ws: ws.on("framereceived", lambda f: frames.append(f)))
    page.reload()
    with running_trial(station, short_protocol(seconds=60), "CG-V"):
        wait_until(lambda: "estimated_robot" in drawn(page), what="the estimated robot on the participant's page")
        got = drawn(page)
        assert {"markers", "path", "switches", "controlled_point", "arrow"} <= got
        assert "real_robot" not in got and "traces" not in got
        assert not page.is_visible("#finish")  # #1 ends with the fourth switch, not by the participant
        # Playwright hands over its events while it is called: wait inside it
        wait_until(lambda: page.wait_for_timeout(20) or len(frames) > 20, what="20 messages")
    for f in frames:
        text = f if isinstance(f, str) else f.decode()
        msg = json.loads(text)["state"]
        assert "true_robot" not in text and "lambda" not in text and "CG-V" not in text and "P03" not in text
        if msg["live"] is not None:
            assert "robot" in msg["live"]


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_the_arrow_is_drawn_in_cg_v_only(station, pages, condition):
    page = pages(station.urls.participant)
    with running_trial(station, short_protocol(seconds=60), condition):
        wait_until(lambda: live(station) is not None and live(station)["t"] > 0.3, what="the trial to run")
        wait_until(lambda: "estimated_robot" in drawn(page))
        seen = set()
        for _ in range(10):
            seen |= drawn(page)
            page.wait_for_timeout(30)
        sent = live(station)
    assert ("arrow" in seen) == (condition == "CG-V")
    assert ("arrow" in sent) == (condition == "CG-V")


def _u_h(device, protocol):
    obs = Observation.build(0.0, protocol.dt, np.zeros(3), np.zeros(2), np.zeros((4, 2)))
    return np.round(device.read(obs).u_h, 6)


def test_arrow_keys_drive_the_web_device_and_the_logged_commands_follow(station, pages, tmp_path):
    protocol = short_protocol(seconds=2.0)
    device = station.device()
    page = pages(station.urls.participant)
    wait_until(lambda: station.flow._connections == 1)  # noqa: SLF001
    page.keyboard.down("ArrowRight")
    assert wait_until(lambda: _u_h(device, protocol).tolist() == [0.5, 0.0], what="u_h = (0.5, 0)")
    page.keyboard.down("ArrowUp")  # a diagonal is as fast as a straight line
    wait_until(lambda: np.allclose(_u_h(device, protocol), [0.5 / 2**0.5] * 2, atol=1e-6))
    page.keyboard.up("ArrowRight")
    page.keyboard.up("ArrowUp")
    page.keyboard.down("KeyA")
    wait_until(lambda: _u_h(device, protocol).tolist() == [-0.5, 0.0], what="WASD")
    page.keyboard.up("KeyA")
    wait_until(lambda: _u_h(device, protocol).tolist() == [0.0, 0.0], what="no key, no rate")

    # a short paced trial with the web device: the logged commands are the keys held
    finals = {}
    for key, sign in (("ArrowRight", 1.0), ("ArrowLeft", -1.0)):
        page.keyboard.down(key)
        wait_until(lambda sign=sign: _u_h(device, protocol)[0] == 0.5 * sign)
        res = Background(run_trial, protocol, "N", 5, station.device(), out=tmp_path / f"{key}.mcap").result(30)
        page.keyboard.up(key)
        log = read_trial(res.path)
        cmds = [m["u_h"] for _, m in log.messages[lf.TOPIC_OPERATOR_COMMAND]]
        assert len(cmds) == 40 and {m["device"] for _, m in log.messages[lf.TOPIC_OPERATOR_COMMAND]} == {"web"}
        assert sum(1 for u in cmds if u == [0.5 * sign, 0.0]) >= 38, cmds
        finals[key] = log.messages[lf.TOPIC_CONTROLLER_STATE][-1][1]["usr_desired"][0]
    assert finals["ArrowRight"] - finals["ArrowLeft"] > 1.0  # the point the participant steers went that way


def test_a_stubbed_gamepad_drives_the_web_device(station, pages):
    protocol = short_protocol()
    device = station.device()
    page = pages(station.urls.participant, init_script=GAMEPAD_STUB)
    page.evaluate("window.__pad.axes = [0, -1, 0, 0]")  # the left stick pushed up
    wait_until(lambda: _u_h(device, protocol).tolist() == [0.0, 0.5], what="stick up → +y")
    page.evaluate("window.__pad.axes = [0.1, 0.05, 0, 0]")  # inside the stick's dead zone
    wait_until(lambda: _u_h(device, protocol).tolist() == [0.0, 0.0], what="dead zone")
    page.evaluate("window.__pad.axes = [0, 0, 0, 0]; window.__pad.buttons[15].pressed = true")  # d-pad right
    wait_until(lambda: _u_h(device, protocol).tolist() == [0.5, 0.0], what="d-pad right")


def test_mouse_drag_drives_the_web_device(station, pages):
    protocol = short_protocol(seconds=60)
    device = station.device()
    page = pages(station.urls.participant)
    with running_trial(station, protocol, "N", device=station.device()):  # the scene is on the screen
        wait_until(lambda: "estimated_robot" in drawn(page))
        page.mouse.move(400, 400)
        page.mouse.down()
        page.mouse.move(400 + 60, 400, steps=3)  # half of the 120 px reach to the right
        wait_until(lambda: _u_h(device, protocol)[0] > 0.2 and _u_h(device, protocol)[1] == 0.0, what="drag right")
        assert _u_h(device, protocol)[0] < 0.5
        page.mouse.up()
        wait_until(lambda: _u_h(device, protocol).tolist() == [0.0, 0.0], what="released")


def test_experimenter_sees_the_real_robot_and_pause_pauses_the_trial(station, pages):
    exp = pages(station.urls.experimenter, size=(1300, 800))
    part = pages(station.urls.participant)
    with running_trial(station, short_protocol(seconds=60), "CG-H") as bg:
        wait_until(lambda: {"real_robot", "estimated_robot", "traces"} <= drawn(exp), what="the experimenter's scene")
        assert exp.text_content("#condition") == "CG-H"
        assert exp.text_content("#plan") == "P03 · trial 1 of 4"
        wait_until(lambda: int(exp.get_attribute("#plot", "data-points") or 0) > 3, what="the λ_min curve")
        exp.click("#pause")
        wait_until(lambda: station.flow.paused, what="the pause")
        wait_until(lambda: part.is_visible("#pause"), what="the participant's pause banner")
        assert "experimenter has paused" in part.text_content("#pause")
        assert exp.is_visible("#paused") and exp.is_enabled("#resume") and not exp.is_enabled("#pause")
        t0 = live(station)["t"]
        exp.wait_for_timeout(400)
        assert live(station)["t"] == t0  # simulated time stands still
        exp.click("#resume")
        wait_until(lambda: live(station)["t"] > t0 + 0.2, what="the trial to go on")
        exp.once("dialog", lambda d: d.accept())
        exp.click("#abort")
        with pytest.raises(TrialAborted):
            bg.result(10)
    wait_until(lambda: part.is_visible("#overlay"), what="the participant's 'trial stopped' screen")
    assert "stopped" in part.text_content("#card")


def test_closing_the_participant_page_pauses_and_reopening_resumes(station, pages, browser):
    exp = pages(station.urls.experimenter, size=(1300, 800))
    part = pages(station.urls.participant)
    with running_trial(station, short_protocol(seconds=60), "N"):
        wait_until(lambda: live(station) is not None and live(station)["t"] > 0.2)
        part.context.close()
        wait_until(lambda: station.flow.paused, what="the pause when the page went")
        wait_until(lambda: exp.text_content("#participant") == "NOT CONNECTED")
        assert "participant's page is not connected" in exp.text_content("#paused")
        t0 = live(station)["t"]
        exp.wait_for_timeout(300)
        assert live(station)["t"] == t0
        again = pages(station.urls.participant)
        wait_until(lambda: not station.flow.paused, what="the resume on reconnecting")
        wait_until(lambda: live(station)["t"] > t0 + 0.2)
        wait_until(lambda: "estimated_robot" in drawn(again))
        assert exp.text_content("#participant").startswith("connected")


def test_the_participant_ends_a_monitoring_trial_with_the_finish_button(station, pages):
    protocol = short_protocol("infrastructure_monitoring", seconds=60)
    page = pages(station.urls.participant)
    with running_trial(station, protocol, "CG-N", device=station.device()) as bg:
        page.wait_for_selector("#finish", state="visible")
        page.once("dialog", lambda d: d.accept())
        page.click("#finish")
        result = bg.result(10)
    assert result.ended_by == "operator" and result.duration < 30
