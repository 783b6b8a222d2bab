"""The registry's rows as plain frozen dataclasses, their conversion from SQLite rows, and stored values.

Times are ISO 8601 strings with their UTC offset (:func:`now_iso`, :func:`normalize_time`); a result dict
is stored as JSON (numpy scalars and arrays, paths included: :func:`json_default`).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from participants.counterbalance import Plan
from participants.errors import ParticipantsError

HANDEDNESS = ("left", "right", "ambidextrous")
HAPTIC_EXPERIENCE = ("none", "some", "expert")
STATUSES = ("planned", "running", "complete", "aborted")
SOURCES = ("terminal", "csv", "simulated", "api")


def now_iso() -> str:
    """The current time, UTC, ISO 8601 with seconds (e.g. ``2026-05-09T07:35:25+00:00``)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def normalize_time(text: str, what: str = "time") -> str:
    """An ISO 8601 time as stored: a naive time is taken as local time and given its UTC offset."""
    try:
        t = datetime.fromisoformat(text.strip())
    except ValueError:
        raise ParticipantsError(
            f"{what} {text!r} is not an ISO 8601 time; expected e.g. 2026-05-09T14:30 or 2026-05-09T14:30+02:00"
        ) from None
    if t.tzinfo is None:
        t = t.astimezone()
    return t.isoformat(timespec="seconds")


# --------------------------------------------------------------------------------------------------
# rows


@dataclass(frozen=True)
class Participant:
    pseudonym: str
    enrolment_index: int
    enrolled_at: str
    consent_time: str | None
    age: int | None
    gender: str | None
    handedness: str | None
    haptic_experience: str | None
    notes: str
    withdrawn: bool
    withdrawn_at: str | None
    withdrawal_reason: str | None
    simulated: bool


@dataclass(frozen=True)
class StoredPlan:
    pseudonym: str
    plan: Plan
    replaces: str | None
    created_at: str


@dataclass(frozen=True)
class Attempt:
    id: int
    pseudonym: str
    scenario: str
    condition: str
    position: int
    attempt: int
    path: str
    seed: int
    status: str
    sha256: str | None
    started_at: str | None
    ended_at: str | None
    note: str
    result: dict[str, Any] | None


@dataclass(frozen=True)
class QuestionnaireAnswers:
    """``ratings[scenario][condition]`` on the study's scale; ``preferred[scenario]`` a condition."""

    ratings: dict[str, dict[str, int]]
    preferred: dict[str, str]


@dataclass(frozen=True)
class QuestionnaireRecord:
    id: int
    pseudonym: str
    submitted_at: str
    source: str
    simulated: bool
    superseded_at: str | None
    answers: QuestionnaireAnswers


def participant_row(row: sqlite3.Row) -> Participant:
    return Participant(
        pseudonym=row["pseudonym"],
        enrolment_index=row["enrolment_index"],
        enrolled_at=row["enrolled_at"],
        consent_time=row["consent_time"],
        age=row["age"],
        gender=row["gender"],
        handedness=row["handedness"],
        haptic_experience=row["haptic_experience"],
        notes=row["notes"],
        withdrawn=bool(row["withdrawn"]),
        withdrawn_at=row["withdrawn_at"],
        withdrawal_reason=row["withdrawal_reason"],
        simulated=bool(row["simulated"]),
    )


def attempt_row(row: sqlite3.Row) -> Attempt:
    return Attempt(
        id=row["id"],
        pseudonym=row["pseudonym"],
        scenario=row["scenario"],
        condition=row["condition"],
        position=row["position"],
        attempt=row["attempt"],
        path=row["path"],
        seed=row["seed"],
        status=row["status"],
        sha256=row["sha256"],
        started_at=row["started_at"],
        ended_at=row["ended_at"],
        note=row["note"],
        result=None if row["result"] is None else json.loads(row["result"]),
    )


def json_default(value: Any) -> Any:
    for attr in ("item", "tolist"):  # numpy scalars and arrays
        if hasattr(value, attr):
            return getattr(value, attr)()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def stored_plan_row(row: sqlite3.Row) -> StoredPlan:
    cond = json.loads(row["condition_order"])
    plan = Plan(
        plan_index=row["plan_index"],
        method=row["method"],
        seed=row["seed"],
        williams_row=row["williams_row"],
        scenario_order=tuple(json.loads(row["scenario_order"])),
        condition_order={s: tuple(v) for s, v in cond.items()},
    )
    return StoredPlan(row["pseudonym"], plan, row["replaces"], row["created_at"])
