"""The questionnaire on the participant's page reaches the registry as ``navstudy questionnaire`` stores it;
``navstudy station --demo`` runs its session from the experimenter's buttons."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import time
from pathlib import Path

from stationkit import Background, wait_until
from websockets.sync.client import connect

from experiment.app.station_commands import browser_questionnaire
from participants.questionnaire import ask_questionnaire, store_questionnaire
from participants.registry import Registry
from participants.study import load_study

STUDY = Path(__file__).resolve().parents[2] / "protocols" / "study.toml"
RATINGS = ([7, 3, 10, 0], [4, 5, 6, 8])  # per scenario, trial 1..4 as the participant did them
PREFERRED = (2, 4)  # trial numbers


def test_questionnaire_answers_reach_the_registry_as_the_terminal_stores_them(station, pages, tmp_path):
    study = load_study(STUDY)
    data = tmp_path / "study"
    reg = Registry(data, create=True)
    reg.add_participant(study)
    reg.add_participant(study)
    asked = Background(browser_questionnaire, station, data, "P01", study)
    page = pages(station.urls.participant, size=(1100, 1400))
    page.wait_for_selector("#questionnaire")
    card = page.text_content("#card")
    assert "Trial 1" in card and not re.search(r"\bCG-|\bN\b", card)  # the conditions' names never shown
    page.click("#submit")
    wait_until(lambda: "Please answer every question" in (page.text_content("#formerror") or ""))
    for si, (ratings, pref) in enumerate(zip(RATINGS, PREFERRED, strict=True), start=1):
        for ti, r in enumerate(ratings, start=1):
            page.check(f'input[name="r_s{si}t{ti}"][value="{r}"]')
        page.check(f'input[name="p_s{si}"][value="s{si}t{pref}"]')
    page.click("#submit")
    record = asked.result(10)
    page.wait_for_selector("#card[data-phase=done]")
    assert record.pseudonym == "P01" and record.source == "api" and not record.simulated

    # the same answers typed at the terminal for P02 (another condition order) store the same rows
    plan1, plan2 = reg.plan("P01").plan, reg.plan("P02").plan
    by_condition = {s: dict(zip(plan1.condition_order[s], RATINGS[i], strict=True))
                    for i, s in enumerate(plan1.scenario_order)}
    pref_condition = {s: plan1.condition_order[s][PREFERRED[i] - 1] for i, s in enumerate(plan1.scenario_order)}
    lines = []
    for s in plan2.scenario_order:
        lines += [str(by_condition[s][c]) for c in plan2.condition_order[s]] + [pref_condition[s]]
    typed = iter(lines)
    answers = ask_questionnaire(study, plan2, input_fn=lambda _prompt: next(typed), out=io.StringIO())
    store_questionnaire(data, "P02", study, answers, source="terminal")
    a1, a2 = reg.questionnaire("P01").answers, reg.questionnaire("P02").answers
    assert a1 == a2
    assert a1.ratings == by_condition and a1.preferred == pref_condition


def _read_until(ws, predicate, timeout: float = 20.0) -> dict:
    """Read the socket's messages (60 a second) until the flow state satisfies ``predicate``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        flow = json.loads(ws.recv(timeout=5))["state"]["flow"]
        if predicate(flow):
            return flow
    raise AssertionError("the demo did not get there")


def test_station_demo_runs_a_session_from_the_experimenters_page(tmp_path):
    script = ("import argparse, sys\n"
              "from experiment.app import station_commands as s\n"
              "p = argparse.ArgumentParser(); s.register(p.add_subparsers())\n"
              "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n")
    proc = subprocess.Popen([sys.executable, "-c", script, "station", "--demo", "--port", "0", "--conditions",
                             "CG-V,N", "--seconds", "0.5", "--break-s", "0", "--no-questionnaire"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first, second = proc.stdout.readline(), proc.stdout.readline()
        assert first.startswith("participant's page:   http://127.0.0.1:"), first + proc.stderr.read()
        url = second.split()[-1]
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/experimenter\?token=[\w-]+", url)
        ws_url = url.replace("http://", "ws://").replace("/experimenter", "/ws/experimenter")
        # max_queue=None: the client keeps reading what the server sends (60 messages a second) even where
        # the test does not look, so that closing the sockets is not held up behind unread messages
        with connect(ws_url, open_timeout=5, max_queue=None) as exp, \
                connect(ws_url.split("/ws/")[0] + "/ws/participant", max_queue=None) as part:
            part.recv(timeout=5)
            for _ in range(2):  # two trials, each waits for Start
                _read_until(exp, lambda flow: flow["waiting"])
                exp.send(json.dumps({"type": "command", "name": "start"}))
                _read_until(exp, lambda flow: flow["phase"] == "trial")
            out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "CG-V: time_limit after 0.5 s" in out and "N: time_limit after 0.5 s" in out
