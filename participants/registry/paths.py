"""Where a data folder keeps things: the registry file, the trial files, and the names of both.

Trial files live at ``DATA/trials/<pseudonym>/<scenario>/<position>_<condition>_a<attempt>.mcap``
(:func:`trial_relpath`); the registry stores that path relative to DATA, in POSIX form, so the data
folder can be moved or copied as a whole.
"""

from __future__ import annotations

import hashlib
from pathlib import Path, PurePosixPath

REGISTRY_FILE = "registry.sqlite"
TRIALS_DIR = "trials"


def trial_relpath(pseudonym: str, scenario: str, position: int, condition: str, attempt: int) -> str:
    """``trials/<pseudonym>/<scenario>/<position>_<condition>_a<attempt>.mcap`` (POSIX, relative to DATA)."""
    return str(PurePosixPath(TRIALS_DIR, pseudonym, scenario, f"{position}_{condition}_a{attempt}.mcap"))


def partial_path(path: Path) -> Path:
    """Where the trial runner writes while recording: ``NAME.mcap.partial`` (renamed on completion)."""
    return path.with_name(path.name + ".partial")


def trial_files(data_dir: Path, *, partial: bool = False) -> list[Path]:
    """The trial files under ``DATA/trials`` (``*.mcap``; with ``partial`` also ``*.mcap.partial``), sorted."""
    folder = Path(data_dir) / TRIALS_DIR
    if not folder.is_dir():
        return []
    found = list(folder.rglob("*.mcap"))
    if partial:
        found += folder.rglob("*.mcap.partial")
    return sorted(p for p in found if p.is_file())


def has_trial_files(data_dir: Path) -> bool:
    """Whether ``DATA/trials`` holds at least one finished trial file (stops at the first)."""
    folder = Path(data_dir) / TRIALS_DIR
    return folder.is_dir() and any(p.is_file() for p in folder.rglob("*.mcap"))


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file, hex (what the registry records for a complete trial)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()
