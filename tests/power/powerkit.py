"""Shared helpers of the power tests: a study with very short trials, an in-process engine, the CLI."""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from experiment.app import power_commands
from experiment.app.engine import Engine, EngineConfig
from experiment.errors import UserError
from experiment.protocol import protocols_dir


def short_study(folder: Path, limits: tuple[float, float] = (2.0, 2.0)) -> Path:
    """The shipped study with its two scenario protocols' time limits cut to ``limits`` seconds."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, full, short in (("power_grid.toml", 90.0, limits[0]),
                              ("infrastructure_monitoring.toml", 400.0, limits[1])):
        text = (protocols_dir() / name).read_text(encoding="utf-8")
        (folder / name).write_text(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {short!r}"),
                                   encoding="utf-8")
    (folder / "study.toml").write_text((protocols_dir() / "study.toml").read_text(encoding="utf-8"),
                                       encoding="utf-8")
    return folder / "study.toml"


def short_pool(folder: Path, participants: int):
    """A power pool of ``participants`` simulated people on :func:`short_study` (3-s trials), built on a
    :func:`thread_engine` whose cache is ``folder / "cache"``."""
    from experiment.app.pool import PoolSpec, build_pool
    from participants.study import load_study

    study = load_study(short_study(folder / "protocols", (3.0, 3.0)))
    spec = PoolSpec(tuple((s.name, Path(s.protocol).read_text()) for s in study.scenarios), study.conditions,
                    study.seed, participants)
    with thread_engine(folder / "cache") as engine:
        return build_pool(engine, spec)


def thread_engine(cache: Path, workers: int = 2) -> Engine:
    """A LocalCluster of ``workers`` threads in this process (127.0.0.1 only), the cache in ``cache``."""
    return Engine(EngineConfig(workers=workers, processes=False, cache_dir=cache, progress=False))


def navstudy(argv: list[str]) -> int:
    """The power commands as the ``navstudy`` dispatcher runs them (exit status; UserError → 2)."""
    parser = argparse.ArgumentParser(prog="navstudy")
    sub = parser.add_subparsers(dest="command", required=True)
    power_commands.register(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"navstudy {args.command}: error: {exc}")
        return 2


@contextlib.contextmanager
def external_cluster(folder: Path) -> Iterator[tuple[str, Path]]:
    """A separately started ``dask scheduler`` (with a scheduler file) and one ``dask worker`` (one thread,
    its working folder ``folder``), both on 127.0.0.1: yields (address, scheduler file). Only the processes
    it started are stopped (SIGTERM, then SIGKILL after 15 s)."""
    exe = Path(sys.executable).with_name("dask")
    dask = str(exe) if exe.exists() else (shutil.which("dask") or pytest.skip("no `dask` command"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address, sched_file = f"tcp://127.0.0.1:{port}", folder / "scheduler.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(folder / "scheduler.log", "w") as slog, open(folder / "worker.log", "w") as wlog:
        procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                                   "--scheduler-file", str(sched_file)], env=env, stdout=subprocess.DEVNULL,
                                  stderr=slog, start_new_session=True)]
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--host",
                                       "127.0.0.1", "--no-dashboard", "--no-nanny"], cwd=folder, env=env,
                                      stdout=subprocess.DEVNULL, stderr=wlog, start_new_session=True))
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        yield address, sched_file
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
