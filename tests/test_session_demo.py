"""Sessions with the real trial runner (kill -9 mid-trial, resume) and `navstudy demo` end to end."""

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from experiment.app.cli import main
from experiment.protocol import protocols_dir
from participants.registry import Registry


def _short_study(folder: Path, limits=(3.0, 3.0), no_breaks: bool = False) -> Path:
    """The shipped study with short time limits (and, ``no_breaks``, no rests between trials)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, full, short in (("power_grid.toml", 90.0, limits[0]), ("infrastructure_monitoring.toml", 400.0,
                                                                      limits[1])):
        text = (protocols_dir() / name).read_text()
        (folder / name).write_text(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {short!r}"))
    text = (protocols_dir() / "study.toml").read_text()
    if no_breaks:
        for key in ("between_trials_s", "between_scenarios_s", "break_after_s"):
            text = re.sub(rf"^{key} = \d+", f"{key} = 0", text, flags=re.M)
    (folder / "study.toml").write_text(text)
    return folder / "study.toml"


def _realtime_if_allowed() -> None:
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "experiment.app.cli", *args], capture_output=True, text=True, **kw)


def test_killed_session_resumes_and_completes_every_trial_exactly_once(tmp_path: Path):
    study = _short_study(tmp_path / "protocols")
    data = tmp_path / "data"
    r = _run("participants", "add", "--data", str(data), "--protocol", str(study), "--simulated")
    assert r.returncode == 0, r.stderr
    proc = subprocess.Popen([sys.executable, "-m", "experiment.app.cli", "session", "P01", "--data", str(data),
                             "--protocol", str(study), "--paced"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    victim = None
    while time.monotonic() < deadline:  # wait for the second trial to be running, then kill mid-trial
        partials = sorted((data / "trials").rglob("*.mcap.partial")) if (data / "trials").exists() else []
        finished = list((data / "trials").rglob("*.mcap")) if (data / "trials").exists() else []
        if partials and finished:
            victim = partials[0]
            break
        time.sleep(0.05)
    assert victim is not None, proc.communicate()
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    r = _run("session", "P01", "--data", str(data), "--protocol", str(study))
    assert r.returncode == 0, r.stderr
    attempts = Registry(data).attempts("P01")
    complete = [a for a in attempts if a.status == "complete"]
    keys = [(a.scenario, a.condition) for a in complete]
    assert len(keys) == 8 and len(set(keys)) == 8
    aborted = [a for a in attempts if a.status == "aborted"]
    assert len(aborted) == 1
    assert victim.exists()  # the interrupted attempt's file is kept, untouched
    rerun = [a for a in complete if (a.scenario, a.condition) == (aborted[0].scenario, aborted[0].condition)]
    assert rerun[0].attempt == 2
    for a in complete:
        assert (data / a.path).exists() and not Path(str(data / a.path) + ".partial").exists()


def test_session_refuses_an_unknown_device_listing_the_drivers(tmp_path: Path, capsys):
    study = _short_study(tmp_path / "protocols")
    data = tmp_path / "data"
    assert main(["participants", "add", "--data", str(data), "--protocol", str(study)]) == 0
    code = main(["session", "P01", "--data", str(data), "--protocol", str(study), "--device", "nosuch"])
    err = capsys.readouterr().err
    assert code == 2
    assert "unknown device 'nosuch'; the drivers are: simulated, udp, omega6" in err
    code = main(["session", "P01", "--data", str(data), "--protocol", str(study), "--device", "omega6",
                 "--device-option", "library=/nonexistent/libdhd.so"])
    assert code == 2
    assert "device 'omega6' cannot open here: cannot load the Force Dimension SDK" in capsys.readouterr().err


def _wait_for(cond, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        time.sleep(0.05)
    return cond()


def _files(data: Path, pattern: str) -> list[Path]:
    return sorted((data / "trials").rglob(pattern)) if (data / "trials").exists() else []


def test_a_udp_session_with_the_reference_client_runs_paced_stops_on_a_fault_and_resumes(tmp_path: Path):
    """P03's counterbalanced session with the reference client as the device, paced to the wall clock: the
    device goes silent (the client is stopped) in the first trial — the trial ends marked device_fault and
    the session stops; run again it resumes; killed mid-trial and run again it resumes and completes."""
    from experiment.log import format as lf
    from experiment.log.reader import read_trial

    study = _short_study(tmp_path / "protocols", limits=(1.0, 1.0), no_breaks=True)
    data = tmp_path / "data"
    r = _run("participants", "add", "--data", str(data), "--protocol", str(study), "--id", "P03")
    assert r.returncode == 0, r.stderr
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    session = [sys.executable, "-m", "experiment.app.cli", "session", "P03", "--data", str(data), "--protocol",
               str(study), "--device", "udp", "--device-option", f"port={port}"]
    enter = "\n" * 40  # the experimenter presses Enter before each trial
    # the "device" is a process of its own, as a real one is: real-time priority where the test may grant it,
    # so that a loaded machine does not starve it past the 80 ms silence watchdog
    client = subprocess.Popen([sys.executable, "-m", "experiment.devices.udp_client", "127.0.0.1", str(port)],
                              preexec_fn=_realtime_if_allowed)
    try:
        # 1. the device falls silent mid-trial: the watchdog ends the trial, the session stops (exit 2)
        proc = subprocess.Popen(session, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        proc.stdin.write(enter)
        proc.stdin.flush()
        assert _wait_for(lambda: _files(data, "*.mcap.partial")), proc.communicate()
        time.sleep(0.3)
        client.send_signal(signal.SIGSTOP)
        out, err = proc.communicate(timeout=60)
        client.send_signal(signal.SIGCONT)
        assert proc.returncode == 2 and "device 'udp' went silent" in err, err
        (faulted,) = _files(data, "*.mcap.partial")
        (_, outcome), = read_trial(faulted).messages[lf.TOPIC_OUTCOME]
        assert outcome["ended_by"] == "device_fault" and "went silent" in outcome["reason"]
        # 2. run again: it resumes (a new attempt); killed in its second trial
        proc = subprocess.Popen(session, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        proc.stdin.write(enter)
        proc.stdin.flush()
        assert _wait_for(lambda: len(_files(data, "*.mcap")) >= 1 and len(_files(data, "*.mcap.partial")) >= 2)
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # 3. run again: it resumes and completes
        r = subprocess.run(session, input=enter, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    finally:
        client.kill()
        client.wait()
    attempts = Registry(data).attempts("P03")
    complete = [a for a in attempts if a.status == "complete"]
    assert len(complete) == 8 and len({(a.scenario, a.condition) for a in complete}) == 8
    assert len([a for a in attempts if a.status == "aborted"]) == 2
    assert "press Enter to start" in r.stdout
    for a in complete:
        log = read_trial(data / a.path)
        assert log.metadata["operator"] == "udp"
        timing = [p for _, p in log.messages[lf.TOPIC_LIVE_TIMING]]
        assert timing[-1]["wall_time_s"] >= 0.9  # paced: a 1 s trial took a second of wall time


def test_quick_demo_runs_a_whole_study_and_refuses_to_reuse_its_folder(tmp_path: Path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--participants", "2", "--out", str(out)]) == 0
    reg = Registry(out)
    people = reg.participants()
    assert [p.pseudonym for p in people] == ["P01", "P02"] and all(p.simulated for p in people)
    complete = [a for a in reg.attempts() if a.status == "complete"]
    assert len(complete) == 16
    assert len(list((out / "trials").rglob("*.mcap"))) == 16
    assert len(reg.questionnaires()) == 2
    capsys.readouterr()
    assert main(["demo", "--quick", "--participants", "2", "--out", str(out)]) == 2
    assert "already holds a study" in capsys.readouterr().err


def test_two_sessions_on_one_data_folder_at_the_same_time(tmp_path: Path):
    study = _short_study(tmp_path / "protocols", limits=(2.0, 2.0))
    data = tmp_path / "data"
    for _ in range(2):
        assert _run("participants", "add", "--data", str(data), "--protocol", str(study), "--simulated").returncode == 0
    procs = [subprocess.Popen([sys.executable, "-m", "experiment.app.cli", "session", who, "--data", str(data),
                               "--protocol", str(study)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for who in ("P01", "P02")]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    reg = Registry(data)
    for who in ("P01", "P02"):
        done = [a for a in reg.attempts(who) if a.status == "complete"]
        assert len(done) == 8
    import sqlite3

    with sqlite3.connect(data / "registry.sqlite") as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
