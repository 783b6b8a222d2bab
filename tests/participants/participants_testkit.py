"""Helpers for the participants tests: the shipped study file, a fake trial runner, a CLI driver."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from participants import cli as pcli
from participants.registry import partial_path

REPO = Path(__file__).resolve().parents[2]
STUDY_FILE = REPO / "protocols" / "study.toml"
SCENARIO_FILES = ("power_grid.toml", "infrastructure_monitoring.toml")


def write_study(folder: Path, text: str, name: str = "study.toml") -> Path:
    """A study file with ``text`` in ``folder``, beside copies of the shipped scenario protocols it names."""
    folder.mkdir(parents=True, exist_ok=True)
    for scenario in SCENARIO_FILES:
        (folder / scenario).write_text((STUDY_FILE.parent / scenario).read_text())
    path = folder / name
    path.write_text(text)
    return path


def fake_run_trial(spec, out: Path) -> dict:
    """Writes NAME.mcap.partial, then renames it, like the real trial runner; returns fake metrics."""
    part = partial_path(out)
    part.write_text(json.dumps({"pseudonym": spec.pseudonym, "seed": spec.seed, "condition": spec.condition}))
    os.replace(part, out)
    return {"completion_time_normalized": 0.5, "lambda_min_info_mean": 1.0, "switches_activated": 4}


class Recorder:
    """A run_trial that records the specs it was called with."""

    def __init__(self) -> None:
        self.specs = []

    def __call__(self, spec, out: Path) -> dict:
        self.specs.append(spec)
        return fake_run_trial(spec, out)


def run_cli(argv: list[str]) -> int:
    """Parse with only this package's commands registered, and run."""
    parser = argparse.ArgumentParser(prog="navstudy")
    sub = parser.add_subparsers(dest="command")
    pcli.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def _at_the_barrier(fn, folder, barrier, out):
    barrier.wait()
    try:
        out.put(fn(folder))
    except Exception as exc:  # reported to the parent, which asserts on it
        out.put(repr(exc))


def simultaneously_on_fresh_folders(fn, base: Path, *, rounds: int, processes: int = 4) -> list:
    """Run ``fn(folder)`` in ``processes`` forked processes released together, on a fresh folder each
    round; returns what every call returned (or the repr of what it raised), in no particular order."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    results = []
    for round_ in range(rounds):
        barrier, out = ctx.Barrier(processes), ctx.Queue()
        folder = base / f"r{round_}"
        procs = [ctx.Process(target=_at_the_barrier, args=(fn, folder, barrier, out)) for _ in range(processes)]
        for p in procs:
            p.start()
        results += [out.get(timeout=120) for _ in procs]
        for p in procs:
            p.join(timeout=60)
    return results
