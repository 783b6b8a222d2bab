"""Tidy CSV tables from the registry, for ``navstudy export`` and for any statistics package.

:func:`export_tables` writes into ``out_dir``:

``trials.csv``
    one row per trial attempt (planned, running, complete and aborted — filter on ``status``):
    participant, scenario, scenario_position (1-based place of the scenario in the participant's
    order), condition, position, attempt, status, file (relative to the data folder, POSIX), sha256,
    seed, started_at, ended_at, simulated, withdrawn, note — then the metric columns of
    ``trial_metrics`` joined on ``file`` if that frame has a ``file`` column (absolute paths inside the
    data folder are made relative), else on participant, scenario, condition and attempt. Identity
    columns present in both must agree, else the export is refused naming the file. Metric rows that
    match no attempt are written to ``unmatched_metrics.csv``.
``questionnaire.csv``
    one row per current answer: participant, scenario, condition, rating, preferred (1/0), simulated,
    source, submitted_at. (Superseded answers stay in the registry.) Reads back with
    ``navstudy questionnaire --from-csv``.
``participants.csv``
    participant, enrolment_index, plan_index, method, williams_row (0-based, empty for random),
    scenario_order (``a;b``),
    withdrawn, withdrawn_at, simulated — no demographics.
``demographics.csv``
    only with ``with_demographics=True``: participant, age, gender, handedness, haptic_experience,
    consent_time, withdrawal_reason, notes.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from participants.errors import ParticipantsError
from participants.registry import Participant, Registry

TRIAL_COLUMNS = [
    "participant",
    "scenario",
    "scenario_position",
    "condition",
    "position",
    "attempt",
    "status",
    "file",
    "sha256",
    "seed",
    "started_at",
    "ended_at",
    "simulated",
    "withdrawn",
    "note",
]
PARTICIPANT_COLUMNS = [
    "participant",
    "enrolment_index",
    "plan_index",
    "method",
    "williams_row",
    "scenario_order",
    "withdrawn",
    "withdrawn_at",
    "simulated",
]
DEMOGRAPHIC_COLUMNS = [
    "participant",
    "age",
    "gender",
    "handedness",
    "haptic_experience",
    "consent_time",
    "withdrawal_reason",
    "notes",
]
_IDENTITY = ["participant", "scenario", "condition", "position", "attempt"]


def _relative_file(value: object, data_dir: Path) -> str:
    p = Path(str(value))
    if p.is_absolute():
        try:
            return p.resolve().relative_to(data_dir.resolve()).as_posix()
        except ValueError:
            return p.as_posix()
    return p.as_posix()


def trials_frame(registry: Registry) -> pd.DataFrame:
    people = {p.pseudonym: p for p in registry.participants()}
    orders = {sp.pseudonym: list(sp.plan.scenario_order) for sp in registry.plans()}
    rows = []
    for a in registry.attempts():
        p = people[a.pseudonym]
        rows.append(
            {
                "participant": a.pseudonym,
                "scenario": a.scenario,
                "scenario_position": orders[a.pseudonym].index(a.scenario) + 1,
                "condition": a.condition,
                "position": a.position,
                "attempt": a.attempt,
                "status": a.status,
                "file": a.path,
                "sha256": a.sha256,
                "seed": str(a.seed),  # 63-bit: kept exact as text
                "started_at": a.started_at,
                "ended_at": a.ended_at,
                "simulated": int(p.simulated),
                "withdrawn": int(p.withdrawn),
                "note": a.note,
            }
        )
    return pd.DataFrame(rows, columns=TRIAL_COLUMNS)


def _join_metrics(trials: pd.DataFrame, metrics: pd.DataFrame, data_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    metrics = metrics.copy()
    if "file" in metrics.columns:
        keys = ["file"]
        metrics["file"] = [_relative_file(v, data_dir) for v in metrics["file"]]
    elif all(c in metrics.columns for c in ("participant", "scenario", "condition", "attempt")):
        keys = ["participant", "scenario", "condition", "attempt"]
        metrics["attempt"] = metrics["attempt"].astype(int)
    else:
        raise ParticipantsError(
            "trial metrics need a 'file' column, or participant, scenario, condition and attempt columns, "
            f"to be joined to the attempts; they have: {', '.join(map(str, metrics.columns))}"
        )
    dup = metrics.duplicated(keys, keep=False)
    if dup.any():
        first = metrics.loc[dup, keys].iloc[0].tolist()
        raise ParticipantsError(f"trial metrics have more than one row for {', '.join(map(str, first))}")
    overlap = [c for c in metrics.columns if c in trials.columns and c not in keys]
    clash = [c for c in overlap if c not in _IDENTITY]
    if clash:
        raise ParticipantsError(
            f"trial metrics have column(s) {', '.join(clash)} that the attempts table already has; rename them"
        )
    merged = trials.merge(metrics, on=keys, how="left", suffixes=("", "__metric"), indicator=True)
    for c in overlap:
        m = merged[merged["_merge"] == "both"]
        bad = m[m[c].astype(str) != m[f"{c}__metric"].astype(str)]
        if len(bad):
            r = bad.iloc[0]
            raise ParticipantsError(
                f"trial metrics for {r['file']}: {c} is {r[c + '__metric']!r} there but {r[c]!r} in the registry"
            )
        merged = merged.drop(columns=[f"{c}__metric"])
    merged = merged.drop(columns=["_merge"])
    matched = metrics.merge(trials[keys], on=keys, how="left", indicator=True)
    unmatched = matched[matched["_merge"] == "left_only"].drop(columns=["_merge"])
    return merged, unmatched


EXPORT_FILES = ("trials.csv", "questionnaire.csv", "participants.csv", "demographics.csv", "unmatched_metrics.csv")


def export_tables(
    data_dir: str | Path,
    out_dir: str | Path,
    trial_metrics: pd.DataFrame | None,
    with_demographics: bool = False,
    *,
    force: bool = False,
) -> dict[str, Path]:
    """Write the tidy tables (module docstring); return ``{table name: path}`` of the files written.

    An ``out_dir`` that already holds any of the tables is refused unless ``force`` (nothing is
    overwritten without being asked); one that is a file, or cannot be made, is refused naming it.
    """
    data_dir = Path(data_dir)
    out_dir = Path(out_dir)
    registry = Registry(data_dir, read_only=True)
    _check_out_dir(out_dir, force)
    tables: dict[str, pd.DataFrame] = {}
    trials = trials_frame(registry)
    if trial_metrics is not None:
        trials, unmatched = _join_metrics(trials, trial_metrics, data_dir)
        if len(unmatched):
            tables["unmatched_metrics"] = unmatched
    tables["trials"] = trials
    tables["questionnaire"] = questionnaire_frame(registry)
    people = registry.participants()
    tables["participants"] = participants_frame(registry, people)
    if with_demographics:
        tables["demographics"] = demographics_frame(people)
    written: dict[str, Path] = {}
    for name, table in tables.items():
        written[name] = out_dir / f"{name}.csv"
        try:
            table.to_csv(written[name], index=False)
        except OSError as exc:
            raise ParticipantsError(f"cannot write {written[name]}: {exc.strerror or exc}") from None
    return written


def _check_out_dir(out_dir: Path, force: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise ParticipantsError(f"--out {out_dir} is a file: give a folder for the tables")
    found = [name for name in EXPORT_FILES if (out_dir / name).exists()]
    if found and not force:
        raise ParticipantsError(
            f"{out_dir} already holds {', '.join(found)}: the tables are not replaced unless you give --force "
            "(or choose another --out folder)"
        )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParticipantsError(f"cannot create the folder {out_dir}: {exc.strerror or exc}") from None


_QUESTIONNAIRE_COLUMNS = [
    "participant",
    "scenario",
    "condition",
    "rating",
    "preferred",
    "simulated",
    "source",
    "submitted_at",
]


def questionnaire_frame(registry: Registry) -> pd.DataFrame:
    """One row per current questionnaire rating (``preferred`` 1 on the scenario's preferred condition)."""
    qrows = []
    for rec in registry.questionnaires():
        for scenario, per in rec.answers.ratings.items():
            for condition, rating in per.items():
                qrows.append(
                    {
                        "participant": rec.pseudonym,
                        "scenario": scenario,
                        "condition": condition,
                        "rating": rating,
                        "preferred": int(rec.answers.preferred.get(scenario) == condition),
                        "simulated": int(rec.simulated),
                        "source": rec.source,
                        "submitted_at": rec.submitted_at,
                    }
                )
    return pd.DataFrame(qrows, columns=_QUESTIONNAIRE_COLUMNS)


def participants_frame(registry: Registry, people: list[Participant]) -> pd.DataFrame:
    """One row per participant: enrolment, plan slot and orders, withdrawal (no demographics)."""
    plans = {sp.pseudonym: sp.plan for sp in registry.plans()}
    prow = [
        {
            "participant": p.pseudonym,
            "enrolment_index": p.enrolment_index,
            "plan_index": plans[p.pseudonym].plan_index,
            "method": plans[p.pseudonym].method,
            "williams_row": plans[p.pseudonym].williams_row,
            "scenario_order": ";".join(plans[p.pseudonym].scenario_order),
            "withdrawn": int(p.withdrawn),
            "withdrawn_at": p.withdrawn_at,
            "simulated": int(p.simulated),
        }
        for p in people
    ]
    return pd.DataFrame(prow, columns=PARTICIPANT_COLUMNS).astype({"williams_row": "Int64"})


def demographics_frame(people: list[Participant]) -> pd.DataFrame:
    drow = [
        {
            "participant": p.pseudonym,
            "age": p.age,
            "gender": p.gender,
            "handedness": p.handedness,
            "haptic_experience": p.haptic_experience,
            "consent_time": p.consent_time,
            "withdrawal_reason": p.withdrawal_reason,
            "notes": p.notes,
        }
        for p in people
    ]
    return pd.DataFrame(drow, columns=DEMOGRAPHIC_COLUMNS).astype({"age": "Int64"})
