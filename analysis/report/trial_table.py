"""Trial logs of a data folder → one tidy table of per-trial metrics, recomputed from the messages.

:func:`read_trials` finds every trial file under ``DATA/trials`` (``<pseudonym>/<scenario>/
<position>_<condition>_a<attempt>.mcap``), reads the analysed topics (:mod:`analysis.logread`) and
recomputes each trial's metrics from the per-step messages and the task events (:func:`compute_metrics`)
— the ``/trial/outcome`` message is only cross-checked, and every disagreement becomes a note of that
trial. Only the latest complete attempt of each participant × scenario × condition is analysed;
everything that is not analysed is named in :attr:`TrialTable.problems` with the reason: ``.partial``
files (aborted attempts), salvaged (killed / truncated / damaged) files, unreadable files, counterfactual
re-runs, superseded attempts, attempts the registry records as not complete, withdrawn participants, files
whose metadata disagrees with their place in the data folder, with its own protocol hash, or names a
scenario, condition or log format navstudy does not know, and files with an impossible metric (infinite,
or negative where it cannot be).
A data folder without a registry is analysed as found, with that caveat in the problems.

The same read keeps what the report's figures plot of each analysed trial (:class:`TrialSeries`, in
:attr:`TrialTable.series`), so no trial file is read twice.

The metrics and their definitions are those of :mod:`experiment.log.metrics` (one definition for the
analysis, ``navstudy inspect`` and replay).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.stats.tables import PAPER_LEVELS
from experiment.log import format as lf
from experiment.log.metrics import (
    METRICS,
    MONITORING,
    POWER_GRID,
    Events,
    Layout,
    LogData,
    TrialMetrics,
    compute_metrics,
    pose_positions,
    protocol_layout,
)
from experiment.log.reader import read_log

SCENARIO_ORDER = (POWER_GRID, MONITORING)

ID_COLUMNS: tuple[str, ...] = ("participant", "scenario", "condition", "attempt", "position", "file")
COLUMNS: tuple[str, ...] = (
    *ID_COLUMNS,
    "operator",
    "simulated",
    "seed",
    "time_limit_s",
    "completed",
    "ended_by",
    *METRICS,
    "steps",
    "duration_s",
    "reader",
    "notes",
)

NO_DATA_FOLDER = "{path} is not a navstudy data folder: it has neither registry.sqlite nor a trials/ folder"
NOT_A_FOLDER = "{path}: no such folder"
NO_REGISTRY = (
    "no registry.sqlite in the data folder: withdrawn participants and aborted attempts cannot be left out; "
    "the trial files are analysed as found"
)
NO_TRIALS = "{path}: no complete trial files to analyse (looked for trials/<participant>/<scenario>/*.mcap{extra})"

_FILE_NAME = re.compile(r"^(?P<position>\d+)_(?P<condition>.+)_a(?P<attempt>\d+)\.mcap(?P<partial>\.partial)?$")
#: Files the report reads in parallel processes from this many files on (the pool costs ~0.3 s).
PARALLEL_FROM = 12
#: Up to this many trial files, the first read keeps every analysed trial's series for the figures
#: (:attr:`TrialTable.series`, ~0.4 MB per 400-s trial); beyond it the figures read theirs again.
KEEP_SERIES_UP_TO = 240


def condition_order(conditions: Iterable[str]) -> list[str]:
    """The paper's order N, CG-N, CG-V, CG-H first, then any other condition in sorted order."""
    present = set(conditions)
    return [c for c in PAPER_LEVELS if c in present] + sorted(present - set(PAPER_LEVELS))


def scenario_order(scenarios: Iterable[str]) -> list[str]:
    present = set(scenarios)
    return [s for s in SCENARIO_ORDER if s in present] + sorted(present - set(SCENARIO_ORDER))


# --------------------------------------------------------------------------------------------------
# the data folder


@dataclass(frozen=True)
class TrialProblem:
    """A file (or registry row) not analysed, or analysed with a caveat. ``kind``: partial, salvaged,
    unreadable, counterfactual, superseded, registry, withdrawn, metadata (path and metadata disagree, an
    unknown scenario, condition or log format), values (an impossible metric), duplicate, missing."""

    file: str
    kind: str
    message: str
    excluded: bool = True
    participant: str = ""
    scenario: str = ""
    condition: str = ""
    attempt: int | None = None

    def line(self) -> str:
        return f"{self.file}: {self.kind}: {self.message}"


@dataclass
class TrialTable:
    """The analysed trials (one row each, columns :data:`COLUMNS`) and the problems."""

    data_dir: Path
    trials: pd.DataFrame
    problems: list[TrialProblem]
    files_read: int
    seconds: float
    registry: RegistryInfo | None = None
    series: dict[str, TrialSeries] = field(default_factory=dict, repr=False)
    """The figures' series of the analysed trials, by ``file`` (empty when not kept: :data:`KEEP_SERIES_UP_TO`)."""

    @property
    def excluded(self) -> list[TrialProblem]:
        return [p for p in self.problems if p.excluded]

    def series_of(self, file: str) -> TrialSeries:
        """The series of the analysed trial ``file`` (as in :attr:`trials`): kept from the first read, or
        read again (:func:`trial_series`)."""
        kept = self.series.get(file)
        return kept if kept is not None else trial_series(self.data_dir, file)


@dataclass
class RegistryInfo:
    """What the report needs from the registry (see :func:`registry_info`)."""

    simulated: dict[str, bool]
    withdrawn: dict[str, str]
    attempts: dict[str, tuple[str, str]]  # relative path → (status, note)
    aborted: list[TrialProblem]
    error: str = ""


def registry_info(data_dir: Path) -> RegistryInfo | None:
    """Participants (simulated, withdrawn) and attempts from ``DATA/registry.sqlite`` (None if absent)."""
    if not (data_dir / "registry.sqlite").exists():
        return None
    try:
        from participants.errors import ParticipantsError
        from participants.registry import Registry
    except ImportError as exc:  # pragma: no cover - package missing
        return RegistryInfo({}, {}, {}, [], error=f"cannot import participants.registry ({exc})")
    try:
        reg = Registry(data_dir, read_only=True)
        people = reg.participants()
        attempts = reg.attempts()
    except (ParticipantsError, OSError) as exc:
        return RegistryInfo({}, {}, {}, [], error=str(exc))
    aborted = [
        TrialProblem(
            file=a.path,
            kind="aborted",
            message=f"the registry records this attempt as aborted{': ' + a.note if a.note else ''}",
            participant=a.pseudonym,
            scenario=a.scenario,
            condition=a.condition,
            attempt=a.attempt,
        )
        for a in attempts
        if a.status == "aborted"
    ]
    return RegistryInfo(
        simulated={p.pseudonym: p.simulated for p in people},
        withdrawn={p.pseudonym: (p.withdrawal_reason or "no reason given") for p in people if p.withdrawn},
        attempts={a.path: (a.status, a.note) for a in attempts},
        aborted=aborted,
    )


def check_data_dir(data_dir: str | Path) -> Path:
    """The data folder as a Path, or :class:`AnalysisError` if it is not one."""
    path = Path(data_dir)
    if not path.is_dir():
        raise AnalysisError(NOT_A_FOLDER.format(path=path))
    if not (path / "registry.sqlite").exists() and not (path / "trials").is_dir():
        raise AnalysisError(NO_DATA_FOLDER.format(path=path))
    return path


def _identity(rel: PurePosixPath) -> dict[str, Any]:
    m = _FILE_NAME.match(rel.name)
    parts = rel.parts
    ident: dict[str, Any] = {}
    if len(parts) >= 4:
        ident["participant"], ident["scenario"] = parts[-3], parts[-2]
    if m:
        ident["position"] = int(m["position"])
        ident["condition"] = m["condition"]
        ident["attempt"] = int(m["attempt"])
    return ident


def _read_one(path: str, series: bool = False) -> tuple[str, dict | None, str]:
    """Worker: (path, result dict, error message); with ``series``, an analysable trial's result has its
    :class:`TrialSeries` too (``file`` left empty), from the same read."""
    try:
        log = read_log(path)
    except Exception as exc:  # CorruptLogError, OSError, anything: the file is unreadable
        return path, None, f"{type(exc).__name__}: {exc}"
    result: dict[str, Any] = {
        "metadata": {k: v for k, v in log.metadata.items()},
        "complete": log.complete,
        "salvaged": log.salvaged,
        "log_notes": list(log.notes),
        "reader": log.reader,
    }
    if log.complete and not log.salvaged and not log.metadata.get("counterfactual_of"):
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused by _untrustworthy
                m = compute_metrics(log)
        except KeyError as exc:  # a malformed payload: name it, do not crash the report
            return path, result, f"metrics could not be computed: a message has no field {exc.args[0]!r}"
        except Exception as exc:
            return path, result, f"metrics could not be computed ({type(exc).__name__}: {exc})"
        result["metrics"] = m
        if series:
            result["series"] = log_series(log, "")
    return path, result, ""


def trial_files(data_dir: Path) -> tuple[list[Path], list[Path]]:
    """(finished ``.mcap`` files, ``.mcap.partial`` files) under ``data_dir/trials``, sorted."""
    root = data_dir / "trials"
    if not root.is_dir():
        return [], []
    return sorted(root.rglob("*.mcap")), sorted(root.rglob("*.mcap.partial"))


def read_trials(
    data_dir: str | Path, *, workers: int | None = None, require: bool = True, series: bool = True
) -> TrialTable:
    """Read every trial of a data folder (module docstring) into a :class:`TrialTable`.

    ``workers``: processes used to read the files (default: up to 8, one per CPU, from
    :data:`PARALLEL_FROM` files on; 1 = in this process). ``require``: raise :class:`AnalysisError`
    when no trial can be analysed (the exact message :data:`NO_TRIALS`). ``series``: keep the figures'
    series of the analysed trials from this read (:attr:`TrialTable.series`; up to
    :data:`KEEP_SERIES_UP_TO` files; False: metrics only). A registry that exists but
    cannot be read is an :class:`AnalysisError` too (withdrawals could not be honoured).
    """
    data_dir = check_data_dir(data_dir)
    t0 = time.perf_counter()
    finished, partial = trial_files(data_dir)
    reg = _usable_registry(data_dir)
    problems = [_partial_problem(data_dir, p, reg) for p in partial]
    results = _read_all([str(p) for p in finished], workers, series=series and len(finished) <= KEEP_SERIES_UP_TO)
    candidates = _candidates(data_dir, results, problems, reg)
    rows = _select(candidates, problems, reg)
    if reg is not None:
        problems += _registry_problems(data_dir, reg, rows, problems)
    elif rows:
        problems.append(TrialProblem("registry.sqlite", "registry", NO_REGISTRY, excluded=False))
    kept = {r["file"]: r.pop("_series") for r in rows}
    series = {f: dataclasses.replace(s, file=f) for f, s in kept.items() if s is not None}
    df = _frame(rows)
    problems.sort(key=lambda p: (not p.excluded, p.file))
    table = TrialTable(data_dir, df, problems, files_read=len(finished), seconds=time.perf_counter() - t0, registry=reg,
                       series=series)
    if require and df.empty:
        kinds = sorted({p.kind for p in problems if p.excluded})
        extra = f"; found only: {', '.join(kinds)} files" if kinds else ""
        raise AnalysisError(NO_TRIALS.format(path=data_dir, extra=extra))
    return table


def _usable_registry(data_dir: Path) -> RegistryInfo | None:
    """:func:`registry_info`, or :class:`AnalysisError` when a registry is there but cannot be read."""
    reg = registry_info(data_dir)
    if reg is not None and reg.error:
        # without the registry, withdrawn participants and aborted attempts would silently be analysed
        raise AnalysisError(
            f"{reg.error}. The analysis needs the registry to leave out withdrawn participants and aborted "
            "attempts: restore it, or move it out of the data folder to analyse the trial files alone"
        )
    return reg


def _rel(data_dir: Path, p: Path) -> str:
    return p.relative_to(data_dir).as_posix()


def _partial_problem(data_dir: Path, p: Path, reg: RegistryInfo | None) -> TrialProblem:
    """A ``.partial`` file: an attempt that did not finish (with what the registry says of it)."""
    rel = _rel(data_dir, p)
    ident = _identity(PurePosixPath(rel))
    status = reg.attempts.get(rel[: -len(".partial")]) if reg is not None else None
    said = ""
    if status is not None:
        said = f"; the registry records the attempt as {status[0]}" + (f" ({status[1]})" if status[1] else "")
    return TrialProblem(
        rel,
        "partial",
        f"the trial did not finish (.partial file of an aborted attempt){said}: not analysed",
        participant=ident.get("participant", ""),
        scenario=ident.get("scenario", ""),
        condition=ident.get("condition", ""),
        attempt=ident.get("attempt"),
    )


def _read_all(paths: list[str], workers: int | None, *, series: bool = False) -> list[tuple[str, dict | None, str]]:
    """:func:`_read_one` of every path, in parallel processes from :data:`PARALLEL_FROM` files on."""
    read = partial(_read_one, series=series)
    if workers is None:
        workers = min(os.cpu_count() or 1, 8) if len(paths) >= PARALLEL_FROM else 1
    if workers > 1 and len(paths) > 1:
        try:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                # small chunks: a busy core or a long trial does not leave the other process idle at the end
                return list(pool.map(read, paths, chunksize=max(1, len(paths) // (16 * workers))))
        except (OSError, BrokenProcessPool):  # no processes here (sandbox, no /dev/shm): read in this one
            pass
    return [read(p) for p in paths]


def _candidates(
    data_dir: Path, results: list[tuple[str, dict | None, str]], problems: list[TrialProblem], reg: RegistryInfo | None
) -> list[dict[str, Any]]:
    """The rows of the files that can be analysed; every other file becomes a problem (appended)."""
    candidates: list[dict[str, Any]] = []
    for path, res, err in results:
        r = _rel(data_dir, Path(path))
        ident = _identity(PurePosixPath(r))
        problem = _unusable(r, ident, res, err)
        if problem is not None:
            problems.append(problem)
            continue
        row = _row(r, ident, res["metadata"], res, reg)
        problem = _untrustworthy(row, ident, res)
        if problem is not None:
            problems.append(problem)
            continue
        candidates.append(row)
    return candidates


#: Metrics that can be negative (every other one is a time, a count, a length or λ_min of an information
#: matrix: never below 0).
SIGNED_METRICS = frozenset({"tile_difference"})


def _untrustworthy(row: dict[str, Any], ident: dict[str, Any], res: dict) -> TrialProblem | None:
    """Why a readable file's row cannot be trusted (None: it can): its metadata and its place in the data
    folder disagree (a file copied or renamed by hand: neither can be believed), a scenario or condition
    navstudy does not run, a log format this reader does not know, or an impossible metric value."""
    who = {k: row[k] for k in ("participant", "scenario", "condition")}
    md = res["metadata"]

    def refuse(kind: str, what: str) -> TrialProblem:
        return TrialProblem(row["file"], kind, f"{what}: not analysed", attempt=row["attempt"], **who)

    mismatch = [
        f"{k} {ident[k]!r} in the path but {row[k]!r} in the metadata"
        for k in ("participant", "scenario", "condition", "attempt")
        if k in ident and str(ident[k]) != str(row[k])
    ]
    if mismatch:
        return refuse("metadata", "; ".join(mismatch) + " (a file moved or renamed by hand? neither can be trusted)")
    sha = md.get("protocol_sha256")
    if sha and hashlib.sha256(md.get("protocol_toml", "").encode("utf-8")).hexdigest() != sha:
        return refuse("metadata", "the logged protocol does not match its logged SHA-256 (the file's "
                                  f"{lf.METADATA_NAME} record, which has no CRC, is damaged)")
    version = md.get("format_version")
    if version is not None and version != lf.FORMAT_VERSION:
        return refuse("metadata", f"log format {version!r}, this navstudy reads format {lf.FORMAT_VERSION!r} "
                                  "(a file of a newer navstudy: upgrade navstudy to analyse it)")
    if row["scenario"] not in SCENARIO_ORDER:
        return refuse("metadata", f"scenario {row['scenario']!r} is none of {', '.join(SCENARIO_ORDER)}")
    if row["condition"] not in PAPER_LEVELS:
        return refuse("metadata", f"condition {row['condition']!r} is none of {', '.join(PAPER_LEVELS)}")
    for key in METRICS:
        value = row[key]
        if value is None or (isinstance(value, float) and np.isnan(value)):
            continue  # not defined for this scenario
        if np.isinf(value):
            return refuse("values", f"{key} is {value} (the logged values overflow)")
        if value < 0 and key not in SIGNED_METRICS:
            return refuse("values", f"{key} = {value:g} is impossible (it is never below 0)")
    return None


def _unusable(r: str, ident: dict[str, Any], res: dict | None, err: str) -> TrialProblem | None:
    """Why a file read by :func:`_read_one` is not analysed (None: it is)."""
    who = {k: ident.get(k, "") for k in ("participant", "scenario", "condition")}
    if res is None:
        return TrialProblem(r, "unreadable", err, attempt=ident.get("attempt"), **who)
    md = res["metadata"]
    if not res["complete"] or res["salvaged"]:
        what = "; ".join(res["log_notes"]) or "the file is incomplete"
        return TrialProblem(r, "salvaged", f"not analysed: {what}", attempt=ident.get("attempt"), **who)
    if not md:
        return TrialProblem(r, "metadata", f"no {lf.METADATA_NAME} metadata: not analysed", **who)
    if md.get("counterfactual_of"):
        what = f"a counterfactual re-run of {md['counterfactual_of'][:12]}…: not part of the study"
        return TrialProblem(r, "counterfactual", what, **who)
    if err:
        return TrialProblem(r, "unreadable", err, **who)
    return None


def _registry_problems(
    data_dir: Path, reg: RegistryInfo, rows: list[dict], problems: list[TrialProblem]
) -> list[TrialProblem]:
    """What the registry says beyond the files: no attempts at all, aborted attempts without a file,
    complete attempts whose file is missing."""
    out = []
    if not reg.error and not reg.attempts and rows:
        out.append(
            TrialProblem(
                "registry.sqlite",
                "registry",
                "the registry records no trial attempts: the trial files are analysed as found",
                excluded=False,
            )
        )
    analysed = {r["file"] for r in rows}
    for a in reg.aborted:  # aborted attempts without any file
        if a.file not in analysed and not any(p.file.startswith(a.file) for p in [*problems, *out]):
            out.append(a)
    for path, (status, _note) in reg.attempts.items():
        if status == "complete" and not (data_dir / path).exists():
            out.append(TrialProblem(path, "missing", "the registry records it complete, but the file is missing"))
    return out


#: Columns of whole numbers (nullable: a value can be missing).
INT_COLUMNS = ("attempt", "position", "steps", "switches_activated", "tiles_real", "tiles_estimated", "tile_difference")


def _frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The trials table: columns :data:`COLUMNS`, ordered by scenario, participant, condition."""
    for r in rows:
        r["notes"] = "; ".join(r.pop("_notes"))
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    if len(df):
        df["_s"] = df["scenario"].map({s: i for i, s in enumerate(scenario_order(df["scenario"]))})
        df["_c"] = df["condition"].map({c: i for i, c in enumerate(condition_order(df["condition"]))})
        df = df.sort_values(["_s", "participant", "_c"], kind="stable").drop(columns=["_s", "_c"])
        df = df.reset_index(drop=True)
        for col in INT_COLUMNS:
            df[col] = df[col].astype("Int64")
    return df


def _row(rel: str, ident: dict, md: dict[str, str], res: dict, reg: RegistryInfo | None) -> dict[str, Any]:
    m: TrialMetrics = res["metrics"]
    participant = md.get("pseudonym") or ident.get("participant", "")
    try:
        attempt = int(md.get("attempt", ident.get("attempt", 0)))
    except ValueError:
        attempt = int(ident.get("attempt", 0))
    operator = md.get("operator", "")
    simulated = operator.startswith("simulated")
    if reg is not None and participant in reg.simulated:
        simulated = simulated or reg.simulated[participant]
    notes = list(m.notes)
    return {
        "participant": participant,
        "scenario": md.get("scenario") or ident.get("scenario", ""),
        "condition": md.get("condition") or ident.get("condition", ""),
        "attempt": attempt,
        "position": ident.get("position"),
        "file": rel,
        "operator": operator,
        "simulated": bool(simulated),
        "seed": md.get("seed", ""),
        "time_limit_s": m.time_limit_s,
        "completed": m.completed,
        "ended_by": m.ended_by,
        **m.values,
        "steps": m.steps,
        "duration_s": m.duration_s,
        "reader": res["reader"],
        "_notes": notes,
        "_series": res.get("series"),
    }


def _select(candidates: list[dict], problems: list[TrialProblem], reg: RegistryInfo | None) -> list[dict]:
    """The latest complete attempt per participant × scenario × condition; the others become problems."""
    kept: list[dict] = []
    for row in candidates:
        refused = _registry_refusal(row, reg)
        if refused is None:
            kept.append(row)
        else:
            problems.append(refused)
    return _latest(kept, problems)


def _registry_refusal(row: dict, reg: RegistryInfo | None) -> TrialProblem | None:
    """Why the registry keeps a file out of the analysis (an attempt not complete, a withdrawn
    participant), or None; a file the registry does not know gets a note."""
    if reg is None:
        return None
    who = {k: row[k] for k in ("participant", "scenario", "condition")}
    status = reg.attempts.get(row["file"])
    if status is None:
        if reg.attempts:
            row["_notes"].append("the registry has no attempt for this file")
    elif status[0] != "complete":
        reason = f": {status[1]}" if status[1] else ""
        what = f"the registry records this attempt as {status[0]}{reason}: not analysed"
        return TrialProblem(row["file"], "registry", what, attempt=row["attempt"], **who)
    if row["participant"] in reg.withdrawn:
        what = f"{row['participant']} withdrew ({reg.withdrawn[row['participant']]}): not analysed"
        return TrialProblem(row["file"], "withdrawn", what, attempt=row["attempt"], **who)
    return None


def _latest(kept: list[dict], problems: list[TrialProblem]) -> list[dict]:
    """The row of the latest attempt of each participant × scenario × condition; the older ones (and a
    second file of the same attempt) become problems."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for row in kept:
        groups.setdefault((row["participant"], row["scenario"], row["condition"]), []).append(row)
    out = []
    for rows in groups.values():
        rows.sort(key=lambda r: (r["attempt"], r["file"]))
        latest = rows[-1]
        for old in rows[:-1]:
            same = old["attempt"] == latest["attempt"]
            problems.append(
                TrialProblem(
                    old["file"],
                    "duplicate" if same else "superseded",
                    (f"attempt {old['attempt']} also in {latest['file']}" if same else f"attempt {old['attempt']}")
                    + f"; the latest complete attempt ({latest['file']}) is analysed",
                    participant=old["participant"],
                    scenario=old["scenario"],
                    condition=old["condition"],
                    attempt=old["attempt"],
                )
            )
        out.append(latest)
    return out


# --------------------------------------------------------------------------------------------------
# time series for the figures


@dataclass
class TrialSeries:
    """What the figures plot of one trial: λ_min(P⁻¹) over time, both trajectories, the tile events."""

    file: str
    condition: str
    t_s: np.ndarray
    lambda_min_info: np.ndarray
    truth_xy: np.ndarray
    estimate_xy: np.ndarray
    events: Events
    layout: Layout


def trial_series(data_dir: str | Path, file: str) -> TrialSeries:
    """Read the series of one trial (``file`` relative to the data folder, as in the trials table)."""
    return log_series(read_log(Path(data_dir) / file), file)


def log_series(log: LogData, file: str) -> TrialSeries:
    """The series of one trial from its read log (:func:`experiment.log.reader.read_log`)."""
    cov = log.topic(lf.TOPIC_COVARIANCE)
    lam = np.fromiter((float(p["lambda_min_info"]) for p in cov.payloads), float, len(cov))
    return TrialSeries(
        file=file,
        condition=log.metadata.get("condition", ""),
        t_s=cov.times.astype(float) / 1e9,
        lambda_min_info=lam,
        truth_xy=pose_positions(log.topic(lf.TOPIC_TRUTH_POSE)),
        estimate_xy=pose_positions(log.topic(lf.TOPIC_ESTIMATE_POSE)),
        events=Events.of(log.topic(lf.TOPIC_TASK_EVENTS)),
        layout=protocol_layout(log.metadata.get("protocol_toml", ""), log.metadata.get("scenario", "")),
    )


def representative(trials: pd.DataFrame, scenario: str, metric: str, conditions: Sequence[str]) -> str | None:
    """The participant closest to the median in ``metric`` over the conditions (complete participants):
    the smallest Σ_conditions |value − median| / SD (SD over participants; 1 where it is 0)."""
    sub = trials[trials["scenario"] == scenario]
    wide = sub.pivot_table(index="participant", columns="condition", values=metric, aggfunc="first")
    wide = wide.reindex(columns=list(conditions)).dropna()
    if wide.empty:
        return None
    med = wide.median()
    sd = wide.std(ddof=1).fillna(0.0).replace(0.0, 1.0)
    score = ((wide - med).abs() / sd).sum(axis=1)
    return str(score.idxmin())
