"""A registry is opened only if it is navstudy's, and SQLite's errors become messages that say what to do.

Every damaged, foreign or empty file is generated here in a temporary folder; each case asserts the
message and that nothing was written to the file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
from pathlib import Path

import pytest
from participants_testkit import as_unprivileged, corrupt_table, fake_run_trial, run_cli

from participants.errors import ParticipantsError
from participants.registry import APPLICATION_ID, SCHEMA_VERSION, Registry, latest_backup
from participants.registry.advice import explain
from participants.registry.connection import Opener
from participants.session import SilentUI, run_session


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def refused(data: Path, **kwargs) -> str:
    with pytest.raises(ParticipantsError) as info:
        Registry(data, **kwargs)
    text = str(info.value)
    assert "\n" not in text and "Traceback" not in text
    return text


def with_trial_file(data: Path) -> Path:
    trial = data / "trials" / "P01" / "power_grid" / "1_N_a1.mcap"
    trial.parent.mkdir(parents=True)
    trial.write_bytes(b"\x89MCAP0\r\n")
    return trial


def test_a_new_registry_carries_navstudys_application_id(registry):
    assert APPLICATION_ID == 0x4E565354 == int.from_bytes(b"NVST", "big")
    assert registry.application_id() == APPLICATION_ID
    assert sqlite3.connect(registry.path).execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID


@pytest.mark.parametrize("read_only", [False, True])
def test_another_programs_database_is_refused_and_left_untouched(tmp_path, read_only):
    data = tmp_path / "d"
    data.mkdir()
    conn = sqlite3.connect(data / "registry.sqlite")
    conn.execute("CREATE TABLE notes (x)")
    conn.commit()
    conn.close()
    before = digest(data / "registry.sqlite")
    text = refused(data, read_only=read_only)
    assert text == (
        f"{data / 'registry.sqlite'} is not a navstudy registry (application_id 0, schema version 0, tables: notes; "
        "a navstudy registry has application_id 0x4E565354); it is left untouched — point --data at the study's "
        "data folder"
    )
    assert digest(data / "registry.sqlite") == before
    assert sqlite3.connect(data / "registry.sqlite").execute("SELECT name FROM sqlite_master").fetchall() == [
        ("notes",)
    ]


def test_a_database_with_another_application_id_is_refused_even_with_navstudys_tables(tmp_path, registry):
    with registry.connect() as conn:
        conn.execute("PRAGMA application_id = 1234")
    text = refused(registry.data_dir, create=True)
    assert f"{registry.path} is not a navstudy registry (application_id 0x000004D2;" in text


def test_a_file_that_is_not_sqlite_is_refused(tmp_path):
    data = tmp_path / "d"
    data.mkdir()
    (data / "registry.sqlite").write_text("name,age\nAnna,31\n" * 100)
    before = digest(data / "registry.sqlite")
    for kwargs in ({}, {"read_only": True}):
        text = refused(data, **kwargs)
        assert text.startswith(f"{data / 'registry.sqlite'} is not a navstudy registry (not an SQLite database: ")
    assert digest(data / "registry.sqlite") == before


@pytest.mark.parametrize("kwargs", [{}, {"create": True}, {"read_only": True}])
def test_an_empty_registry_beside_trial_files_is_refused_not_recreated(tmp_path, kwargs):
    data = tmp_path / "d"
    with_trial_file(data)
    (data / "registry.sqlite").write_bytes(b"")
    text = refused(data, **kwargs)
    assert text.startswith(
        f"{data / 'registry.sqlite'} is empty but {data / 'trials'} holds trial files: the registry was lost, and "
        "navstudy does not start a new one over existing trials; no backup exists in "
    )
    assert text.endswith(f"then run `navstudy participants check --data {data}`")
    assert (data / "registry.sqlite").stat().st_size == 0


def test_a_missing_registry_beside_trial_files_is_not_created(tmp_path):
    data = tmp_path / "d"
    with_trial_file(data)
    text = refused(data, create=True)
    assert text.startswith(f"{data / 'registry.sqlite'} does not exist but {data / 'trials'} holds trial files")
    assert not (data / "registry.sqlite").exists()


def test_participants_list_on_an_empty_registry_beside_trials_fails_with_the_message(tmp_path, capsys):
    data = tmp_path / "d"
    with_trial_file(data)
    (data / "registry.sqlite").write_bytes(b"")
    assert run_cli(["participants", "list", "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"navstudy participants list: error: {data / 'registry.sqlite'} is empty but ")
    assert err.count("\n") == 1


def test_an_empty_registry_without_trials_is_a_new_one(tmp_path):
    data = tmp_path / "d"
    data.mkdir()
    (data / "registry.sqlite").write_bytes(b"")
    assert Registry(data).schema_version() == SCHEMA_VERSION


def test_a_registry_from_before_the_application_id_is_accepted_and_stamped_on_a_write_open(registry, study):
    registry.add_participant(study)
    with registry.connect() as conn:
        conn.execute("PRAGMA application_id = 0")  # as navstudy made it before the mark existed
    ro = Registry(registry.data_dir, read_only=True)
    assert [p.pseudonym for p in ro.participants()] == ["P01"]
    assert ro.application_id() == 0  # a read-only open stamps nothing
    assert Registry(registry.data_dir).application_id() == APPLICATION_ID
    assert [p.pseudonym for p in Registry(registry.data_dir).participants()] == ["P01"]


def test_a_newer_schema_is_refused_with_an_upgrade_hint(registry):
    with registry.connect() as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    before = digest(registry.path)
    for kwargs in ({}, {"read_only": True}):
        text = refused(registry.data_dir, **kwargs)
        assert text.startswith(
            f"{registry.path} has schema version {SCHEMA_VERSION + 1}, written by a newer navstudy; this navstudy ("
        )
        assert f"knows versions up to {SCHEMA_VERSION}: upgrade navstudy" in text
        assert "pip install -e ." in text and "navstudy --version" in text
    assert digest(registry.path) == before


def _session(registry, study):
    registry.add_participant(study)
    run_session(registry.data_dir, "P01", study, fake_run_trial, ui=SilentUI())


def test_a_missing_table_names_the_table_and_the_backup_to_restore(registry, study):
    _session(registry, study)
    backup = latest_backup(registry.data_dir)
    with registry.connect() as conn:
        conn.execute("DROP TABLE ratings")
    text = refused(registry.data_dir)
    assert text == (
        f"{registry.path} is damaged (its table ratings is missing): restore the latest backup: with no navstudy "
        f"command running, move {registry.path} and its -wal/-shm files aside and copy {backup} to "
        f"{registry.path}; then run `navstudy participants check --data {registry.data_dir}`"
    )


def test_a_corrupt_page_gives_a_message_and_following_it_restores_the_registry(registry, study, capsys):
    _session(registry, study)
    backup = latest_backup(registry.data_dir)
    corrupt_table(registry.path, "participants")
    for kwargs in ({}, {"read_only": True}):
        with pytest.raises(ParticipantsError) as info:
            Registry(registry.data_dir, **kwargs).participants()
        assert str(info.value).startswith(
            f"{registry.path} is damaged (database disk image is malformed): restore the latest backup: "
        )
        assert f"copy {backup} to {registry.path}" in str(info.value)
    assert run_cli(["participants", "list", "--data", str(registry.data_dir)]) == 2
    assert "is damaged (database disk image is malformed)" in capsys.readouterr().err
    # what the message says: move the registry aside, copy the backup
    for p in registry.data_dir.glob("registry.sqlite*"):
        p.rename(p.with_name(p.name + ".damaged"))
    shutil.copy(backup, registry.path)
    assert [p.pseudonym for p in Registry(registry.data_dir).participants()] == ["P01"]


def test_a_locked_registry_says_to_wait(registry, study):
    blocker = sqlite3.connect(registry.path, isolation_level=None)
    blocker.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(ParticipantsError) as info:
            Registry(registry.data_dir, timeout=0.2).add_participant(study)
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
    assert str(info.value) == (
        f"{registry.path} is locked by another process (waited 0.2 s; database is locked): wait for the other "
        "navstudy command (e.g. a running session) to finish and try again; if none is running, run "
        f"`navstudy participants check --data {registry.data_dir}`"
    )
    assert registry.participants() == []


def test_a_full_disk_records_nothing_and_says_what_to_do(registry, study, monkeypatch):
    registry.add_participant(study)
    connect = Opener._connect

    def no_room(self, uri_query=None):  # the disk is full: not one page more
        conn = connect(self, uri_query)
        pages = conn.execute("PRAGMA page_count").fetchone()[0]
        conn.execute(f"PRAGMA max_page_count = {pages}")
        return conn

    monkeypatch.setattr(Opener, "_connect", no_room)
    with pytest.raises(ParticipantsError) as info:
        for _ in range(50):
            registry.add_participant(study, notes="x" * 2000)
    assert str(info.value).startswith(f"cannot write {registry.path}: the disk is full (database or disk is full)")
    check = f"`navstudy participants check --data {registry.data_dir}`"
    assert str(info.value).endswith(f"this command recorded nothing — free some space, then run {check}")
    monkeypatch.undo()
    people = registry.participants()
    assert len(people) == 1 + sum(p.notes == "x" * 2000 for p in people)  # whole participants only
    assert all(len(registry.attempts(p.pseudonym)) == 8 for p in people)
    assert registry.integrity_check() == []


def test_a_registry_that_cannot_be_written_says_so(world_readable_dir, registry, study):
    folder = world_readable_dir / "data"
    shutil.copytree(registry.data_dir, folder)
    os.chmod(folder / "registry.sqlite", 0o444)
    os.chmod(folder, 0o777)
    status, value = as_unprivileged(lambda: Registry(folder).add_participant(study))
    assert status == "error"
    assert value.startswith(f"ParticipantsError: {folder / 'registry.sqlite'} cannot be written (attempt to write a ")
    assert "make it and its folder writable" in value


@pytest.mark.parametrize(
    ("error", "start"),
    [
        (sqlite3.DatabaseError("database disk image is malformed"), "{path} is damaged (database disk image is"),
        (sqlite3.OperationalError("no such table: attempts"), "{path} is damaged (no such table: attempts)"),
        (sqlite3.OperationalError("database is locked"), "{path} is locked by another process (database is locked)"),
        (sqlite3.OperationalError("attempt to write a readonly database"), "{path} cannot be written (attempt"),
        (sqlite3.OperationalError("database or disk is full"), "cannot write {path}: the disk is full"),
        (sqlite3.OperationalError("disk I/O error"), "cannot read or write {path}: input/output error"),
        (sqlite3.DatabaseError("file is not a database"), "{path} is not a navstudy registry (not an SQLite"),
        (sqlite3.OperationalError("something new"), "{path}: SQLite error (OperationalError: something new); run"),
    ],
)
def test_every_kind_of_sqlite_error_gets_advice(tmp_path, error, start):
    path = tmp_path / "registry.sqlite"
    text = str(explain(error, path))
    assert text.startswith(start.format(path=path))
    assert "\n" not in text
