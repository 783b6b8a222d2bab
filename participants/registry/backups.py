"""Copies of the registry, made with SQLite's online backup API before each session.

``DATA/backups/registry-<UTC time>.sqlite`` (e.g. ``registry-20260509T073525.123456Z.sqlite``); only the
newest :data:`KEEP` are kept. A backup is a consistent snapshot even while other processes write (the
backup API copies committed pages, the WAL's included), written under a temporary name and then given
its final one, so a backup file is never half written.
"""

from __future__ import annotations

import contextlib
import os
import re
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

from participants.errors import ParticipantsError

BACKUP_DIR = "backups"
KEEP = 5
_NAME = re.compile(r"registry-(\d{8}T\d{6}\.\d{6}Z)(?:-(\d+))?\.sqlite")


def backup_dir(data_dir: Path) -> Path:
    return Path(data_dir) / BACKUP_DIR


def list_backups(data_dir: Path) -> list[Path]:
    """The backups of a data folder, oldest first."""
    folder = backup_dir(data_dir)
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _NAME.fullmatch(p.name)
        if m is not None and p.is_file():
            found.append(((m.group(1), int(m.group(2) or 1)), p))
    return [p for _, p in sorted(found)]


def latest_backup(data_dir: Path) -> Path | None:
    found = list_backups(data_dir)
    return found[-1] if found else None


def _claim(tmp: Path, folder: Path, stamp: str) -> Path:
    """Give ``tmp`` its final name (never replacing a backup another process made the same microsecond)."""
    n = 1
    while True:
        final = folder / (f"registry-{stamp}.sqlite" if n == 1 else f"registry-{stamp}-{n}.sqlite")
        try:
            os.link(tmp, final)
            return final
        except FileExistsError:
            n += 1
        except OSError:  # a file system without hard links (FAT, some shares): a plain rename
            if not final.exists():
                os.replace(tmp, final)
                return final
            n += 1


def write_backup(source: sqlite3.Connection, data_dir: Path, *, keep: int = KEEP) -> Path:
    """Copy the database open at ``source`` into a new backup file; keep the newest ``keep``; return it."""
    folder = backup_dir(data_dir)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    tmp = folder / f".registry-{stamp}-{os.getpid()}.partial"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        target = sqlite3.connect(tmp)
        try:
            source.backup(target)
        finally:
            target.close()
        final = _claim(tmp, folder, stamp)
    except (OSError, sqlite3.Error) as exc:
        raise ParticipantsError(
            f"cannot back up the registry into {folder} ({exc}); the session was not started — make the folder "
            "writable or free some space, then start it again"
        ) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    prune(data_dir, keep)
    return final


def prune(data_dir: Path, keep: int = KEEP) -> list[Path]:
    """Delete all but the newest ``keep`` backups; return the deleted ones."""
    found = list_backups(data_dir)
    old = found[:-keep] if keep > 0 else found
    for p in old:
        p.unlink(missing_ok=True)
    return old
