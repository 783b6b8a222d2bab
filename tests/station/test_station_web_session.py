"""``navstudy session P01 --device web``: a participant's whole counterbalanced session through the station —
the experimenter starts each trial from the experimenter's socket, the participant steers with the keyboard's
input messages and answers the questionnaire on the participant's socket — and the data folder holds eight
complete trials, the participant's commands in them, and the questionnaire in the registry."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.protocol import protocols_dir
from participants.registry import Registry


def _short_study(folder: Path, seconds: float = 1.0) -> Path:
    folder.mkdir(parents=True)
    for name in ("power_grid.toml", "infrastructure_monitoring.toml"):
        text = (protocols_dir() / name).read_text()
        (folder / name).write_text(re.sub(r"(?m)^time_limit_s\s*=.*$", f"time_limit_s = {seconds}", text))
    text = (protocols_dir() / "study.toml").read_text()
    for key in ("between_trials_s", "between_scenarios_s", "break_after_s"):
        text = re.sub(rf"(?m)^{key} = \d+", f"{key} = 0", text)
    (folder / "study.toml").write_text(text)
    return folder / "study.toml"


def _answers(form: dict) -> dict:
    ratings = {it["id"]: 7 for sc in form["scenarios"] for it in sc["items"]}
    preferred = {sc["id"]: sc["items"][0]["id"] for sc in form["scenarios"]}
    return {"type": "answers", "answers": {"ratings": ratings, "preferred": preferred}}


def _drive(exp_url: str, part_url: str, proc: subprocess.Popen, deadline: float) -> int:
    """Start every trial, hold 'right' during trials, answer the questionnaire; the number of starts."""
    starts = 0
    with connect(exp_url, open_timeout=10, max_queue=None) as exp, \
            connect(part_url, open_timeout=10, max_queue=None) as part, \
            contextlib.suppress(ConnectionClosed):  # the station closes when the session is over
        while proc.poll() is None and time.monotonic() < deadline:
            flow = json.loads(exp.recv(timeout=10))["state"]["flow"]
            if flow["waiting"]:
                exp.send(json.dumps({"type": "command", "name": "start"}))
                starts += 1
                time.sleep(0.1)
            elif flow["phase"] == "trial":
                part.send(json.dumps({"type": "input", "x": 1.0, "y": 0.0, "source": "keyboard"}))
            elif flow["phase"] == "questionnaire":
                pstate = json.loads(part.recv(timeout=10))["state"]
                form = pstate["flow"]["screen"]
                if "scenarios" in form:
                    part.send(json.dumps(_answers(form)))
                    time.sleep(0.2)
    return starts


def test_a_whole_session_with_the_web_device(tmp_path):
    study = _short_study(tmp_path / "protocols")
    data = tmp_path / "data"
    add = subprocess.run([sys.executable, "-m", "experiment.app.cli", "participants", "add", "--data", str(data),
                          "--protocol", str(study), "--id", "P01"], capture_output=True, text=True)
    assert add.returncode == 0, add.stderr
    proc = subprocess.Popen([sys.executable, "-m", "experiment.app.cli", "session", "P01", "--data", str(data),
                             "--protocol", str(study), "--device", "web", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        participant = proc.stdout.readline().split()[-1]
        experimenter = proc.stdout.readline().split()[-1]
        assert participant.startswith("http://127.0.0.1:"), participant + proc.stderr.read()
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/experimenter\?token=[\w-]+", experimenter)
        ws = experimenter.replace("http://", "ws://").replace("/experimenter", "/ws/experimenter")
        starts = _drive(ws, ws.split("/ws/")[0] + "/ws/participant", proc, time.monotonic() + 240)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert starts >= 8 and "8 of 8 trials complete" in out and "questionnaire stored" in out
    reg = Registry(data, read_only=True)
    complete = [a for a in reg.attempts("P01") if a.status == "complete"]
    assert len({(a.scenario, a.condition) for a in complete}) == 8
    record = reg.questionnaire("P01")
    assert record is not None and record.source == "api"
    assert all(v == 7 for per in record.answers.ratings.values() for v in per.values())
    log = read_trial(data / complete[0].path)
    assert log.metadata["operator"] == "web"
    u = np.array([p["u_h"] for _, p in log.messages[lf.TOPIC_OPERATOR_COMMAND]])
    assert (u[:, 0] > 0.1).any() and np.all(u[:, 0] >= -1e-12)  # the participant held 'right'
