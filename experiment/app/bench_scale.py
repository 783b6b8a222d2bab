"""Measurements for ``navstudy bench`` (issue #15): each function runs its measurement and returns numbers.

* :func:`metrics_only_realtime_factor` — simulated seconds per wall second of one metrics-only trial on
  one core (no file; what a power pool runs), after a warm-up trial (compiled kernels loaded);
* :func:`cold_start_s` — wall seconds of a fresh Python process that runs its first trial from a fresh
  install: the wheel built from these sources (:mod:`experiment._build`, which ships numba's cache) and
  installed with ``--target`` into a new folder; the same with an empty numba cache (``NUMBA_CACHE_DIR``
  pointed at a new folder: every kernel compiled, ``cold_start_no_cache_s``) and with the existing cache
  (``warm_start_s``);
* :func:`dask_speedup_2_workers` — wall time of the same metrics-only trials (a pool's, fresh cache) on
  an embedded LocalCluster of 1 and of 2 worker processes, each warmed up first (start-up not counted);
  the speed-up is their ratio. On a machine whose cores are busy with other work it is lower than the
  machine can do: say so when reporting it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_FIRST_TRIAL = """
import time
t0 = time.perf_counter()
from experiment.app.pool import TrialTask, metrics_trial
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol
from experiment import build_id
p = load_protocol({scenario!r})
metrics_trial(TrialTask(p.text, "CG-H", 1, sample_operator_params(1), 2, build_id()))
print(time.perf_counter() - t0)
"""


def _task(scenario: str, seed: int, condition: str = "CG-H"):
    from experiment import build_id
    from experiment.app.pool import TrialTask
    from experiment.operators.population import sample_operator_params
    from experiment.protocol import load_protocol

    return TrialTask(load_protocol(scenario).text, condition, seed, sample_operator_params(seed), seed ^ 0x5EED,
                     build_id())


def metrics_only_realtime_factor(scenario: str = "infrastructure_monitoring", seed: int = 3) -> dict[str, float]:
    """``{"metrics_only_realtime_factor", "simulated_s", "wall_s"}`` of one metrics-only trial (full length)."""
    from experiment.app.pool import metrics_trial

    metrics_trial(_task(scenario, seed + 1))  # warm-up: kernels loaded, caches filled
    t0 = time.perf_counter()
    outcome = metrics_trial(_task(scenario, seed))
    wall = time.perf_counter() - t0
    return {"metrics_only_realtime_factor": outcome["duration_s"] / wall, "simulated_s": outcome["duration_s"],
            "wall_s": wall}


_SOURCE = Path(__file__).resolve().parents[2]  # the checkout, when navstudy runs from one


def _first_trial_seconds(env: dict[str, str], scenario: str, cwd: str | None = None) -> float:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _FIRST_TRIAL.format(scenario=scenario)], env=env, check=True,
                          capture_output=True, text=True, cwd=cwd)
    total = time.perf_counter() - t0
    float(done.stdout.strip().splitlines()[-1])  # the child got through its trial
    return total


def _fresh_install(folder: Path) -> Path:
    """Build the wheel of this checkout (the sources beside this package; no build isolation, so the
    build step finds numba) into ``folder`` and install it with ``--target``; returns the target."""
    source = _SOURCE
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    build = folder / "build-source"  # a clean copy: a stale build/ of the checkout must not be reused
    shutil.copytree(source, build, ignore=shutil.ignore_patterns(
        "build", "dist", ".venv", "venv", ".git", "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(folder / "dist"),
                    str(build)], check=True, capture_output=True, env=env)
    wheel = next((folder / "dist").glob("navstudy-*.whl"))
    target = folder / "site"
    subprocess.run([*pip, "install", "--no-deps", "-q", "--target", str(target), str(wheel)], check=True,
                   capture_output=True)
    return target


def cold_start_s(scenario: str = "power_grid") -> dict[str, float | None]:
    """``{"cold_start_s", "cold_start_no_cache_s", "warm_start_s"}``: a new process's first (metrics-only)
    trial, interpreter start included: from a fresh install of the wheel (building it is not counted),
    with an empty numba cache, and with the existing cache. ``cold_start_s`` is None when navstudy runs from an
    installed wheel (there are no sources to build one from)."""
    plain = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    fresh = None  # run from an installed wheel there are no sources to build one from
    if (_SOURCE / "pyproject.toml").is_file():
        with tempfile.TemporaryDirectory(prefix="navstudy-wheel-") as folder:
            target = _fresh_install(Path(folder))
            fresh = _first_trial_seconds({**plain, "PYTHONPATH": str(target)}, scenario, cwd=folder)
    with tempfile.TemporaryDirectory(prefix="navstudy-cold-") as empty:
        cold = _first_trial_seconds({**os.environ, "NUMBA_CACHE_DIR": empty}, scenario)
    return {"cold_start_s": fresh, "cold_start_no_cache_s": cold, "warm_start_s": _first_trial_seconds(plain, scenario)}


def _warm(scenario: str) -> bool:
    from experiment.app.pool import metrics_trial

    metrics_trial(_task(scenario, 99))
    return True


def _timed_run(workers: int, jobs: list, cache: Path) -> float:
    from experiment.app.engine import Engine, EngineConfig

    with Engine(EngineConfig(workers=workers, cache_dir=cache, progress=False)) as engine:
        client = engine.client()
        client.wait_for_workers(workers)
        client.run(_warm, "power_grid")
        client.run(_warm, "infrastructure_monitoring")
        t0 = time.perf_counter()
        engine.run("trial", jobs)
        return time.perf_counter() - t0


def dask_speedup_2_workers(participants: int = 2) -> dict[str, float]:
    """``{"dask_speedup_2_workers", "one_worker_s", "two_workers_s", "trials"}``: the pool trials of
    ``participants`` simulated participants (full protocols) on 1, then 2 worker processes."""
    from experiment.app.engine import Job
    from experiment.app.pool import PoolSpec, metrics_trial, pool_tasks
    from experiment.protocol import load_protocol

    scenarios = tuple((s, load_protocol(s).text) for s in ("power_grid", "infrastructure_monitoring"))
    spec = PoolSpec(scenarios, ("N", "CG-N", "CG-V", "CG-H"), 20200531, participants)
    jobs = [Job(t.key(), metrics_trial, (t,)) for _, _, _, t in pool_tasks(spec)]
    times = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="navstudy-bench-") as cache:
            times[workers] = _timed_run(workers, jobs, Path(cache))
    return {"dask_speedup_2_workers": times[1] / times[2], "one_worker_s": times[1], "two_workers_s": times[2],
            "trials": float(len(jobs))}


if __name__ == "__main__":  # python -m experiment.app.bench_scale: all three, as JSON
    import json

    print(json.dumps({**metrics_only_realtime_factor(), **cold_start_s(), **dask_speedup_2_workers()}, indent=1))
