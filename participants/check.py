"""``navstudy participants check``: is the registry sound, and does it agree with the trial files on disk?

:func:`check_data_folder` opens the registry read-only (nothing is changed) and finds

* what SQLite's ``PRAGMA integrity_check`` and ``foreign_key_check`` report (a damaged page, a broken index);
* attempts recorded ``complete`` whose trial file is missing, or whose file's SHA-256 is no longer the
  one recorded (the file changed after the trial);
* trial files under ``DATA/trials`` (``*.mcap``, ``*.mcap.partial``) that the registry does not know;
* a registry that cannot be opened at all (damaged, foreign, empty beside trial files).

:func:`format_report` writes it as a few lines; the command exits 0 when nothing was found, else 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from participants.errors import ParticipantsError
from participants.registry import (
    REGISTRY_FILE,
    Attempt,
    Registry,
    latest_backup,
    list_backups,
    sha256_file,
    trial_files,
)
from participants.registry.advice import restore_hint
from participants.registry.connection import lost_registry


@dataclass
class CheckReport:
    """What :func:`check_data_folder` found; ``problems`` is empty when all is well."""

    data_dir: Path
    problems: list[str] = field(default_factory=list)
    facts: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _compare(attempts: list[Attempt], data_dir: Path, report: CheckReport) -> None:
    """Complete attempts against their files; trial files on disk against the attempts."""
    known = {a.path for a in attempts}
    for a in attempts:
        if a.status != "complete":
            continue
        file = data_dir / a.path
        if not file.is_file():
            report.problems.append(f"{a.path}: recorded complete, but the file is missing")
        elif a.sha256 is not None and sha256_file(file) != a.sha256:
            report.problems.append(
                f"{a.path}: the file's SHA-256 is not the one recorded when the trial completed (changed since)"
            )
    files = trial_files(data_dir, partial=True)
    for file in files:
        rel = file.relative_to(data_dir).as_posix()
        if rel.removesuffix(".partial") not in known:
            report.problems.append(f"{rel}: a trial file on disk that the registry does not know")
    counts = {s: sum(a.status == s for a in attempts) for s in ("complete", "aborted", "running", "planned")}
    report.facts.append(
        "attempts: " + ", ".join(f"{n} {s}" for s, n in counts.items()) + f"; trial files on disk: {len(files)}"
    )


def check_data_folder(data_dir: str | Path) -> CheckReport:
    """Check ``DATA/registry.sqlite`` and ``DATA/trials`` (see the module docstring). Raises
    :class:`ParticipantsError` only when there is nothing to check (no registry and no trial files)."""
    data_dir = Path(data_dir)
    report = CheckReport(data_dir)
    registry = data_dir / REGISTRY_FILE
    if not registry.exists() and not trial_files(data_dir, partial=True):
        raise ParticipantsError(
            f"no registry at {registry} and no trial files in {data_dir / 'trials'}: nothing to check"
        )
    if not registry.exists():
        report.problems.append(str(lost_registry(registry)))
        return report
    try:
        reg = Registry(data_dir, read_only=True)
        app = reg.application_id() & 0xFFFFFFFF
        report.facts.append(f"registry {registry}: schema version {reg.schema_version()}, application_id 0x{app:08X}")
        found = reg.integrity_check()
        report.problems += [f"integrity check: {line}" for line in found]
        if not found:
            report.facts.append("integrity check: ok")
        attempts = reg.attempts()
    except ParticipantsError as exc:
        report.problems.append(str(exc))
        return report
    _compare(attempts, data_dir, report)
    kept = list_backups(data_dir)
    latest = latest_backup(data_dir)
    report.facts.append(f"backups: {len(kept)} kept" + (f", the latest {latest}" if latest else ""))
    return report


def format_report(report: CheckReport) -> str:
    """The text ``navstudy participants check`` prints."""
    lines = list(report.facts)
    lines += [f"PROBLEM: {p}" for p in report.problems]
    if report.ok:
        lines.append(f"ok: the registry is sound and agrees with the trial files in {report.data_dir}")
    else:
        n = len(report.problems)
        summary = f"{n} problem{'s' if n != 1 else ''} found in {report.data_dir}"
        if not any("restore" in p for p in report.problems):
            summary += f"; if the registry is damaged, {restore_hint(report.data_dir)}"
        lines.append(summary)
    return "\n".join(lines)
