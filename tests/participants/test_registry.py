from __future__ import annotations

import multiprocessing
import sqlite3

import pytest
from participants_testkit import STUDY_FILE, as_unprivileged, simultaneously_on_fresh_folders, write_study

from participants.errors import ParticipantsError
from participants.registry import SCHEMA_VERSION, Registry, schema, trial_relpath
from participants.registry.connection import retry_while_locked
from participants.study import load_study


def test_registry_is_wal_with_foreign_keys_and_schema_version(registry):
    assert registry.path.name == "registry.sqlite"
    assert registry.schema_version() == SCHEMA_VERSION == 1
    with registry.connect() as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert conn.execute("PRAGMA busy_timeout").fetchone()[0] == 30000
        with pytest.raises(sqlite3.IntegrityError):  # foreign keys enforced
            conn.execute(
                "INSERT INTO attempts (pseudonym, scenario, condition, position, attempt, path, seed, status) "
                "VALUES ('P99', 's', 'N', 1, 1, 'x', 1, 'planned')"
            )


def test_missing_registry_and_newer_schema_are_refused(tmp_path, registry):
    with pytest.raises(ParticipantsError) as info:
        Registry(tmp_path / "nowhere")
    assert str(info.value) == (
        f"no registry at {tmp_path / 'nowhere' / 'registry.sqlite'} (create one with `navstudy participants add "
        f"--data {tmp_path / 'nowhere'}`)"
    )
    with registry.connect() as conn:
        conn.execute("PRAGMA user_version = 7")
    with pytest.raises(ParticipantsError, match="has schema version 7, written by a newer navstudy"):
        Registry(registry.data_dir)


def test_enrolment_assigns_pseudonyms_indices_and_plans(registry, study):
    p1 = registry.add_participant(study, age=31, gender="f", handedness="right", haptic_experience="none")
    p2 = registry.add_participant(study, pseudonym="P07")
    p3 = registry.add_participant(study)
    assert [(p.pseudonym, p.enrolment_index) for p in (p1, p2, p3)] == [("P01", 1), ("P07", 2), ("P03", 3)]
    assert registry.get("P01").age == 31
    plan = registry.plan("P07").plan
    assert (plan.plan_index, plan.williams_row, plan.method, plan.seed) == (2, 1, "williams", study.seed)
    assert plan.scenario_order == ("infrastructure_monitoring", "power_grid")
    attempts = registry.attempts("P07")
    assert len(attempts) == 8 and {a.status for a in attempts} == {"planned"}
    first = attempts[0]
    assert first.scenario == "infrastructure_monitoring" and first.position == 1 and first.attempt == 1
    assert first.path == trial_relpath("P07", first.scenario, 1, first.condition, 1)
    assert first.path == f"trials/P07/infrastructure_monitoring/1_{first.condition}_a1.mcap"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"pseudonym": "Anna Smith"}, "pseudonym 'Anna Smith' is not valid"),
        ({"age": 200}, "age 200 is not valid: expected a whole number of years from 0 to 130"),
        ({"handedness": "both"}, "handedness 'both' is not one of left, right, ambidextrous"),
        ({"haptic_experience": "lots"}, "haptic experience 'lots' is not one of none, some, expert"),
        ({"consent_time": "yesterday"}, "consent time 'yesterday' is not an ISO 8601 time"),
    ],
)
def test_bad_demographics_are_refused(registry, study, kwargs, message):
    with pytest.raises(ParticipantsError, match=message):
        registry.add_participant(study, **kwargs)
    assert registry.participants() == []


def test_duplicate_pseudonym_and_changed_design_are_refused(registry, study, tmp_path):
    registry.add_participant(study, pseudonym="P01")
    with pytest.raises(ParticipantsError, match="participant p01 is already registered"):
        registry.add_participant(study, pseudonym="p01")
    other = write_study(tmp_path, STUDY_FILE.read_text().replace("seed = 20200531", "seed = 1"), "other.toml")
    with pytest.raises(ParticipantsError) as info:
        registry.add_participant(load_study(other))
    assert "seed is 1 there but 20200531 in the registry" in str(info.value)


def test_withdraw_and_replacement_keeps_the_slot(registry, study):
    for _ in range(3):
        registry.add_participant(study)
    w = registry.withdraw("P02", "felt unwell")
    assert w.withdrawn and w.withdrawal_reason == "felt unwell" and w.withdrawn_at
    with pytest.raises(ParticipantsError, match="P02 already withdrew on"):
        registry.withdraw("P02", "again")
    with pytest.raises(ParticipantsError, match="cannot replace P01: that participant has not withdrawn"):
        registry.add_participant(study, replaces="P01")
    r = registry.add_participant(study, replaces="P02")
    assert r.pseudonym == "P04" and registry.plan("P04").plan == registry.plan("P02").plan
    assert registry.plan("P04").replaces == "P02"
    with pytest.raises(ParticipantsError, match="already replaced by P04"):
        registry.add_participant(study, replaces="P02")
    assert registry.add_participant(study).pseudonym == "P05"
    assert registry.plan("P05").plan.plan_index == 4
    # nothing of the withdrawn participant is deleted
    assert len(registry.attempts("P02")) == 8


def _enrol_many(data, n, barrier, out):
    study = load_study(STUDY_FILE)
    barrier.wait()
    reg = Registry(data, create=True, timeout=30)
    names = []
    for _ in range(n):
        p = reg.add_participant(study, age=30)
        names.append(p.pseudonym)
        a = reg.start_attempt(study, p.pseudonym, *reg.plan(p.pseudonym).plan.trials()[0])
        reg.complete_attempt(a.id, "0" * 64, {"x": 1})
    out.put(names)


def test_two_processes_on_one_fresh_data_folder(tmp_path):
    ctx = multiprocessing.get_context("fork")
    data = tmp_path / "shared"
    barrier = ctx.Barrier(2)
    out = ctx.Queue()
    procs = [ctx.Process(target=_enrol_many, args=(data, 8, barrier, out)) for _ in range(2)]
    for p in procs:
        p.start()
    names = [out.get(timeout=60), out.get(timeout=60)]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    reg = Registry(data)
    people = reg.participants()
    assert sorted(x for group in names for x in group) == sorted(p.pseudonym for p in people)
    assert [p.enrolment_index for p in people] == list(range(1, 17))
    assert sorted(sp.plan.plan_index for sp in reg.plans()) == list(range(1, 17))
    assert sum(a.status == "complete" for a in reg.attempts()) == 16
    assert len(reg.attempts()) == 16 * 8
    with reg.connect() as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []


def _open_fresh(folder):
    Registry(folder, create=True, timeout=30)
    return "ok"


def test_many_processes_opening_a_fresh_registry_at_once_all_succeed(tmp_path):
    # SQLite refuses the switch to WAL with an immediate "database is locked" (no busy wait) when
    # another connection is open on the new file; without the retry, ~2 % of these opens failed.
    assert simultaneously_on_fresh_folders(_open_fresh, tmp_path, rounds=25) == ["ok"] * 100


def test_locked_retry_gives_up_at_the_timeout_and_passes_other_errors_through(tmp_path):
    reg = Registry(tmp_path / "d", create=True, timeout=0.2)
    calls = []

    def locked_twice():
        calls.append(1)
        if len(calls) <= 2:
            raise sqlite3.OperationalError("database is locked")

    retry_while_locked(locked_twice, reg.timeout)
    assert len(calls) == 3

    def always_locked():
        raise sqlite3.OperationalError("database is locked")

    with pytest.raises(sqlite3.OperationalError, match="locked"):
        retry_while_locked(always_locked, reg.timeout)

    def other_error():
        calls.append(1)
        raise sqlite3.OperationalError("no such table: x")

    calls.clear()
    with pytest.raises(sqlite3.OperationalError, match="no such table"):
        retry_while_locked(other_error, reg.timeout)
    assert len(calls) == 1


def test_read_only_registry_reads_and_refuses_writes(tmp_path, registry):
    study = load_study(STUDY_FILE)
    registry.add_participant(study, age=30)
    ro = Registry(registry.data_dir, read_only=True)
    assert [p.pseudonym for p in ro.participants()] == [p.pseudonym for p in registry.participants()]
    with pytest.raises(ParticipantsError, match="opened read-only: nothing can be written"):
        ro.add_participant(study)
    with ro.connect() as conn, pytest.raises(sqlite3.OperationalError, match="readonly"):
        conn.execute("DELETE FROM participants")  # SQLite itself refuses, not only our wrapper
    assert len(registry.participants()) == 1
    with pytest.raises(ParticipantsError, match="no registry at"):
        Registry(tmp_path / "nowhere", read_only=True)
    with pytest.raises(ValueError, match="both created and opened read-only"):
        Registry(tmp_path / "x", create=True, read_only=True)


def test_read_only_registry_does_not_migrate_an_old_one(registry, monkeypatch):
    # a navstudy with a second migration meets this version-1 registry
    monkeypatch.setattr(schema, "MIGRATIONS", [*schema.MIGRATIONS, ["CREATE TABLE extra (x INTEGER)"]])
    monkeypatch.setattr(schema, "SCHEMA_VERSION", 2)
    with pytest.raises(ParticipantsError, match="needs upgrading to 2, which a read-only reader does not do"):
        Registry(registry.data_dir, read_only=True)
    assert sqlite3.connect(registry.path).execute("PRAGMA user_version").fetchone()[0] == 1
    assert Registry(registry.data_dir).schema_version() == 2  # a read-write open migrates
    with registry.connect() as conn:
        assert conn.execute("SELECT count(*) FROM extra").fetchone()[0] == 0


def _read_only_folder(base, registry, *, with_unmerged_wal: bool):
    import os
    import shutil

    study = load_study(STUDY_FILE)
    registry.add_participant(study, age=30)
    folder = base / "archived"
    folder.mkdir()
    if with_unmerged_wal:  # a copy taken while a writer had changes in the WAL
        conn = sqlite3.connect(registry.path, isolation_level=None)
        conn.execute("PRAGMA wal_autocheckpoint = 0")
        conn.execute("INSERT INTO meta (key, value) VALUES ('x', 'y')")
        shutil.copy(registry.path.with_name("registry.sqlite-wal"), folder / "registry.sqlite-wal")
        shutil.copy(registry.path, folder / "registry.sqlite")
        conn.close()
    else:
        shutil.copy(registry.path, folder / "registry.sqlite")
    for p in (folder, *folder.iterdir()):
        os.chmod(p, 0o555 if p.is_dir() else 0o444)
    return folder


def test_read_only_registry_in_a_folder_nobody_may_write(world_readable_dir, registry):
    folder = _read_only_folder(world_readable_dir, registry, with_unmerged_wal=False)
    status, value = as_unprivileged(lambda: [p.pseudonym for p in Registry(folder, read_only=True).participants()])
    assert (status, value) == ("ok", ["P01"])
    assert sorted(p.name for p in folder.iterdir()) == ["registry.sqlite"]  # nothing written there


def test_read_only_registry_with_unmerged_changes_in_an_unwritable_folder_says_so(world_readable_dir, registry):
    folder = _read_only_folder(world_readable_dir, registry, with_unmerged_wal=True)
    status, value = as_unprivileged(lambda: Registry(folder, read_only=True).participants())
    assert status == "error"
    assert "its folder is not writable and registry.sqlite-wal holds changes not yet merged" in value
