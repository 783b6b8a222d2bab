"""Sessions with the real trial runner (kill -9 mid-trial, resume) and `navstudy demo` end to end."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from experiment.app.cli import main
from experiment.protocol import protocols_dir
from participants.registry import Registry


def _short_study(folder: Path, limits=(3.0, 3.0)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, full, short in (("power_grid.toml", 90.0, limits[0]), ("infrastructure_monitoring.toml", 400.0,
                                                                      limits[1])):
        text = (protocols_dir() / name).read_text()
        (folder / name).write_text(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {short!r}"))
    (folder / "study.toml").write_text((protocols_dir() / "study.toml").read_text())
    return folder / "study.toml"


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
    code = main(["session", "P01", "--data", str(data), "--protocol", str(study), "--device", "omega6"])
    err = capsys.readouterr().err
    assert code == 2
    assert "unknown device 'omega6'; the drivers are: simulated" in err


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
