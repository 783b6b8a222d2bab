"""The study protocol (``protocols/study.toml``) as a frozen dataclass.

The file is data, not code: name, planned number of participants, seed, counterbalancing method,
the conditions, the scenarios (each pointing at its own scenario protocol, e.g. ``power_grid.toml``,
resolved relative to the study file), breaks, what a participant is told before each scenario and
condition, and the questionnaire wording. :func:`load_study` checks every key; a bad file raises
:class:`~participants.errors.StudyFileError` with one message naming the file, the key, the value and
what was expected — unknown keys included — and never a traceback. Each scenario entry's protocol file
must exist and be a protocol of that scenario (its ``[protocol] scenario`` is the entry's name; read with
``tomllib`` only, the protocol's own checks are the experiment's).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import protocols
from participants.errors import StudyFileError

METHODS = ("williams", "random")
SCENARIO_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
CONDITION_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9-]*$")
MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of the study: ``protocol`` is the scenario file, resolved against the study file."""

    name: str
    protocol: Path
    title: str
    instructions: str
    break_after_s: float


@dataclass(frozen=True)
class QuestionnaireSettings:
    """Wording and scale of the post-session questionnaire (the paper: 0–10, "very low"–"very high")."""

    scale_min: int = 0
    scale_max: int = 10
    low_anchor: str = "very low"
    high_anchor: str = "very high"
    rating_question: str = "How effective was this condition at helping you complete the task?"
    preference_question: str = "Which condition was the most effective at completing the task?"


@dataclass(frozen=True)
class Study:
    """A loaded study protocol. ``conditions`` and ``scenarios`` keep the file's order."""

    path: Path
    name: str
    title: str
    n_participants: int
    seed: int
    counterbalancing: str
    conditions: tuple[str, ...]
    scenarios: tuple[ScenarioSpec, ...]
    between_trials_s: float
    between_scenarios_s: float
    condition_instructions: tuple[tuple[str, str], ...]
    questionnaire: QuestionnaireSettings

    @property
    def scenario_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.scenarios)

    def scenario(self, name: str) -> ScenarioSpec:
        for spec in self.scenarios:
            if spec.name == name:
                return spec
        raise StudyFileError(f"{self.path}: no scenario {name!r}; the study has: {', '.join(self.scenario_names)}")

    def instructions_for(self, condition: str) -> str:
        return dict(self.condition_instructions)[condition]

    def design(self) -> dict[str, Any]:
        """The parameters that fix every participant's plan (stored in the registry at first use)."""
        return {
            "name": self.name,
            "seed": self.seed,
            "counterbalancing": self.counterbalancing,
            "conditions": list(self.conditions),
            "scenarios": list(self.scenario_names),
        }


def default_protocol_path() -> Path:
    """``./protocols/study.toml`` if it exists, else the study file shipped next to this package."""
    local = Path("protocols") / "study.toml"
    if local.is_file():
        return local
    return protocols.shipped("study")


# --------------------------------------------------------------------------------------------------
# checking


class _Checker:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, message: str) -> StudyFileError:
        return StudyFileError(f"{self.path}: {message}")

    def table(self, parent: dict, key: str, where: str, *, required: bool = True) -> dict:
        full = f"{where}.{key}" if where else key
        if key not in parent:
            if required:
                raise self.fail(f"missing table [{full}]")
            return {}
        value = parent[key]
        if not isinstance(value, dict):
            raise self.fail(f"key '{full}': value {value!r} is not a table; expected a [{full}] table")
        return value

    def keys(self, table: dict, allowed: tuple[str, ...], where: str) -> None:
        for key, value in table.items():
            if key not in allowed:
                full = f"{where}.{key}" if where else key
                raise self.fail(f"unknown key '{full}' (value {value!r}); expected one of: {', '.join(allowed)}")

    def value(self, table: dict, key: str, where: str, kind: str, *, default: Any = ..., **limits: Any) -> Any:
        full = f"{where}.{key}" if where else key
        if key not in table:
            if default is ...:
                raise self.fail(f"missing key '{full}' ({_EXPECTED[kind](limits)})")
            return default
        value = table[key]
        ok = _CHECKS[kind](value, limits)
        if not ok:
            raise self.fail(f"key '{full}': value {value!r} is not valid; expected {_EXPECTED[kind](limits)}")
        return value


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _in_range(v: float, lim: dict) -> bool:
    return lim.get("min", float("-inf")) <= v <= lim.get("max", float("inf"))


def _range_text(lim: dict) -> str:
    lo, hi = lim.get("min"), lim.get("max")
    if lo is not None and hi is not None:
        return f" from {lo} to {hi}"
    if lo is not None:
        return f" ≥ {lo}"
    if hi is not None:
        return f" ≤ {hi}"
    return ""


_CHECKS = {
    "int": lambda v, lim: _is_int(v) and _in_range(v, lim),
    "number": lambda v, lim: (_is_int(v) or (isinstance(v, float) and math.isfinite(v))) and _in_range(v, lim),
    "text": lambda v, lim: isinstance(v, str) and (not lim.get("nonempty") or v.strip() != ""),
    "choice": lambda v, lim: isinstance(v, str) and v in lim["choices"],
    "pattern": lambda v, lim: isinstance(v, str) and lim["regex"].match(v) is not None,
}
_EXPECTED = {
    "int": lambda lim: "a whole number" + _range_text(lim),
    "number": lambda lim: "a number" + _range_text(lim),
    "text": lambda lim: "a non-empty string" if lim.get("nonempty") else "a string",
    "choice": lambda lim: "one of " + ", ".join(repr(c) for c in lim["choices"]),
    "pattern": lambda lim: lim["what"],
}

_STUDY_KEYS = ("name", "title", "participants", "seed", "counterbalancing", "conditions")
_TOP_KEYS = ("study", "breaks", "scenarios", "condition_instructions", "questionnaire")
_SCENARIO_KEYS = ("name", "protocol", "title", "instructions", "break_after_s")
_BREAK_KEYS = ("between_trials_s", "between_scenarios_s")
_QUESTIONNAIRE_KEYS = (
    "scale_min",
    "scale_max",
    "low_anchor",
    "high_anchor",
    "rating_question",
    "preference_question",
)
_CONDITION_WHAT = "a condition label: letters, digits and '-' (no '_', no spaces), e.g. 'CG-H'"
_SCENARIO_WHAT = "a scenario name: lower-case letters, digits and '_', starting with a letter"


def load_study(path: str | Path) -> Study:
    """Read and check a study protocol file; raise :class:`StudyFileError` with one clear message.

    Last, each scenario entry's protocol file is read (TOML only) and its ``[protocol] scenario`` must be
    the entry's name: a study cannot run one scenario's trials under another's label.
    """
    path = Path(path)
    c = _Checker(path)
    data = _read_toml(c, path)
    c.keys(data, _TOP_KEYS, "")
    name, title, n_participants, seed, method, conditions = _study_table(c, data)
    br = c.table(data, "breaks", "", required=False)
    c.keys(br, _BREAK_KEYS, "breaks")
    between_trials = float(c.value(br, "between_trials_s", "breaks", "number", default=0, min=0))
    between_scenarios = float(c.value(br, "between_scenarios_s", "breaks", "number", default=0, min=0))
    scenarios = _scenarios(c, data, path)
    instr = _condition_instructions(c, data, conditions)
    qs = _questionnaire(c, data)
    for i, spec in enumerate(scenarios):
        _check_scenario_kind(c, f"scenarios[{i}]", spec)
    return Study(
        path=path,
        name=name,
        title=title,
        n_participants=n_participants,
        seed=seed,
        counterbalancing=method,
        conditions=tuple(conditions),
        scenarios=tuple(scenarios),
        between_trials_s=between_trials,
        between_scenarios_s=between_scenarios,
        condition_instructions=instr,
        questionnaire=qs,
    )


def _read_toml(c: _Checker, path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise c.fail("no such file") from None
    except OSError as exc:
        raise c.fail(f"cannot be read: {exc.strerror}") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise c.fail("is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise c.fail(f"is not valid TOML: {exc}") from None


def _study_table(c: _Checker, data: dict[str, Any]) -> tuple[str, str, int, int, str, list[str]]:
    """``[study]``: name, title, participants, seed, counterbalancing, conditions."""
    st = c.table(data, "study", "")
    c.keys(st, _STUDY_KEYS, "study")
    name = c.value(st, "name", "study", "text", nonempty=True)
    title = c.value(st, "title", "study", "text", default=name)
    n_participants = c.value(st, "participants", "study", "int", min=1, max=100000)
    seed = c.value(st, "seed", "study", "int", min=0, max=MAX_SEED)
    method = c.value(st, "counterbalancing", "study", "choice", choices=METHODS)
    conditions = st.get("conditions")
    if "conditions" not in st:
        raise c.fail('missing key \'study.conditions\' (a list of condition labels, e.g. ["N", "CG-H"])')
    if not isinstance(conditions, list) or len(conditions) < 2:
        raise c.fail(
            f"key 'study.conditions': value {conditions!r} is not valid; expected a list of at least "
            "two condition labels"
        )
    for i, label in enumerate(conditions):
        if not (isinstance(label, str) and CONDITION_LABEL.match(label)):
            raise c.fail(f"key 'study.conditions[{i}]': value {label!r} is not valid; expected {_CONDITION_WHAT}")
    dupes = sorted({x for x in conditions if conditions.count(x) > 1})
    if dupes:
        raise c.fail(f"key 'study.conditions': value {conditions!r} lists {', '.join(dupes)} more than once")
    return name, title, n_participants, seed, method, conditions


def _scenarios(c: _Checker, data: dict[str, Any], path: Path) -> list[ScenarioSpec]:
    """``[[scenarios]]``: one entry per scenario, its protocol resolved against the study file."""
    sc = data.get("scenarios")
    if "scenarios" not in data:
        raise c.fail("missing [[scenarios]] (one table per scenario, with name and protocol)")
    if not isinstance(sc, list) or not sc or not all(isinstance(s, dict) for s in sc):
        raise c.fail(f"key 'scenarios': value {sc!r} is not valid; expected one or more [[scenarios]] tables")
    scenarios = []
    for i, s in enumerate(sc):
        where = f"scenarios[{i}]"
        c.keys(s, _SCENARIO_KEYS, where)
        sname = c.value(s, "name", where, "pattern", regex=SCENARIO_NAME, what=_SCENARIO_WHAT)
        proto = c.value(s, "protocol", where, "text", nonempty=True)
        scenarios.append(
            ScenarioSpec(
                name=sname,
                protocol=(path.parent / proto),
                title=c.value(s, "title", where, "text", default=sname),
                instructions=c.value(s, "instructions", where, "text", default=""),
                break_after_s=float(c.value(s, "break_after_s", where, "number", default=0, min=0)),
            )
        )
    names = [s.name for s in scenarios]
    dupes = sorted({x for x in names if names.count(x) > 1})
    if dupes:
        raise c.fail(f"key 'scenarios': scenario name {dupes[0]!r} is used more than once")
    return scenarios


def _condition_instructions(c: _Checker, data: dict[str, Any], conditions: list[str]) -> tuple[tuple[str, str], ...]:
    ci = c.table(data, "condition_instructions", "")
    for key, value in ci.items():
        if key not in conditions:
            raise c.fail(
                f"unknown key 'condition_instructions.{key}' (value {value!r}); expected one of the "
                f"conditions: {', '.join(conditions)}"
            )
    return tuple((label, c.value(ci, label, "condition_instructions", "text", nonempty=True)) for label in conditions)


def _questionnaire(c: _Checker, data: dict[str, Any]) -> QuestionnaireSettings:
    q = c.table(data, "questionnaire", "", required=False)
    c.keys(q, _QUESTIONNAIRE_KEYS, "questionnaire")
    d = QuestionnaireSettings()
    qs = QuestionnaireSettings(
        scale_min=c.value(q, "scale_min", "questionnaire", "int", default=d.scale_min, min=0, max=1000),
        scale_max=c.value(q, "scale_max", "questionnaire", "int", default=d.scale_max, min=1, max=1000),
        low_anchor=c.value(q, "low_anchor", "questionnaire", "text", default=d.low_anchor),
        high_anchor=c.value(q, "high_anchor", "questionnaire", "text", default=d.high_anchor),
        rating_question=c.value(q, "rating_question", "questionnaire", "text", default=d.rating_question),
        preference_question=c.value(q, "preference_question", "questionnaire", "text", default=d.preference_question),
    )
    if qs.scale_max <= qs.scale_min:
        raise c.fail(
            f"key 'questionnaire.scale_max': value {qs.scale_max!r} is not valid; expected a whole number "
            f"greater than questionnaire.scale_min ({qs.scale_min})"
        )
    return qs


def protocol_scenario(path: Path) -> str:
    """The ``[protocol] scenario`` of a scenario protocol file, read as TOML only (the protocol itself is
    checked by the experiment when a trial runs); a :class:`ValueError` says what is wrong with the file."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError("does not exist") from None
    except OSError as exc:
        raise ValueError(f"cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError("is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"is not valid TOML: {exc}") from None
    table = data.get("protocol")
    kind = table.get("scenario") if isinstance(table, dict) else None
    if not isinstance(kind, str) or not kind:
        raise ValueError("has no [protocol] scenario, so it is not a scenario protocol (e.g. power_grid.toml)")
    return kind


def _check_scenario_kind(c: _Checker, where: str, spec: ScenarioSpec) -> None:
    """The entry's protocol file must be a protocol of the entry's scenario."""
    try:
        kind = protocol_scenario(spec.protocol)
    except ValueError as exc:
        raise c.fail(f"key '{where}.protocol' (scenario {spec.name!r}): {spec.protocol} {exc}") from None
    if kind != spec.name:
        raise c.fail(
            f"key '{where}.protocol' (scenario {spec.name!r}): {spec.protocol} is a protocol of scenario "
            f"{kind!r}, not {spec.name!r}; point the entry at a {spec.name} protocol"
        )
