"""``navstudy power --simulate --scheduler`` against a separately started ``dask scheduler`` + ``dask worker``
(the venv's ``dask`` command, on 127.0.0.1 and a free port)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from powerkit import external_cluster, navstudy, short_study

from experiment import build_id
from experiment.app.engine import Engine, EngineConfig
from experiment.app.pool import EXPERIENCED_KIND

pytestmark = pytest.mark.slow  # two Python processes start (≈ 10–20 s on a busy 2-core machine)


@pytest.fixture
def cluster(tmp_path: Path):
    with external_cluster(tmp_path) as found:
        yield found


def test_a_tiny_power_simulation_runs_on_an_existing_cluster(tmp_path: Path, cluster, capsys):
    address, sched_file = cluster
    study = short_study(tmp_path / "protocols", (2.0, 2.0))
    out = tmp_path / "out"
    build_id.cache_clear()  # this test process may be older than the worker and the checkout's last edit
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


def test_ctrl_c_stops_cleanly_and_a_second_run_goes_on(tmp_path: Path):
    """Ctrl-C as a terminal sends it — SIGINT to the whole process group, the LocalCluster's worker
    processes included: one message, exit status 130, no worker left, the finished trials kept."""
    study = short_study(tmp_path / "protocols", (6.0, 6.0))
    script = tmp_path / "navstudy_power.py"
    here = str(Path(__file__).parent)
    script.write_text(f"import sys\nsys.path.insert(0, {here!r})\nfrom powerkit import navstudy\n"
                      "if __name__ == '__main__':\n    sys.exit(navstudy(sys.argv[1:]))\n")
    cache = tmp_path / "cache"
    argv = [sys.executable, str(script), "power", "--simulate", "--protocol", str(study), "--pool", "6", "--n", "3",
            "--studies", "2", "--workers", "2", "--cache", str(cache), "--out", str(tmp_path / "out")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while len(list(cache.rglob("*.json"))) < 4 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    kept = len(list((cache / EXPERIENCED_KIND).rglob("*.json")))  # the pool's trials
    assert f"interrupted: {kept} of 48 {EXPERIENCED_KIND} tasks done and kept in {cache}" in err
    assert "Traceback" not in err
    deadline = time.monotonic() + 20  # the resource tracker and the workers may take a moment to exit
    while str(proc.pid) in subprocess.run(["ps", "-eo", "pgid="], capture_output=True, text=True).stdout.split():
        assert time.monotonic() < deadline, "a process of the interrupted run is still there"
        time.sleep(0.2)
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{48 - kept} run, {kept} from the cache" in done.stderr
