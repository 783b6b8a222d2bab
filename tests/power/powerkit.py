"""Shared helpers of the power tests: a study with very short trials, an in-process engine, the CLI."""

from __future__ import annotations

import argparse
from pathlib import Path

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
