"""Hostile registries beside a study's trial files, through the commands that open them: each state is
refused with one message that says what to do (restore the backup, run the check, upgrade, wait), and the
file is left as it was — or, where the command can go on safely (a reader beside a writer's lock), it does.
The registry's own tests (every state on the Python API, backups, the check) are
tests/participants/test_registry_damage.py and test_backups_check.py; this is the command-line outcome."""

from __future__ import annotations

import contextlib
import hashlib
import io
import sqlite3
from pathlib import Path

import pytest
from hostilekit import accepted, refused
from participants_testkit import corrupt_table

from participants.registry import SCHEMA_VERSION
from participants.registry.connection import Opener
from participants.registry.store import Registry


def _empty(reg):
    reg.write_bytes(b"")


def _foreign(reg):
    reg.unlink()
    conn = sqlite3.connect(reg)
    conn.execute("CREATE TABLE notes (x)")
    conn.commit()
    conn.close()


def _text(reg):
    reg.write_text("name,age\nAnna,31\n" * 100)


def _newer(reg):
    conn = sqlite3.connect(reg)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.commit()
    conn.close()


def _older(reg):  # as navstudy made it before the application id existed
    conn = sqlite3.connect(reg)
    conn.execute("PRAGMA application_id = 0")
    conn.commit()
    conn.close()


def _drop(reg):
    conn = sqlite3.connect(reg)
    conn.execute("DROP TABLE questionnaires")
    conn.commit()
    conn.close()


def _truncate(reg):
    reg.write_bytes(reg.read_bytes()[: reg.stat().st_size // 2])


NEWER = f"has schema version {SCHEMA_VERSION + 1}, written by a newer navstudy"
STATES = {
    # state: (make it, {command: needles, or "ok"})
    "empty": (_empty, dict.fromkeys(("list", "add", "report", "session"),
                                    ["is empty but", "holds trial files: the registry was lost"])),
    "another-programs-database": (_foreign, dict.fromkeys(
        ("list", "add", "report", "session"),
        ["is not a navstudy registry (application_id 0, schema version 0, tables: notes", "left untouched"])),
    "not-sqlite": (_text, dict.fromkeys(("list", "add", "report", "session"),
                                        ["is not a navstudy registry (not an SQLite database"])),
    "newer": (_newer, dict.fromkeys(("list", "add", "report", "session"), [NEWER, "upgrade navstudy"])),
    "older": (_older, dict.fromkeys(("list", "add", "report", "session"), "ok")),
    "corrupt-page": (lambda reg: corrupt_table(reg, "attempts"), {
        "list": ["is damaged (database disk image is malformed)", "participants check"],
        "add": ["is damaged (database disk image is malformed)"],
        "report": ["is damaged (database disk image is malformed)", "The analysis needs the registry"],
        "session": ["is damaged (database disk image is malformed)"]}),
    "table-missing": (_drop, dict.fromkeys(("list", "add", "report", "session"),
                                           ["is damaged (its table questionnaires is missing)"])),
    "truncated": (_truncate, dict.fromkeys(("list", "add", "report", "session"), ["is damaged"])),
    "missing": (lambda reg: reg.unlink(), {
        "list": ["no registry at"], "session": ["no registry at"],
        "add": ["does not exist but", "holds trial files: the registry was lost"],
        "report": "ok"}),  # the trial files alone, with the caveat (test_hostile_report.py)
}
COMMANDS = {
    "list": lambda data: ["participants", "list", "--data", data],
    "add": lambda data: ["participants", "add", "--data", data],
    "report": lambda data: ["report", data, "--out", data.parent / "rep"],
    "session": lambda data: ["session", "P01", "--data", data, "--silent"],
}


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("state", list(STATES))
def test_a_hostile_registry_through_the_commands(cli, study_copy, monkeypatch, state, command):
    monkeypatch.setattr("analysis.report.build.draw_figures", lambda *a, **k: None)
    reg = study_copy / "registry.sqlite"
    make, expected = STATES[state]
    make(reg)
    before = _digest(reg)
    o = cli(*COMMANDS[command](study_copy))
    if expected[command] == "ok":
        accepted(o)
        return
    refused(o, str(reg) if state != "missing" or command != "list" else "registry.sqlite", *expected[command])
    assert _digest(reg) == before, "the registry was changed"


def test_a_locked_registry_is_read_but_not_written_until_the_lock_is_gone(cli, study_copy, monkeypatch):
    monkeypatch.setitem(Registry.__init__.__kwdefaults__, "timeout", 0.2)
    reg = study_copy / "registry.sqlite"
    blocker = sqlite3.connect(reg, isolation_level=None)
    blocker.execute("BEGIN EXCLUSIVE")
    try:
        accepted(cli("participants", "list", "--data", study_copy), "P01")
        refused(cli("participants", "add", "--data", study_copy),
                f"{reg} is locked by another process (waited 0.2 s", "wait for the other navstudy command")
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
    accepted(cli("participants", "add", "--data", study_copy), "registered P06")


def test_a_full_disk_records_nothing_and_says_what_to_do(cli, study_copy, monkeypatch):
    connect = Opener._connect

    def no_room(self, uri_query=None):  # not one page more
        conn = connect(self, uri_query)
        conn.execute(f"PRAGMA max_page_count = {conn.execute('PRAGMA page_count').fetchone()[0]}")
        return conn

    monkeypatch.setattr(Opener, "_connect", no_room)
    refused(cli("participants", "add", "--data", study_copy, "--notes", "x" * 50_000),
            "the disk is full", "this command recorded nothing")
    monkeypatch.undo()
    assert "P06" not in accepted(cli("participants", "list", "--data", study_copy))


def test_a_registry_that_cannot_be_written_says_so(cli, good_study, tmp_path):
    """Run where file permissions apply: as 'nobody' when this runs as root (a file's mode does not stop root)."""
    import os
    import shutil
    import tempfile

    from participants_testkit import as_unprivileged

    from experiment.app.cli import main

    warm = tmp_path / "warm"  # every module the command needs, imported here: 'nobody' cannot read /root
    shutil.copytree(good_study.data, warm, ignore=shutil.ignore_patterns("report", "backups", "trials"))
    accepted(cli("participants", "add", "--data", warm))
    base = Path(tempfile.mkdtemp(prefix="navstudy-hostile-"))
    try:
        os.chmod(base, 0o755)
        data = base / "DATA"
        shutil.copytree(good_study.data, data, ignore=shutil.ignore_patterns("report", "backups"))
        for p in (data, *data.rglob("*")):
            os.chmod(p, 0o777 if p.is_dir() else 0o644)
        os.chmod(data / "registry.sqlite", 0o444)
        before = _digest(data / "registry.sqlite")
        def add():
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                return main(["participants", "add", "--data", str(data)]), err.getvalue()

        status, value = as_unprivileged(add)
        assert status == "ok" and value[0] == 2, value
        assert value[1].startswith(f"navstudy participants add: error: {data / 'registry.sqlite'} cannot be written")
        assert "make it and its folder writable" in value[1] and "Traceback" not in value[1]
        assert _digest(data / "registry.sqlite") == before
    finally:
        shutil.rmtree(base)
