"""Helpers for the participants tests: the shipped study file, a fake trial runner, a CLI driver."""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
from pathlib import Path

import pytest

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


def as_unprivileged(fn):
    """Run ``fn()`` where file permissions apply: here if not root, else in a forked child as 'nobody'.
    Returns ("ok", value) or ("error", message)."""
    import pickle

    def call():
        try:
            return ("ok", fn())
        except Exception as exc:  # reported to the caller, which asserts on it
            return ("error", f"{type(exc).__name__}: {exc}")

    if os.geteuid() != 0:
        return call()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: drop to nobody, answer through the pipe
        os.close(r)
        try:
            os.setgid(65534)
            os.setuid(65534)
        except OSError as exc:
            out = ("cannot drop privileges", str(exc))
        else:
            out = call()
        os.write(w, pickle.dumps(out))
        os._exit(0)
    os.close(w)
    data = b""
    while chunk := os.read(r, 65536):
        data += chunk
    os.waitpid(pid, 0)
    out = pickle.loads(data)
    if out[0] == "cannot drop privileges":
        pytest.skip(f"running as root and cannot become 'nobody' to test file permissions: {out[1]}")
    return out


def corrupt_table(path: Path, table: str) -> None:
    """Overwrite the root page of ``table`` with noise (the file stays an SQLite database)."""
    conn = sqlite3.connect(path)
    root = conn.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()[0]
    size = conn.execute("PRAGMA page_size").fetchone()[0]
    conn.close()
    assert not path.with_name(path.name + "-wal").exists()  # everything is in the main file
    with open(path, "r+b") as f:
        f.seek((root - 1) * size)
        f.write(bytes(range(256)) * (size // 256))
