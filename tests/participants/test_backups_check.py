"""Backups before each session (SQLite's online backup API, the newest five kept) and
``navstudy participants check`` (integrity check; the registry against the trial files on disk)."""

from __future__ import annotations

import re
import sqlite3
import time

import pytest
from participants_testkit import corrupt_table, fake_run_trial, run_cli

from participants.check import check_data_folder
from participants.errors import ParticipantsError
from participants.registry import APPLICATION_ID, BACKUPS_KEPT, Registry, latest_backup, list_backups
from participants.session import SilentUI, run_session

NAME = re.compile(r"registry-\d{8}T\d{6}\.\d{6}Z\.sqlite")


def test_a_session_backs_up_the_registry_first(registry, study):
    registry.add_participant(study)
    seen = []

    def run_trial(spec, out):  # the backup exists before the first trial runs
        seen.append(list_backups(registry.data_dir))
        return fake_run_trial(spec, out)

    result = run_session(registry.data_dir, "P01", study, run_trial, ui=SilentUI())
    assert seen[0] == [result.backup]
    assert result.backup.parent == registry.data_dir / "backups"
    assert NAME.fullmatch(result.backup.name)
    copy = sqlite3.connect(result.backup)
    assert copy.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert copy.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    # the state before the session: P01 enrolled, nothing run yet
    assert copy.execute("SELECT pseudonym FROM participants").fetchall() == [("P01",)]
    assert copy.execute("SELECT count(*) FROM attempts WHERE status = 'complete'").fetchone()[0] == 0
    copy.close()


def test_only_the_newest_five_backups_are_kept(registry, study):
    registry.add_participant(study)
    made = []
    for i in range(BACKUPS_KEPT + 3):
        with registry.write() as conn:
            conn.execute("INSERT INTO meta (key, value) VALUES (?, 'x')", (f"k{i}",))
        made.append(registry.backup())
        time.sleep(0.001)
    assert BACKUPS_KEPT == 5
    assert list_backups(registry.data_dir) == made[-5:]
    assert latest_backup(registry.data_dir) == made[-1]
    assert sorted(p.name for p in (registry.data_dir / "backups").iterdir()) == sorted(p.name for p in made[-5:])
    newest = sqlite3.connect(made[-1])
    assert newest.execute("SELECT count(*) FROM meta WHERE key LIKE 'k%'").fetchone()[0] == BACKUPS_KEPT + 3


def test_a_backup_that_cannot_be_written_stops_the_session_before_any_trial(registry, study):
    registry.add_participant(study)
    (registry.data_dir / "backups").write_text("a file where the backup folder should be")
    ran = []
    with pytest.raises(ParticipantsError, match=r"cannot back up the registry into .*; the session was not started"):
        run_session(registry.data_dir, "P01", study, lambda s, o: ran.append(s), ui=SilentUI())
    assert ran == []
    assert {a.status for a in registry.attempts("P01")} == {"planned"}


def _done_session(registry, study):
    registry.add_participant(study)
    run_session(registry.data_dir, "P01", study, fake_run_trial, ui=SilentUI())
    return [a for a in registry.attempts("P01") if a.status == "complete"]


def test_check_says_ok_on_a_sound_data_folder(registry, study, capsys):
    _done_session(registry, study)
    assert run_cli(["participants", "check", "--data", str(registry.data_dir)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"registry {registry.path}: schema version 1, application_id 0x4E565354"
    assert out[1] == "integrity check: ok"
    assert out[2] == "attempts: 8 complete, 0 aborted, 0 running, 0 planned; trial files on disk: 8"
    assert out[3].startswith("backups: 1 kept, the latest ")
    assert out[4] == f"ok: the registry is sound and agrees with the trial files in {registry.data_dir}"


def test_check_finds_missing_changed_and_unknown_trial_files(registry, study, capsys):
    done = _done_session(registry, study)
    (registry.data_dir / done[0].path).unlink()
    (registry.data_dir / done[1].path).write_text("changed after the trial")
    stray = registry.data_dir / "trials" / "P01" / "power_grid" / "9_N_a1.mcap"
    stray.write_text("not written through the registry")
    stray_partial = registry.data_dir / "trials" / "P02" / "power_grid" / "1_N_a1.mcap.partial"
    stray_partial.parent.mkdir(parents=True)
    stray_partial.write_text("half")
    assert run_cli(["participants", "check", "--data", str(registry.data_dir)]) == 1
    out = capsys.readouterr().out
    assert f"PROBLEM: {done[0].path}: recorded complete, but the file is missing\n" in out
    assert (
        f"PROBLEM: {done[1].path}: the file's SHA-256 is not the one recorded when the trial completed "
        "(changed since)\n" in out
    )
    assert "PROBLEM: trials/P01/power_grid/9_N_a1.mcap: a trial file on disk that the registry does not know\n" in out
    assert (
        "PROBLEM: trials/P02/power_grid/1_N_a1.mcap.partial: a trial file on disk that the registry does not know"
        in out
    )
    assert f"4 problems found in {registry.data_dir}; if the registry is damaged, restore the latest backup: " in out


def test_check_reports_a_damaged_registry(registry, study, capsys):
    _done_session(registry, study)
    corrupt_table(registry.path, "attempts")
    assert run_cli(["participants", "check", "--data", str(registry.data_dir)]) == 1
    out = capsys.readouterr().out
    assert "PROBLEM: integrity check: " in out or "is damaged (database disk image is malformed)" in out
    report = check_data_folder(registry.data_dir)
    assert not report.ok


def test_check_reports_an_empty_registry_beside_trials(registry, study, capsys):
    _done_session(registry, study)
    registry.path.write_bytes(b"")
    assert run_cli(["participants", "check", "--data", str(registry.data_dir)]) == 1
    out = capsys.readouterr().out
    assert f"PROBLEM: {registry.path} is empty but {registry.data_dir / 'trials'} holds trial files" in out
    assert registry.path.stat().st_size == 0


def test_check_of_a_folder_with_nothing_in_it_is_a_usage_error(tmp_path, capsys):
    assert run_cli(["participants", "check", "--data", str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err == (
        f"navstudy participants check: error: no registry at {tmp_path / 'nowhere' / 'registry.sqlite'} and no "
        f"trial files in {tmp_path / 'nowhere' / 'trials'}: nothing to check\n"
    )


def test_check_changes_nothing(registry, study):
    _done_session(registry, study)
    with registry.connect() as conn:
        conn.execute("PRAGMA application_id = 0")  # an unstamped registry stays unstamped
    before = registry.path.read_bytes()
    assert check_data_folder(registry.data_dir).ok
    assert registry.path.read_bytes() == before
    assert Registry(registry.data_dir, read_only=True).application_id() == 0


def test_check_reports_a_missing_registry_beside_trials(registry, study, capsys):
    _done_session(registry, study)
    registry.path.unlink()
    assert run_cli(["participants", "check", "--data", str(registry.data_dir)]) == 1
    out = capsys.readouterr().out
    assert f"PROBLEM: {registry.path} does not exist but {registry.data_dir / 'trials'} holds trial files" in out
    assert "restore the latest backup: " in out and not registry.path.exists()
