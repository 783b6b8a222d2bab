"""``navstudy power --simulate --scheduler`` against a separately started ``dask scheduler`` + ``dask worker``
(the venv's ``dask`` command, on 127.0.0.1 and a free port)."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from powerkit import navstudy, short_study

from experiment.app.engine import Engine, EngineConfig

pytestmark = pytest.mark.slow  # two Python processes start (≈ 10–20 s on a busy 2-core machine)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask() -> str:
    exe = Path(sys.executable).with_name("dask")
    return str(exe) if exe.exists() else (shutil.which("dask") or pytest.skip("no `dask` command"))


@pytest.fixture
def cluster(tmp_path: Path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(tmp_path / "scheduler.log", "w") as slog, open(tmp_path / "worker.log", "w") as wlog:
        procs = [subprocess.Popen([_dask(), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                                   "--scheduler-file", str(sched_file)], env=env, stdout=subprocess.DEVNULL,
                                  stderr=slog, start_new_session=True)]
        procs.append(subprocess.Popen([_dask(), "worker", address, "--nworkers", "1", "--nthreads", "1", "--host",
                                       "127.0.0.1", "--no-dashboard", "--no-nanny"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=wlog, start_new_session=True))
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        yield address, sched_file
    finally:
        for p in reversed(procs):  # only the two processes this fixture started
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def test_a_tiny_power_simulation_runs_on_an_existing_cluster(tmp_path: Path, cluster, capsys):
    address, sched_file = cluster
    study = short_study(tmp_path / "protocols", (2.0, 2.0))
    out = tmp_path / "out"
    code = navstudy(["power", "--simulate", "--protocol", str(study), "--pool", "3", "--n", "3", "--studies", "2",
                     "--scheduler", address, "--cache", str(tmp_path / "cache"), "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.out + cap.err + (tmp_path / "worker.log").read_text()[-2000:]
    assert f"on the Dask cluster at {address}" in cap.err and "24 run, 0 from the cache" in cap.err
    doc = json.loads((out / "power.json").read_text())
    assert doc["source"]["where"] == f"the Dask cluster at {address}"
    assert all(p["studies"] == 2 for e in doc["effects"] for p in e["monte_carlo"]["curve"])
    # the scheduler file names the same cluster; its one worker runs this build
    with Engine(EngineConfig(scheduler=str(sched_file), cache_dir=tmp_path / "cache")) as engine:
        assert engine.n_workers() == 0 and engine.client() is not None and engine.n_workers() == 1
