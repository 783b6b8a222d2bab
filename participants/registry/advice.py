"""SQLite's errors as messages a person can act on: what happened to which file, and what to do.

:func:`explain` turns a ``sqlite3.Error`` into a :class:`~participants.errors.ParticipantsError`: a damaged
file (a corrupt page, a missing table) is to be restored from the latest backup (named, if there is one)
and checked with ``navstudy participants check``; a locked one waited for; a read-only one made writable;
a full disk freed. The message never carries a traceback.
"""

from __future__ import annotations

import shlex
import sqlite3
from pathlib import Path

from participants.errors import ParticipantsError
from participants.registry.backups import backup_dir, latest_backup


def check_command(data_dir: Path) -> str:
    return f"`navstudy participants check --data {shlex.quote(str(data_dir))}`"


def restore_hint(data_dir: Path) -> str:
    """How to put the latest backup back (or that there is none)."""
    registry = Path(data_dir) / "registry.sqlite"
    latest = latest_backup(data_dir)
    if latest is None:
        return (
            f"no backup exists in {backup_dir(data_dir)} (one is made before each session): restore "
            f"{registry.name} from your own copy of the data folder"
        )
    return (
        f"restore the latest backup: with no navstudy command running, move {registry} and its -wal/-shm "
        f"files aside and copy {latest} to {registry}"
    )


def damaged(path: Path, what: str) -> ParticipantsError:
    data_dir = path.parent
    return ParticipantsError(
        f"{path} is damaged ({what}): {restore_hint(data_dir)}; then run {check_command(data_dir)}"
    )


def _kind(exc: sqlite3.Error) -> str:
    code = getattr(exc, "sqlite_errorname", "") or ""
    text = str(exc).lower()
    for kind, codes, words in (
        ("notadb", ("SQLITE_NOTADB",), ("file is not a database",)),
        ("damaged", ("SQLITE_CORRUPT",), ("malformed", "no such table", "no such column")),
        ("locked", ("SQLITE_BUSY", "SQLITE_LOCKED"), ("locked", "busy")),
        ("readonly", ("SQLITE_READONLY", "SQLITE_PERM"), ("readonly", "read-only")),
        ("full", ("SQLITE_FULL",), ("disk is full", "database or disk is full")),
        ("cantopen", ("SQLITE_CANTOPEN",), ("unable to open",)),
        ("ioerr", ("SQLITE_IOERR",), ("disk i/o error",)),
    ):
        if code.startswith(codes) or any(w in text for w in words):
            return kind
    return "other"


def explain(exc: sqlite3.Error, path: Path, timeout: float | None = None) -> ParticipantsError:
    """The :class:`ParticipantsError` for an SQLite error on the registry at ``path``."""
    data_dir = path.parent
    check = check_command(data_dir)
    text = str(exc)
    kind = _kind(exc)
    if kind == "damaged":
        return damaged(path, text)
    waited = f"waited {timeout:g} s; " if timeout is not None else ""
    messages = {
        "notadb": f"{path} is not a navstudy registry (not an SQLite database: {text}); it is left untouched — "
        f"point --data at the study's data folder; if this is its registry, {restore_hint(data_dir)}",
        "locked": f"{path} is locked by another process ({waited}{text}): wait for the other navstudy command "
        f"(e.g. a running session) to finish and try again; if none is running, run {check}",
        "readonly": f"{path} cannot be written ({text}): make it and its folder writable (SQLite writes "
        f"{path.name}-wal and -shm beside it), or use a command that only reads (report, export, plan)",
        "full": f"cannot write {path}: the disk is full ({text}); this command recorded nothing — free some "
        f"space, then run {check}",
        "cantopen": f"cannot open the registry {path} ({text}): check that the folder exists and that you may "
        "read and write it",
        "ioerr": f"cannot read or write {path}: input/output error ({text}); check the disk, then run {check}; "
        f"if it reports damage, {restore_hint(data_dir)}",
    }
    default = (
        f"{path}: SQLite error ({getattr(exc, 'sqlite_errorname', '') or type(exc).__name__}: {text}); run "
        f"{check}, and if it reports damage, {restore_hint(data_dir)}"
    )
    return ParticipantsError(messages.get(kind, default))
