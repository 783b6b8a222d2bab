"""``navstudy demo`` on the Dask engine: one task per session, a progress bar per trial, a worker killed
mid-trial (its session resumes elsewhere, the interrupted file kept), Ctrl-C and ``--resume``, and an
existing cluster (``--scheduler``), whose workers must see the data folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from powerkit import external_cluster

from experiment.app.demo import StudyRunError, run_demo
from experiment.app.engine import Engine, EngineConfig, Job, Units, report_units
from experiment.errors import UserError
from participants.registry import Registry


def _threads(workers: int = 2, progress: bool = False) -> EngineConfig:
    """A LocalCluster of worker threads in this process (no port, nothing leaves the machine)."""
    return EngineConfig(workers=workers, processes=False, progress=progress)


def _count_to(n: int) -> int:
    for i in range(1, n + 1):
        report_units(i, f"unit {i}")
    time.sleep(0.5)  # the events are on their way to the client before the result is
    return n


def test_tasks_report_units_and_the_bar_counts_them(tmp_path: Path, capsys):
    jobs = [Job("a", _count_to, (3,), "a"), Job("b", _count_to, (2,), "b")]
    with Engine(EngineConfig(workers=2, processes=False, progress=True, cache_dir=tmp_path)) as engine:
        got = engine.run("count", jobs, desc="things", cache=False, units=Units(7, "thing", start={"c": 2}))
    assert got == [3, 2]
    bar = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()
    assert "7/7" in bar[-1] and "things" in bar[-1]  # 2 done before + 3 + 2 reported by the tasks
    assert report_units(1) is None  # outside a task: nothing to report to, no error


def test_a_demo_runs_its_sessions_on_the_engine(tmp_path: Path, capsys):
    out = tmp_path / "demo"
    res = run_demo(out, n_participants=2, quick=True, engine_config=_threads(progress=True))
    err = capsys.readouterr().err
    assert "an embedded Dask LocalCluster of 2 worker threads" in err
    assert "16/16" in err.replace("\r", "\n").splitlines()[-1]  # the bar counted trials, not sessions
    reg = Registry(out)
    attempts = reg.attempts()
    assert len(attempts) == 16 and all(a.status == "complete" for a in attempts)
    assert len(reg.questionnaires()) == 2 and (out / "report" / "report.html").is_file()
    t = res.timings
    assert res.trials == 16 and t.workers == 2 and 0 < t.trials <= t.sessions * 2
    assert 0 < t.trials_cpu <= t.tasks_cpu
    # resuming a complete study runs no session again; the report is rebuilt
    again = run_demo(out, resume=True, engine_config=_threads())
    assert again.timings.sessions == 0 and len(Registry(out).attempts()) == 16


def test_resume_refuses_a_folder_that_is_not_a_demo(tmp_path: Path):
    with pytest.raises(StudyRunError, match="is not the data folder of a navstudy demo"):
        run_demo(tmp_path, resume=True, engine_config=_threads())


def _kill_first_session_mid_trial(out: Path, killed: list) -> None:
    """Wait for a trial file being written, then SIGKILL the worker process running that session."""
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        partials = sorted((out / "trials").rglob("*.mcap.partial")) if (out / "trials").exists() else []
        if partials:
            time.sleep(0.3)
            who = partials[0].relative_to(out / "trials").parts[0]
            pid = int((out / "trials" / who / ".session.lock").read_text().strip())
            killed.append((who, partials[0], pid))
            os.kill(pid, signal.SIGKILL)
            return
        time.sleep(0.05)


@pytest.mark.slow
def test_a_worker_killed_mid_trial_loses_nothing_its_session_resumes(tmp_path: Path):
    out = tmp_path / "demo"
    killed: list = []
    killer = threading.Thread(target=_kill_first_session_mid_trial, args=(out, killed), daemon=True)
    killer.start()
    run_demo(out, n_participants=2, quick=True, engine_config=EngineConfig(workers=2, progress=False))
    killer.join()
    (who, partial, pid), = killed
    assert pid != os.getpid()
    reg = Registry(out)
    attempts = reg.attempts(who)
    complete = [a for a in attempts if a.status == "complete"]
    assert len(complete) == 8 and len({(a.scenario, a.condition) for a in complete}) == 8
    (aborted,) = [a for a in attempts if a.status == "aborted"]
    assert Path(str(out / aborted.path) + ".partial") == partial and partial.exists()  # kept, never overwritten
    assert "interrupted" in aborted.note and "salvaged" in aborted.note
    redo = [a for a in complete if (a.scenario, a.condition) == (aborted.scenario, aborted.condition)]
    assert redo[0].attempt == 2
    assert len([a for a in reg.attempts() if a.status == "complete"]) == 16 and len(reg.questionnaires()) == 2


def _navstudy(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiment.app.cli", *args]


@pytest.mark.slow
def test_ctrl_c_stops_the_demo_and_resume_finishes_it(tmp_path: Path):
    out = tmp_path / "demo"
    proc = subprocess.Popen(_navstudy("demo", "--quick", "--participants", "2", "--workers", "2", "--out", str(out)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(list(out.rglob("*.mcap"))) < 3:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert f"navstudy demo --resume {out}" in err and "trials complete" in err
    assert not (out / "report").exists()
    r = subprocess.run(_navstudy("demo", "--resume", str(out)), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    reg = Registry(out)
    complete = [a for a in reg.attempts() if a.status == "complete"]
    assert len(complete) == 16 and len({(a.pseudonym, a.scenario, a.condition) for a in complete}) == 16
    for a in reg.attempts():
        if a.status == "aborted":  # a trial running at Ctrl-C: its file is kept
            assert Path(str(out / a.path) + ".partial").exists()
    assert len(reg.questionnaires()) == 2 and (out / "report" / "report.html").is_file()


def test_an_existing_cluster_whose_workers_cannot_see_the_folder_is_refused(tmp_path: Path, monkeypatch):
    from distributed import LocalCluster

    import experiment.app.engine as engine_module

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Engine(EngineConfig(scheduler=cluster.scheduler_address, cache_dir=tmp_path)) as engine:
        engine.check_shared_folder(tmp_path)  # the same machine: seen
        assert not list(tmp_path.glob(".navstudy-probe-*"))  # the probe is removed
        monkeypatch.setattr(engine_module, "_sees_folder", lambda probe, token: False)
        with pytest.raises(UserError, match="cannot write into .* every worker sees at the same path"):
            engine.check_shared_folder(tmp_path)


@pytest.fixture
def scheduler(tmp_path: Path):
    """A separately started ``dask scheduler`` and one ``dask worker`` on 127.0.0.1 (the venv's ``dask``)."""
    with external_cluster(tmp_path) as (address, _):
        yield address


@pytest.mark.slow
def test_a_demo_on_an_existing_cluster(tmp_path: Path, scheduler):
    from experiment import build_id

    build_id.cache_clear()  # this test process may be older than the worker and the checkout's last edit
    out = tmp_path / "demo"
    r = subprocess.run(_navstudy("demo", "--quick", "--participants", "1", "--out", str(out), "--scheduler", scheduler),
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr + (tmp_path / "dask.log").read_text()[-2000:]
    assert f"on the Dask cluster at {scheduler}" in r.stderr
    reg = Registry(out)
    assert len([a for a in reg.attempts() if a.status == "complete"]) == 8 and len(reg.questionnaires()) == 1
