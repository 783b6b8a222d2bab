"""The registry's database schema: its DDL, its version, its migrations and its identity mark.

Identity: a navstudy registry carries :data:`APPLICATION_ID` in SQLite's header
(``PRAGMA application_id``; 0x4E565354, the ASCII bytes ``NVST``). It is written with the first
migration, so every registry navstudy creates has it; one made before the mark existed (application id 0,
but navstudy's tables and a schema version ≥ 1) is still accepted and stamped on its first read-write open.
Anything else — another program's database, a file with other tables — is refused, never written to.

Schema versions: ``PRAGMA user_version`` is the number of applied entries of :data:`MIGRATIONS`; a
read-write open applies the missing ones in one ``BEGIN IMMEDIATE`` transaction (:func:`migrate`); a
registry from a newer navstudy is refused (:func:`refusal`).
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from participants.errors import ParticipantsError

#: ``PRAGMA application_id`` of a navstudy registry: 0x4E565354 = b"NVST" (1314280276).
APPLICATION_ID = 0x4E565354

_V1 = [
    """CREATE TABLE meta (
        key TEXT PRIMARY KEY,
        value TEXT NOT NULL
    )""",
    """CREATE TABLE participants (
        pseudonym TEXT PRIMARY KEY,
        enrolment_index INTEGER NOT NULL UNIQUE CHECK (enrolment_index >= 1),
        enrolled_at TEXT NOT NULL,
        consent_time TEXT,
        age INTEGER CHECK (age IS NULL OR age BETWEEN 0 AND 130),
        gender TEXT,
        handedness TEXT CHECK (handedness IS NULL OR handedness IN ('left', 'right', 'ambidextrous')),
        haptic_experience TEXT
            CHECK (haptic_experience IS NULL OR haptic_experience IN ('none', 'some', 'expert')),
        notes TEXT NOT NULL DEFAULT '',
        withdrawn INTEGER NOT NULL DEFAULT 0 CHECK (withdrawn IN (0, 1)),
        withdrawn_at TEXT,
        withdrawal_reason TEXT,
        simulated INTEGER NOT NULL DEFAULT 0 CHECK (simulated IN (0, 1))
    )""",
    """CREATE TABLE plans (
        pseudonym TEXT PRIMARY KEY REFERENCES participants(pseudonym),
        plan_index INTEGER NOT NULL CHECK (plan_index >= 1),
        method TEXT NOT NULL CHECK (method IN ('williams', 'random')),
        seed INTEGER NOT NULL,
        williams_row INTEGER,
        scenario_order TEXT NOT NULL,
        condition_order TEXT NOT NULL,
        replaces TEXT REFERENCES participants(pseudonym),
        created_at TEXT NOT NULL
    )""",
    """CREATE TABLE attempts (
        id INTEGER PRIMARY KEY,
        pseudonym TEXT NOT NULL REFERENCES participants(pseudonym),
        scenario TEXT NOT NULL,
        condition TEXT NOT NULL,
        position INTEGER NOT NULL CHECK (position >= 1),
        attempt INTEGER NOT NULL CHECK (attempt >= 1),
        path TEXT NOT NULL UNIQUE,
        seed INTEGER NOT NULL,
        status TEXT NOT NULL CHECK (status IN ('planned', 'running', 'complete', 'aborted')),
        sha256 TEXT,
        started_at TEXT,
        ended_at TEXT,
        note TEXT NOT NULL DEFAULT '',
        result TEXT,
        UNIQUE (pseudonym, scenario, condition, attempt),
        CHECK (status != 'complete' OR sha256 IS NOT NULL)
    )""",
    # at most one complete attempt per trial, and one running attempt per participant
    """CREATE UNIQUE INDEX attempts_one_complete ON attempts(pseudonym, scenario, condition)
        WHERE status = 'complete'""",
    "CREATE UNIQUE INDEX attempts_one_running ON attempts(pseudonym) WHERE status = 'running'",
    """CREATE TABLE questionnaires (
        id INTEGER PRIMARY KEY,
        pseudonym TEXT NOT NULL REFERENCES participants(pseudonym),
        submitted_at TEXT NOT NULL,
        source TEXT NOT NULL CHECK (source IN ('terminal', 'csv', 'simulated', 'api')),
        simulated INTEGER NOT NULL CHECK (simulated IN (0, 1)),
        superseded_at TEXT
    )""",
    """CREATE UNIQUE INDEX questionnaires_one_current ON questionnaires(pseudonym)
        WHERE superseded_at IS NULL""",
    """CREATE TABLE ratings (
        questionnaire_id INTEGER NOT NULL REFERENCES questionnaires(id),
        scenario TEXT NOT NULL,
        condition TEXT NOT NULL,
        rating INTEGER NOT NULL CHECK (rating >= 0),
        PRIMARY KEY (questionnaire_id, scenario, condition)
    )""",
    """CREATE TABLE preferences (
        questionnaire_id INTEGER NOT NULL REFERENCES questionnaires(id),
        scenario TEXT NOT NULL,
        condition TEXT NOT NULL,
        PRIMARY KEY (questionnaire_id, scenario)
    )""",
]

#: Each entry migrates schema version i to i + 1 (a list of SQL statements). Append, never edit.
MIGRATIONS: list[list[str]] = [_V1]
SCHEMA_VERSION = len(MIGRATIONS)
#: The tables every registry of schema version ≥ 1 has (a later migration may add, never remove).
TABLES = frozenset({"meta", "participants", "plans", "attempts", "questionnaires", "ratings", "preferences"})
#: The tables whose presence marks a registry made before :data:`APPLICATION_ID` existed.
CORE_TABLES = frozenset({"meta", "participants", "attempts"})


@dataclass(frozen=True)
class Header:
    """What a database file says about itself: its application id, schema version and table names."""

    application_id: int
    user_version: int
    tables: frozenset[str]

    @property
    def blank(self) -> bool:
        """A new file (0 bytes, or SQLite's header only): nothing in it yet."""
        return self.application_id == 0 and self.user_version == 0 and not self.tables

    @property
    def unstamped(self) -> bool:
        """A navstudy registry made before the application id existed."""
        return self.application_id == 0 and self.user_version >= 1 and self.tables >= CORE_TABLES

    @property
    def ours(self) -> bool:
        return self.application_id == APPLICATION_ID or self.unstamped


def read_header(conn: sqlite3.Connection) -> Header:
    """Read the header fields and the table names (raises ``sqlite3.DatabaseError`` on a foreign file).

    One statement, so one snapshot: read as three, another process's first migration could commit in
    between (no id, version 0, yet navstudy's tables — neither new nor navstudy's).
    """
    app, version, names = conn.execute(
        "SELECT (SELECT application_id FROM pragma_application_id), (SELECT user_version FROM pragma_user_version), "
        "(SELECT group_concat(name, char(31)) FROM sqlite_master WHERE type = 'table')"
    ).fetchone()
    return Header(app, version, frozenset(names.split("\x1f")) if names else frozenset())


def navstudy_version() -> str:
    try:
        return metadata.version("navstudy")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from an uninstalled checkout
        return "unknown"


@dataclass(frozen=True)
class Refusal:
    """Why a file is not a usable registry: ``kind`` is ``foreign``, ``newer`` or ``damaged``."""

    kind: str
    message: str


def refusal(header: Header, path: Path) -> Refusal | None:
    """Why the file ``path`` with ``header`` cannot be used as a registry, or None if it can.

    A blank file is usable (a read-write open creates the schema). Checked: the application id, the
    schema version (a newer one gets an upgrade hint) and, for a registry, that none of its tables is gone.
    """
    if header.blank:
        return None
    if not header.ours:
        if header.application_id != 0:
            seen = f"application_id 0x{header.application_id & 0xFFFFFFFF:08X}"
        else:
            tables = ", ".join(sorted(header.tables)[:5]) or "none"
            seen = f"application_id 0, schema version {header.user_version}, tables: {tables}"
        return Refusal(
            "foreign",
            f"{path} is not a navstudy registry ({seen}; a navstudy registry has application_id "
            f"0x{APPLICATION_ID:08X}); it is left untouched — point --data at the study's data folder",
        )
    if header.user_version > SCHEMA_VERSION:
        return Refusal(
            "newer",
            f"{path} has schema version {header.user_version}, written by a newer navstudy; this navstudy "
            f"({navstudy_version()}) knows versions up to {SCHEMA_VERSION}: upgrade navstudy (in its checkout "
            "`git pull` then `pip install -e .`, or install the newer wheel) and check with `navstudy --version`",
        )
    missing = sorted(TABLES - header.tables) if header.user_version >= 1 else []
    if missing:
        return Refusal("damaged", f"its table {missing[0]} is missing")
    return None


def migrate(conn: sqlite3.Connection, path: Path) -> None:
    """Bring the registry at ``conn`` to :data:`SCHEMA_VERSION` and stamp :data:`APPLICATION_ID`.

    Runs in one ``BEGIN IMMEDIATE`` transaction and reads the header again inside it (another process
    may have migrated in between); refuses what :func:`refusal` refuses with a
    :class:`ParticipantsError`. Does nothing — no transaction — when there is nothing to do.
    """
    header = read_header(conn)
    if header.application_id == APPLICATION_ID and header.user_version == SCHEMA_VERSION:
        return
    conn.execute("BEGIN IMMEDIATE")
    try:
        header = read_header(conn)
        reason = refusal(header, path)
        if reason is not None:  # another process changed the file since it was identified
            raise ParticipantsError(
                reason.message if reason.kind != "damaged" else f"{path} is damaged: {reason.message}"
            )
        for statements in MIGRATIONS[header.user_version :]:
            for sql in statements:
                conn.execute(sql)
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise


__all__ = [
    "APPLICATION_ID",
    "CORE_TABLES",
    "Header",
    "Refusal",
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "TABLES",
    "migrate",
    "navstudy_version",
    "read_header",
    "refusal",
]
