"""The registry's queries and operations: :class:`Registry`, one per data folder.

It holds who took part (pseudonym, enrolment, demographics, consent, withdrawal), each participant's
plan (fixed at enrolment), every trial attempt (planned → running → complete | aborted, with file path
and SHA-256) and the questionnaire answers. Nothing is deleted or overwritten: a re-run is a new attempt
row, a re-taken questionnaire supersedes the old one (which stays, with ``superseded_at`` set).

Every method opens its own connection (:mod:`participants.registry.connection`: checked, configured,
migrated) and every write runs in one ``BEGIN IMMEDIATE`` transaction. An SQLite error inside a query
becomes a :class:`~participants.errors.ParticipantsError` saying what to do
(:func:`participants.registry.advice.explain`).
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from participants.counterbalance import Plan, make_plan, trial_seed
from participants.errors import ParticipantsError
from participants.pseudonyms import validate_pseudonym
from participants.registry import advice, backups
from participants.registry.connection import Opener, lost_registry
from participants.registry.paths import REGISTRY_FILE, has_trial_files, partial_path, trial_relpath
from participants.registry.rows import (
    HANDEDNESS,
    HAPTIC_EXPERIENCE,
    SOURCES,
    Attempt,
    Participant,
    QuestionnaireAnswers,
    QuestionnaireRecord,
    StoredPlan,
    attempt_row,
    json_default,
    normalize_time,
    now_iso,
    participant_row,
    stored_plan_row,
)
from participants.study import Study

_APPEND_NOTE = "note = CASE WHEN note = '' THEN ? ELSE note || '; ' || ? END"


class Registry:
    """The registry of one data folder. Cheap to create; each method opens and closes a connection.

    ``create=True`` makes the folder and the database if they are missing (``participants add``) — but
    not beside existing trial files, whose registry was lost; otherwise a missing registry is a
    :class:`ParticipantsError` naming the path. ``read_only=True`` (the analysis, export, plan, check)
    opens it with SQLite's ``mode=ro``: no migration, no stamping, and any write refused (in a writable
    folder SQLite may still leave its empty ``-wal``/``-shm`` side files; the database is not changed). In a
    folder nobody may write, it reads the file as immutable. Only navstudy's registries are opened
    (:mod:`participants.registry.schema`).
    """

    def __init__(
        self, data_dir: str | Path, *, create: bool = False, read_only: bool = False, timeout: float = 30.0
    ) -> None:
        if create and read_only:
            raise ValueError("a registry cannot be both created and opened read-only")
        self.data_dir = Path(data_dir)
        self.path = self.data_dir / REGISTRY_FILE
        self.timeout = timeout
        self.read_only = read_only
        self._opener = Opener(self.path, timeout, read_only)
        if not self.path.exists():
            if not create:
                raise ParticipantsError(
                    f"no registry at {self.path} (create one with `navstudy participants add --data {self.data_dir}`)"
                )
            if has_trial_files(self.data_dir):
                raise lost_registry(self.path)
            self.data_dir.mkdir(parents=True, exist_ok=True)
        with self.connect():
            pass  # checks, creates / migrates

    # ---- connections

    @contextlib.contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        """A fresh connection for reading (autocommit), closed afterwards."""
        conn = self._opener.open()
        try:
            yield conn
        except sqlite3.Error as exc:
            raise advice.explain(exc, self.path, self.timeout) from None
        finally:
            conn.close()

    @contextlib.contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """A fresh connection inside one ``BEGIN IMMEDIATE`` transaction, committed on success."""
        if self.read_only:
            raise ParticipantsError(f"the registry {self.path} was opened read-only: nothing can be written")
        with self.connect() as conn:
            _refuse_if_damaged(conn, self.path)  # writing into a damaged file would spread the damage
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                if conn.in_transaction:  # SQLite may already have rolled back (e.g. a full disk)
                    with contextlib.suppress(sqlite3.Error):
                        conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    def schema_version(self) -> int:
        with self.connect() as conn:
            return conn.execute("PRAGMA user_version").fetchone()[0]

    def application_id(self) -> int:
        """``PRAGMA application_id`` (:data:`participants.registry.schema.APPLICATION_ID` once stamped)."""
        with self.connect() as conn:
            return conn.execute("PRAGMA application_id").fetchone()[0]

    def integrity_check(self) -> list[str]:
        """SQLite's ``PRAGMA integrity_check`` and ``foreign_key_check``: ``[]`` when all is well, else
        one line per problem found."""
        with self.connect() as conn:
            found = [row[0] for row in conn.execute("PRAGMA integrity_check").fetchall()]
            problems = [] if found == ["ok"] else found
            for row in conn.execute("PRAGMA foreign_key_check").fetchall():
                problems.append(f"row {row[1]} of table {row[0]} refers to a missing row of table {row[2]}")
        return problems

    def backup(self, keep: int = backups.KEEP) -> Path:
        """Copy the registry (SQLite's online backup API) to ``DATA/backups/registry-<UTC time>.sqlite``,
        keep the newest ``keep`` backups, and return the new one."""
        with self.connect() as conn:
            return backups.write_backup(conn, self.data_dir, keep=keep)

    # ---- the study design

    def design(self) -> dict[str, Any] | None:
        """The design (seed, method, conditions, scenarios) fixed at first enrolment, or None."""
        with self.connect() as conn:
            row = conn.execute("SELECT value FROM meta WHERE key = 'design'").fetchone()
        return None if row is None else json.loads(row["value"])

    def protocol_path(self) -> str | None:
        """The study protocol file the data folder was started with (absolute, as recorded), or None."""
        with self.connect() as conn:
            row = conn.execute("SELECT value FROM meta WHERE key = 'protocol'").fetchone()
        return None if row is None else row["value"]

    def _check_design(self, conn: sqlite3.Connection, study: Study, *, store: bool = True) -> None:
        row = conn.execute("SELECT value FROM meta WHERE key = 'design'").fetchone()
        wanted = study.design()
        if row is None:
            if not store:
                return
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('design', ?), ('protocol', ?)",
                (json.dumps(wanted), str(study.path.resolve())),
            )
            return
        stored = json.loads(row["value"])
        for key in ("seed", "counterbalancing", "conditions", "scenarios"):
            if stored.get(key) != wanted[key]:
                raise ParticipantsError(
                    f"{study.path} does not match the study in {self.data_dir}: {key} is {wanted[key]!r} "
                    f"there but {stored.get(key)!r} in the registry (fixed when the first participant was "
                    "enrolled); use the original protocol or a new data folder"
                )

    def check_study(self, study: Study) -> None:
        """Refuse a protocol whose design differs from the one stored at first enrolment (read only)."""
        with self.connect() as conn:
            self._check_design(conn, study, store=False)

    # ---- participants

    def add_participant(
        self,
        study: Study,
        *,
        pseudonym: str | None = None,
        age: int | None = None,
        gender: str | None = None,
        handedness: str | None = None,
        haptic_experience: str | None = None,
        consent_time: str | None = None,
        notes: str = "",
        simulated: bool = False,
        replaces: str | None = None,
    ) -> Participant:
        """Enrol a participant: next enrolment index, pseudonym P01, P02 … unless given, and the plan.

        The plan index is the next free design slot (so the first participant gets Williams row 1, the
        fifth row 1 again, …) — or, with ``replaces``, the slot of that withdrawn participant, so a
        replacement keeps the design balanced. Planned attempt rows (attempt 1 of every trial) are
        created at once, so ``show`` lists the whole schedule.
        """
        values = _checked_demographics(age, gender, handedness, haptic_experience, consent_time)
        if pseudonym is not None:
            validate_pseudonym(pseudonym)
        if replaces is not None:
            validate_pseudonym(replaces, "--replaces pseudonym")
        now = now_iso()
        with self.write() as conn:
            self._check_design(conn, study)
            index = conn.execute("SELECT COALESCE(MAX(enrolment_index), 0) + 1 FROM participants").fetchone()[0]
            pseudonym = self._new_pseudonym(conn, index, pseudonym)
            plan_index = self._free_slot(conn, replaces)
            plan = make_plan(plan_index, study.scenario_names, study.conditions, study.counterbalancing, study.seed)
            conn.execute(
                "INSERT INTO participants (pseudonym, enrolment_index, enrolled_at, consent_time, age, gender, "
                "handedness, haptic_experience, notes, simulated) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (pseudonym, index, now, values["consent_time"], values["age"], values["gender"],
                 values["handedness"], values["haptic_experience"], notes, int(simulated)),
            )  # fmt: skip
            _insert_plan(conn, pseudonym, plan, replaces, now)
            for scenario, position, condition in plan.trials():
                _insert_planned_attempt(conn, study, pseudonym, scenario, position, condition, 1)
            row = conn.execute("SELECT * FROM participants WHERE pseudonym = ?", (pseudonym,)).fetchone()
        return participant_row(row)

    def _new_pseudonym(self, conn: sqlite3.Connection, index: int, pseudonym: str | None) -> str:
        """``pseudonym`` if free (compared ignoring case), or the first free ``P<nn>`` from ``index`` on."""
        if pseudonym is None:
            n = index
            while conn.execute("SELECT 1 FROM participants WHERE pseudonym = ?", (f"P{n:02d}",)).fetchone():
                n += 1
            return f"P{n:02d}"
        if conn.execute("SELECT 1 FROM participants WHERE pseudonym = ? COLLATE NOCASE", (pseudonym,)).fetchone():
            raise ParticipantsError(f"participant {pseudonym} is already registered in {self.data_dir}")
        return pseudonym

    def _free_slot(self, conn: sqlite3.Connection, replaces: str | None) -> int:
        """The next design slot, or the slot of the withdrawn participant ``replaces``."""
        if replaces is None:
            return conn.execute("SELECT COALESCE(MAX(plan_index), 0) + 1 FROM plans").fetchone()[0]
        old = conn.execute(
            "SELECT p.withdrawn, pl.plan_index FROM participants p JOIN plans pl USING (pseudonym) "
            "WHERE p.pseudonym = ?",
            (replaces,),
        ).fetchone()
        if old is None:
            raise ParticipantsError(f"cannot replace {replaces}: no such participant in {self.data_dir}")
        if not old["withdrawn"]:
            raise ParticipantsError(f"cannot replace {replaces}: that participant has not withdrawn")
        taken = conn.execute("SELECT pseudonym FROM plans WHERE replaces = ?", (replaces,)).fetchone()
        if taken is not None:
            raise ParticipantsError(f"cannot replace {replaces}: already replaced by {taken[0]}")
        return old["plan_index"]

    def find(self, pseudonym: str) -> Participant | None:
        with self.connect() as conn:
            row = conn.execute("SELECT * FROM participants WHERE pseudonym = ?", (pseudonym,)).fetchone()
        return None if row is None else participant_row(row)

    def get(self, pseudonym: str) -> Participant:
        """The participant, or a :class:`ParticipantsError` that lists who is registered (or says why
        ``pseudonym`` cannot be one)."""
        validate_pseudonym(pseudonym)
        p = self.find(pseudonym)
        if p is None:
            known = [q.pseudonym for q in self.participants()]
            listed = ", ".join(known) if known else "nobody yet"
            raise ParticipantsError(f"unknown participant {pseudonym!r} in {self.data_dir} (registered: {listed})")
        return p

    def participants(self) -> list[Participant]:
        with self.connect() as conn:
            rows = conn.execute("SELECT * FROM participants ORDER BY enrolment_index").fetchall()
        return [participant_row(r) for r in rows]

    def withdraw(self, pseudonym: str, reason: str, when: str | None = None) -> Participant:
        """Mark a participant withdrawn (their data stay; no further trials are run for them)."""
        if not reason or not reason.strip():
            raise ParticipantsError("a withdrawal needs a reason (--reason); 'not given' is a valid one")
        when = now_iso() if when is None else normalize_time(when, "withdrawal time")
        self.get(pseudonym)
        with self.write() as conn:
            row = conn.execute(
                "SELECT withdrawn, withdrawn_at FROM participants WHERE pseudonym = ?", (pseudonym,)
            ).fetchone()
            if row["withdrawn"]:
                raise ParticipantsError(f"{pseudonym} already withdrew on {row['withdrawn_at']}")
            conn.execute(
                "UPDATE participants SET withdrawn = 1, withdrawn_at = ?, withdrawal_reason = ? WHERE pseudonym = ?",
                (when, reason.strip(), pseudonym),
            )
            row = conn.execute("SELECT * FROM participants WHERE pseudonym = ?", (pseudonym,)).fetchone()
        return participant_row(row)

    # ---- plans

    def plan(self, pseudonym: str) -> StoredPlan:
        with self.connect() as conn:
            row = conn.execute("SELECT * FROM plans WHERE pseudonym = ?", (pseudonym,)).fetchone()
        if row is None:
            self.get(pseudonym)
            raise ParticipantsError(f"{pseudonym} has no plan in {self.data_dir}")  # pragma: no cover
        return stored_plan_row(row)

    def plans(self) -> list[StoredPlan]:
        with self.connect() as conn:
            rows = conn.execute(
                "SELECT pl.* FROM plans pl JOIN participants p USING (pseudonym) ORDER BY p.enrolment_index"
            ).fetchall()
        return [stored_plan_row(r) for r in rows]

    # ---- attempts

    def attempts(self, pseudonym: str | None = None) -> list[Attempt]:
        """Attempts in run order: participant (enrolment), scenario order, position, attempt number."""
        with self.connect() as conn:
            rows = conn.execute(
                "SELECT a.* FROM attempts a WHERE ? IS NULL OR a.pseudonym = ?", (pseudonym, pseudonym)
            ).fetchall()
        enrolment = {p.pseudonym: p.enrolment_index for p in self.participants()}
        orders = {sp.pseudonym: list(sp.plan.scenario_order) for sp in self.plans()}

        def key(a: Attempt) -> tuple:
            order = orders.get(a.pseudonym, [])
            s = order.index(a.scenario) if a.scenario in order else len(order)
            return (enrolment.get(a.pseudonym, 0), s, a.position, a.attempt, a.id)

        return sorted((attempt_row(r) for r in rows), key=key)

    def start_attempt(self, study: Study, pseudonym: str, scenario: str, position: int, condition: str) -> Attempt:
        """Record a new attempt of a trial as ``running`` and return it (with its file path).

        Uses the planned row if there is one, else the next attempt number. The path is never that of an
        existing file (or ``.partial``): a file that the registry does not know about is kept, its row
        marked ``aborted`` with a note, and the next attempt number is used.
        """
        trial = (pseudonym, scenario, condition)
        with self.write() as conn:
            if conn.execute(
                "SELECT 1 FROM attempts WHERE pseudonym = ? AND scenario = ? AND condition = ? AND status = 'complete'",
                trial,
            ).fetchone():
                raise ParticipantsError(f"{pseudonym} has already completed {scenario}/{condition}")
            running = conn.execute(
                "SELECT path FROM attempts WHERE pseudonym = ? AND status = 'running'", (pseudonym,)
            ).fetchone()
            if running is not None:
                raise ParticipantsError(f"{pseudonym} already has a running attempt ({running['path']})")
            now = now_iso()
            while True:
                row = self._planned_row(conn, study, trial, position)
                full = self.data_dir / row["path"]
                if not (full.exists() or partial_path(full).exists()):
                    break
                conn.execute(
                    "UPDATE attempts SET status = 'aborted', ended_at = ?, note = ? WHERE id = ?",
                    (
                        now,
                        "not run: a file not written through this registry was already at this path; kept",
                        row["id"],
                    ),
                )
            conn.execute(
                "UPDATE attempts SET status = 'running', started_at = ?, position = ? WHERE id = ?",
                (now, position, row["id"]),
            )
            return attempt_row(conn.execute("SELECT * FROM attempts WHERE id = ?", (row["id"],)).fetchone())

    def _planned_row(self, conn: sqlite3.Connection, study: Study, trial: tuple[str, str, str], position: int) -> Any:
        """The first planned attempt row of ``trial`` (pseudonym, scenario, condition); one is added (the
        next attempt number) if there is none."""
        pseudonym, scenario, condition = trial
        select = (
            "SELECT * FROM attempts WHERE pseudonym = ? AND scenario = ? AND condition = ? "
            "AND status = 'planned' ORDER BY attempt LIMIT 1"
        )
        row = conn.execute(select, trial).fetchone()
        if row is not None:
            return row
        number = conn.execute(
            "SELECT COALESCE(MAX(attempt), 0) + 1 FROM attempts WHERE pseudonym = ? AND scenario = ? AND condition = ?",
            trial,
        ).fetchone()[0]
        rel = trial_relpath(pseudonym, scenario, position, condition, number)
        if conn.execute("SELECT 1 FROM attempts WHERE path = ?", (rel,)).fetchone():
            # unreachable with paths built by trial_relpath; guards hand-edited registries
            raise ParticipantsError(f"{rel} is already recorded in {self.path}")  # pragma: no cover
        _insert_planned_attempt(conn, study, pseudonym, scenario, position, condition, number)
        return conn.execute(select, trial).fetchone()

    def complete_attempt(
        self, attempt_id: int, sha256: str, result: dict[str, Any] | None = None, note: str = ""
    ) -> Attempt:
        """Mark a running attempt ``complete`` with the SHA-256 of its file and the runner's result."""
        payload = None if result is None else json.dumps(result, default=json_default, sort_keys=True)
        with self.write() as conn:
            cur = conn.execute(
                f"UPDATE attempts SET status = 'complete', sha256 = ?, ended_at = ?, result = ?, {_APPEND_NOTE} "
                "WHERE id = ? AND status = 'running'",
                (sha256, now_iso(), payload, note, note, attempt_id),
            )
            if cur.rowcount != 1:
                raise ParticipantsError(f"attempt {attempt_id} is not running; it cannot be completed")
            return attempt_row(conn.execute("SELECT * FROM attempts WHERE id = ?", (attempt_id,)).fetchone())

    def abort_attempt(self, attempt_id: int, note: str) -> Attempt:
        """Mark a running attempt ``aborted`` (its files stay on disk untouched)."""
        with self.write() as conn:
            cur = conn.execute(
                f"UPDATE attempts SET status = 'aborted', ended_at = ?, {_APPEND_NOTE} "
                "WHERE id = ? AND status = 'running'",
                (now_iso(), note, note, attempt_id),
            )
            if cur.rowcount != 1:
                raise ParticipantsError(f"attempt {attempt_id} is not running; it cannot be aborted")
            return attempt_row(conn.execute("SELECT * FROM attempts WHERE id = ?", (attempt_id,)).fetchone())

    def add_note(self, attempt_id: int, note: str) -> None:
        with self.write() as conn:
            conn.execute(f"UPDATE attempts SET {_APPEND_NOTE} WHERE id = ?", (note, note, attempt_id))

    # ---- questionnaires

    def add_questionnaire(
        self,
        pseudonym: str,
        answers: QuestionnaireAnswers,
        *,
        source: str,
        simulated: bool = False,
        replace: bool = False,
    ) -> QuestionnaireRecord:
        """Store answers (checked by the caller against the study). An existing current questionnaire is
        refused unless ``replace``: then it is kept, marked superseded, and the new one becomes current."""
        if source not in SOURCES:
            raise ParticipantsError(f"questionnaire source {source!r} is not one of {', '.join(SOURCES)}")
        self.get(pseudonym)
        now = now_iso()
        with self.write() as conn:
            old = conn.execute(
                "SELECT id, submitted_at FROM questionnaires WHERE pseudonym = ? AND superseded_at IS NULL",
                (pseudonym,),
            ).fetchone()
            if old is not None:
                if not replace:
                    raise ParticipantsError(
                        f"{pseudonym} already answered the questionnaire ({old['submitted_at']}); use --replace "
                        "to record new answers (the old ones are kept, marked superseded)"
                    )
                conn.execute("UPDATE questionnaires SET superseded_at = ? WHERE id = ?", (now, old["id"]))
            qid = conn.execute(
                "INSERT INTO questionnaires (pseudonym, submitted_at, source, simulated) VALUES (?, ?, ?, ?)",
                (pseudonym, now, source, int(simulated)),
            ).lastrowid
            _insert_answers(conn, qid, answers)
        record = self.questionnaire(pseudonym)
        assert record is not None
        return record

    def questionnaires(
        self, pseudonym: str | None = None, *, include_superseded: bool = False
    ) -> list[QuestionnaireRecord]:
        sql = "SELECT q.* FROM questionnaires q JOIN participants p USING (pseudonym) WHERE 1 = 1"
        params: list[Any] = []
        if pseudonym is not None:
            sql += " AND q.pseudonym = ?"
            params.append(pseudonym)
        if not include_superseded:
            sql += " AND q.superseded_at IS NULL"
        sql += " ORDER BY p.enrolment_index, q.id"
        with self.connect() as conn:
            return [
                QuestionnaireRecord(
                    id=q["id"],
                    pseudonym=q["pseudonym"],
                    submitted_at=q["submitted_at"],
                    source=q["source"],
                    simulated=bool(q["simulated"]),
                    superseded_at=q["superseded_at"],
                    answers=_answers(conn, q["id"]),
                )
                for q in conn.execute(sql, params).fetchall()
            ]

    def questionnaire(self, pseudonym: str) -> QuestionnaireRecord | None:
        """The current (not superseded) questionnaire of a participant, or None."""
        found = self.questionnaires(pseudonym)
        return found[0] if found else None


# --------------------------------------------------------------------------------------------------
# the pieces of the operations above


def _checked_demographics(
    age: int | None, gender: str | None, handedness: str | None, haptic_experience: str | None, consent_time: str | None
) -> dict[str, Any]:
    """The demographics as stored (gender stripped, consent time normalised), or a ParticipantsError."""
    if age is not None and not (0 <= age <= 130):
        raise ParticipantsError(f"age {age} is not valid: expected a whole number of years from 0 to 130")
    if handedness is not None and handedness not in HANDEDNESS:
        raise ParticipantsError(f"handedness {handedness!r} is not one of {', '.join(HANDEDNESS)}")
    if haptic_experience is not None and haptic_experience not in HAPTIC_EXPERIENCE:
        raise ParticipantsError(f"haptic experience {haptic_experience!r} is not one of {', '.join(HAPTIC_EXPERIENCE)}")
    if gender is not None:
        gender = gender.strip() or None
        if gender is not None and len(gender) > 40:
            raise ParticipantsError("gender is longer than 40 characters")
    if consent_time is not None:
        consent_time = normalize_time(consent_time, "consent time")
        if datetime.fromisoformat(consent_time) > datetime.now(UTC) + timedelta(hours=1):  # an hour of clock skew
            raise ParticipantsError(
                f"consent time {consent_time} is in the future (now is {now_iso()}): give the time consent was given"
            )
    return {
        "age": age,
        "gender": gender,
        "handedness": handedness,
        "haptic_experience": haptic_experience,
        "consent_time": consent_time,
    }


def _insert_plan(conn: sqlite3.Connection, pseudonym: str, plan: Plan, replaces: str | None, now: str) -> None:
    conn.execute(
        "INSERT INTO plans (pseudonym, plan_index, method, seed, williams_row, scenario_order, "
        "condition_order, replaces, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            pseudonym,
            plan.plan_index,
            plan.method,
            plan.seed,
            plan.williams_row,
            json.dumps(list(plan.scenario_order)),
            json.dumps({s: list(v) for s, v in plan.condition_order.items()}),
            replaces,
            now,
        ),
    )


def _insert_planned_attempt(
    conn: sqlite3.Connection, study: Study, pseudonym: str, scenario: str, position: int, condition: str, number: int
) -> None:
    conn.execute(
        "INSERT INTO attempts (pseudonym, scenario, condition, position, attempt, path, seed, status) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, 'planned')",
        (
            pseudonym,
            scenario,
            condition,
            position,
            number,
            trial_relpath(pseudonym, scenario, position, condition, number),
            trial_seed(study.seed, pseudonym, scenario, condition, number),
        ),
    )


def _insert_answers(conn: sqlite3.Connection, qid: int | None, answers: QuestionnaireAnswers) -> None:
    for scenario, per in answers.ratings.items():
        for condition, rating in per.items():
            conn.execute(
                "INSERT INTO ratings (questionnaire_id, scenario, condition, rating) VALUES (?, ?, ?, ?)",
                (qid, scenario, condition, int(rating)),
            )
    for scenario, condition in answers.preferred.items():
        conn.execute(
            "INSERT INTO preferences (questionnaire_id, scenario, condition) VALUES (?, ?, ?)",
            (qid, scenario, condition),
        )


def _answers(conn: sqlite3.Connection, qid: int) -> QuestionnaireAnswers:
    ratings: dict[str, dict[str, int]] = {}
    for r in conn.execute(
        "SELECT scenario, condition, rating FROM ratings WHERE questionnaire_id = ? ORDER BY rowid", (qid,)
    ):
        ratings.setdefault(r["scenario"], {})[r["condition"]] = r["rating"]
    preferred = {
        r["scenario"]: r["condition"]
        for r in conn.execute(
            "SELECT scenario, condition FROM preferences WHERE questionnaire_id = ? ORDER BY rowid", (qid,)
        )
    }
    return QuestionnaireAnswers(ratings, preferred)


__all__ = ["Registry"]


def _refuse_if_damaged(conn: sqlite3.Connection, path: Path) -> None:
    """SQLite's ``PRAGMA quick_check`` (milliseconds on a registry): a damaged file is refused before any
    write, with the advice to restore the backup (a corrupt page SQLite reports itself goes the same way)."""
    found = [row[0] for row in conn.execute("PRAGMA quick_check").fetchall()]
    if found != ["ok"]:
        raise advice.damaged(path, f"SQLite's quick check found: {found[0]}" + (
            f" and {len(found) - 1} more problem(s)" if len(found) > 1 else ""))
