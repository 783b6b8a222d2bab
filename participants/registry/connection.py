"""Opening the registry file: checks first, then a configured connection; no query lives here.

Every operation opens its own connection (there is no global connection) in WAL mode with foreign keys
on, a busy timeout and ``synchronous=FULL``, so several processes (e.g. two experimenters' sessions for
different participants) can use one data folder at the same time. WAL needs a local file system (not a
network share).

Before anything is written, the file is identified (:mod:`participants.registry.schema`): a foreign
database, a newer schema or a damaged one is refused, and so is an empty (or table-less) registry beside
existing trial files — that is a lost registry to be restored, not a new one to be started.
A read-only open (``mode=ro``) migrates and stamps nothing.
"""

from __future__ import annotations

import shlex
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from participants.errors import ParticipantsError
from participants.registry import advice, schema
from participants.registry.paths import has_trial_files


def retry_while_locked(step: Callable[[], None], timeout: float) -> None:
    """Run ``step``, retrying while SQLite says the database is locked, up to ``timeout`` seconds.

    Why: when several processes open a *fresh* registry at once, switching it to WAL and the
    first migration can fail with "database is locked" at once, without SQLite's busy handler
    (the journal-mode change needs an exclusive lock that the busy timeout does not wait for).
    """
    deadline = time.monotonic() + timeout
    delay = 0.005
    while True:
        try:
            step()
            return
        except sqlite3.OperationalError as exc:
            message = str(exc).lower()
            if ("locked" not in message and "busy" not in message) or time.monotonic() > deadline:
                raise
        time.sleep(delay)
        delay = min(delay * 2, 0.2)


def lost_registry(path: Path) -> ParticipantsError:
    """The refusal of an empty or missing registry beside existing trial files."""
    data_dir = path.parent
    state = "is empty" if path.exists() else "does not exist"
    return ParticipantsError(
        f"{path} {state} but {data_dir / 'trials'} holds trial files: the registry was lost, and navstudy "
        f"does not start a new one over existing trials; {advice.restore_hint(data_dir)}, then run "
        f"{advice.check_command(data_dir)}"
    )


@dataclass(frozen=True)
class Opener:
    """How to open one registry file: read-write (checked, migrated, stamped) or read-only."""

    path: Path
    timeout: float
    read_only: bool

    def open(self) -> sqlite3.Connection:
        """A checked connection (autocommit); any SQLite error becomes a :class:`ParticipantsError`."""
        try:
            return self._open_read_only() if self.read_only else self._open_read_write()
        except sqlite3.Error as exc:
            raise advice.explain(exc, self.path, self.timeout) from None

    # ---- the pieces

    def _connect(self, uri_query: str | None = None) -> sqlite3.Connection:
        if uri_query is not None:
            uri = f"{self.path.resolve().as_uri()}?{uri_query}"
            conn = sqlite3.connect(uri, uri=True, timeout=self.timeout, isolation_level=None)
        else:
            conn = sqlite3.connect(self.path, timeout=self.timeout, isolation_level=None)
        conn.row_factory = sqlite3.Row
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(self.timeout * 1000)}")
        except BaseException:
            conn.close()
            raise
        return conn

    def _identify(self, conn: sqlite3.Connection) -> schema.Header:
        """The file's header, or a :class:`ParticipantsError` when it is not a usable registry."""
        header = schema.read_header(conn)
        reason = schema.refusal(header, self.path)
        if reason is not None:
            if reason.kind == "damaged":
                raise advice.damaged(self.path, reason.message)
            raise ParticipantsError(reason.message)
        if header.blank and has_trial_files(self.path.parent):
            raise lost_registry(self.path)
        return header

    def _open_read_write(self) -> sqlite3.Connection:
        if self.path.exists() and self.path.stat().st_size == 0 and has_trial_files(self.path.parent):
            raise lost_registry(self.path)  # before SQLite touches the file
        conn = self._connect()
        try:
            self._identify(conn)
            conn.execute("PRAGMA foreign_keys = ON")
            retry_while_locked(lambda: _set_wal(conn), self.timeout)
            conn.execute("PRAGMA synchronous = FULL")
            retry_while_locked(lambda: schema.migrate(conn, self.path), self.timeout)
        except BaseException:
            conn.close()
            raise
        return conn

    def _check_read_only(self, conn: sqlite3.Connection) -> None:
        header = self._identify(conn)
        if header.user_version < schema.SCHEMA_VERSION:
            upgrade = f"navstudy participants list --data {shlex.quote(str(self.path.parent))}"
            state = (
                "is an empty registry"
                if header.blank
                else f"has schema version {header.user_version} and needs upgrading to {schema.SCHEMA_VERSION}"
            )
            raise ParticipantsError(f"{self.path} {state}, which a read-only reader does not do: run `{upgrade}` once")

    def _open_read_only(self) -> sqlite3.Connection:
        """``mode=ro``; in a folder nobody may write (an archived study), SQLite cannot make the WAL's
        shared-memory file and refuses: then, if no unmerged WAL is left, ``immutable=1`` reads the file
        as it is (nothing can be writing to it there)."""
        if self.path.exists() and self.path.stat().st_size == 0 and has_trial_files(self.path.parent):
            raise lost_registry(self.path)
        conn = self._connect("mode=ro")
        try:
            self._check_read_only(conn)
            return conn
        except BaseException as exc:
            conn.close()  # whatever went wrong: no connection is left open
            code = getattr(exc, "sqlite_errorname", "")  # only sqlite3 errors carry it
            if not code.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN")):
                raise
        wal = self.path.with_name(self.path.name + "-wal")
        if wal.exists() and wal.stat().st_size > 0:
            raise ParticipantsError(
                f"cannot read the registry {self.path}: its folder is not writable and {wal.name} holds "
                "changes not yet merged into it; open it once where it can be written (any navstudy "
                "participants command), or make the folder writable"
            )
        conn = self._connect("mode=ro&immutable=1")
        try:
            self._check_read_only(conn)
        except BaseException:
            conn.close()
            raise
        return conn


def _set_wal(conn: sqlite3.Connection) -> None:
    if conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
        conn.execute("PRAGMA journal_mode = WAL")
