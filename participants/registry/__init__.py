"""The participant registry: one SQLite file per study data folder, ``DATA/registry.sqlite``.

The package's modules, each with one job:

* :mod:`~participants.registry.schema` — the DDL, the schema version, the migrations and the identity
  mark (``PRAGMA application_id`` = :data:`APPLICATION_ID`, 0x4E565354 = ``NVST``);
* :mod:`~participants.registry.connection` — opening a file: identify it (a foreign, newer or damaged file,
  or an empty registry beside existing trial files, is refused), configure (WAL, foreign keys, busy
  timeout, ``synchronous=FULL``), migrate and stamp; or read-only;
* :mod:`~participants.registry.store` — :class:`Registry`, the queries and operations;
* :mod:`~participants.registry.rows` — the row dataclasses and stored values (times, JSON);
* :mod:`~participants.registry.paths` — where trial files live (:func:`trial_relpath`);
* :mod:`~participants.registry.backups` — copies made with SQLite's online backup API before each session;
* :mod:`~participants.registry.advice` — SQLite errors as messages saying what to do.

Everything a caller needs is importable from ``participants.registry`` itself.
"""

from participants.pseudonyms import PSEUDONYM, validate_pseudonym
from participants.registry.backups import KEEP as BACKUPS_KEPT
from participants.registry.backups import latest_backup, list_backups
from participants.registry.paths import REGISTRY_FILE, partial_path, sha256_file, trial_files, trial_relpath
from participants.registry.rows import (
    HANDEDNESS,
    HAPTIC_EXPERIENCE,
    SOURCES,
    STATUSES,
    Attempt,
    Participant,
    QuestionnaireAnswers,
    QuestionnaireRecord,
    StoredPlan,
    normalize_time,
    now_iso,
)
from participants.registry.schema import APPLICATION_ID, MIGRATIONS, SCHEMA_VERSION
from participants.registry.store import Registry

__all__ = [
    "APPLICATION_ID",
    "BACKUPS_KEPT",
    "HANDEDNESS",
    "HAPTIC_EXPERIENCE",
    "MIGRATIONS",
    "PSEUDONYM",
    "REGISTRY_FILE",
    "SCHEMA_VERSION",
    "SOURCES",
    "STATUSES",
    "Attempt",
    "Participant",
    "QuestionnaireAnswers",
    "QuestionnaireRecord",
    "Registry",
    "StoredPlan",
    "list_backups",
    "latest_backup",
    "normalize_time",
    "now_iso",
    "partial_path",
    "sha256_file",
    "trial_files",
    "trial_relpath",
    "validate_pseudonym",
]
