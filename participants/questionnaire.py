"""The post-session questionnaire: 0–10 perceived effectiveness per condition and scenario, and the
preferred condition per scenario (Cognetti et al. 2020, Sec. V: 11-point bipolar Likert-type scales,
0 "very low" … 10 "very high"; the scale and wording come from the study protocol).

Three ways in, one validation:

* :func:`ask_questionnaire` — in the terminal through ``input()`` (so tests drive it through stdin). A
  rating that is not a whole number on the scale (``11``, ``x``) is refused with a message and asked
  again. The preferred condition is its label (any case) or its trial number in that scenario.
* :func:`read_csv_answers` — a CSV file with columns ``participant`` (optional when the pseudonym is
  given), ``scenario``, ``condition``, ``rating``, ``preferred`` (1 on the preferred condition's row, 0
  or empty elsewhere; yes/no and true/false are accepted too); other columns are ignored, so the
  ``questionnaire.csv`` written by :func:`participants.export.export_tables` reads back. Row numbers in
  messages count the header as row 1, as spreadsheets do.
* :func:`simulated_ratings` — simulated participants answer through the rating model below.

Rating model for simulated participants (:class:`RatingModel`)
    For each scenario and condition, the experienced quality q ∈ [0, 1] is the weighted mean of the
    components whose metrics are present in that trial's performance dict:

    ======== =========================================== ================
    weight   component                                   metric(s)
    ======== =========================================== ================
    0.4      1 − clip(completion_time_normalized, 0, 1)  completion_time_normalized
    0.3      switches_activated / n_switches (4)         switches_activated
    0.3      tiles_real / n_tiles (100)                  tiles_real
    0.1      1 − clip(|tile_difference| / n_tiles, 0, 1) tile_difference
    0.2      λ / max over the scenario's conditions of λ lambda_min_info_mean
    ======== =========================================== ================

    (``λ`` = ``lambda_min_info_mean``, relative to the best condition this participant experienced in
    that scenario: ratings are relative judgements, and λ has no absolute scale a person feels.)
    rating = clip(floor(lo + (hi − lo)·q + ε + ½), lo, hi), ε ~ N(0, noise_sd²) with noise_sd = 1.0,
    one draw per rating, scenarios and conditions taken in sorted order. The rating is monotone in
    every metric for fixed noise: non-decreasing in switches, tiles_real and λ, non-increasing in
    completion time and tile difference. Preferred = the highest-rated condition, ties broken by
    ``rng.choice`` over the tied labels in sorted order. A trial with none of the metrics is an error.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from participants.counterbalance import Plan
from participants.errors import ParticipantsError
from participants.pseudonyms import validate_pseudonym
from participants.registry import QuestionnaireAnswers, QuestionnaireRecord, Registry
from participants.study import Study

__all__ = [
    "QuestionnaireAnswers",
    "RatingModel",
    "ask_questionnaire",
    "parse_preferred",
    "parse_rating",
    "performance_from_registry",
    "read_csv_answers",
    "simulate_questionnaire",
    "simulated_ratings",
    "store_questionnaire",
    "validate_answers",
]


def _scale_text(study: Study) -> str:
    q = study.questionnaire
    return f"a whole number from {q.scale_min} to {q.scale_max}"


def parse_rating(text: str, study: Study) -> int:
    """The rating in ``text``, or ``ValueError`` with the message shown to the person."""
    q = study.questionnaire
    s = text.strip()
    try:
        value = int(s)
    except ValueError:
        raise ValueError(f"{s!r} is not a rating: enter {_scale_text(study)}") from None
    if not q.scale_min <= value <= q.scale_max:
        raise ValueError(f"{value} is outside the scale: enter {_scale_text(study)}")
    return value


def parse_preferred(text: str, conditions: tuple[str, ...] | list[str]) -> str:
    """A condition label (any case) or its 1-based trial number; ``ValueError`` otherwise."""
    s = text.strip()
    for c in conditions:
        if s.lower() == c.lower():
            return c
    if s.isdigit() and 1 <= int(s) <= len(conditions):
        return conditions[int(s) - 1]
    raise ValueError(
        f"{s!r} is not one of the conditions: enter one of {', '.join(conditions)} "
        f"or a trial number from 1 to {len(conditions)}"
    )


def validate_answers(study: Study, answers: QuestionnaireAnswers, where: str = "answers") -> None:
    """Every scenario and condition rated exactly once on the scale, one preferred condition each."""
    q = study.questionnaire
    for scenario in answers.ratings:
        if scenario not in study.scenario_names:
            raise ParticipantsError(f"{where}: {scenario!r} is not a scenario of the study")
    for scenario in study.scenario_names:
        per = answers.ratings.get(scenario, {})
        for condition in per:
            if condition not in study.conditions:
                raise ParticipantsError(f"{where}: {scenario}: {condition!r} is not a condition of the study")
        for condition in study.conditions:
            if condition not in per:
                raise ParticipantsError(f"{where}: {scenario}: no rating for condition {condition}")
            r = per[condition]
            if isinstance(r, bool) or not isinstance(r, int | np.integer) or not q.scale_min <= r <= q.scale_max:
                raise ParticipantsError(f"{where}: {scenario}/{condition}: rating {r!r} is not {_scale_text(study)}")
        pref = answers.preferred.get(scenario)
        if pref not in study.conditions:
            raise ParticipantsError(
                f"{where}: {scenario}: preferred condition {pref!r} is not one of {', '.join(study.conditions)}"
            )
    for scenario in answers.preferred:
        if scenario not in study.scenario_names:
            raise ParticipantsError(f"{where}: {scenario!r} is not a scenario of the study")


# --------------------------------------------------------------------------------------------------
# terminal


def ask_questionnaire(
    study: Study,
    plan: Plan,
    *,
    input_fn: Callable[[str], str] = input,
    out: TextIO | None = None,
) -> QuestionnaireAnswers:
    """Ask every rating and the preferred condition in the terminal, in the participant's order.

    Each scenario's conditions are listed in the order the participant did them, with the trial
    number, so the participant can tell them apart. Invalid answers are refused and asked again.
    End of input raises :class:`ParticipantsError` (nothing is stored).
    """
    out = out if out is not None else sys.stdout
    q = study.questionnaire

    def say(text: str = "") -> None:
        print(text, file=out, flush=True)

    def ask(prompt: str, parse: Callable[[str], Any]) -> Any:
        while True:
            try:
                text = input_fn(prompt)
            except EOFError:
                raise ParticipantsError(
                    "the questionnaire input ended before all answers were given; nothing was stored"
                ) from None
            try:
                return parse(text)
            except ValueError as exc:
                say(f"  {exc}")

    ratings: dict[str, dict[str, int]] = {}
    preferred: dict[str, str] = {}
    say(q.rating_question)
    say(f"Scale: {q.scale_min} = {q.low_anchor} … {q.scale_max} = {q.high_anchor}")
    for scenario in plan.scenario_order:
        order = plan.condition_order[scenario]
        say()
        say(study.scenario(scenario).title)
        ratings[scenario] = {}
        for i, condition in enumerate(order, start=1):
            ratings[scenario][condition] = ask(
                f"  trial {i} ({condition}): rating {q.scale_min}-{q.scale_max}: ",
                lambda t: parse_rating(t, study),
            )
        say(f"  {q.preference_question}")
        preferred[scenario] = ask(
            f"  preferred ({' / '.join(order)}, or trial number 1-{len(order)}): ",
            lambda t, order=order: parse_preferred(t, list(order)),
        )
    answers = QuestionnaireAnswers(ratings, preferred)
    validate_answers(study, answers)
    return answers


# --------------------------------------------------------------------------------------------------
# CSV

_TRUE = {"1", "yes", "y", "true"}
_FALSE = {"0", "no", "n", "false", ""}


def read_csv_answers(path: str | Path, study: Study, pseudonym: str | None = None) -> dict[str, QuestionnaireAnswers]:
    """Answers per participant from a CSV file (see the module docstring), fully validated.

    With ``pseudonym``, the ``participant`` column may be absent; if present, only that participant's
    rows are read. Errors name the file, the row and the column.
    """
    path = Path(path)
    reader, header = _csv_reader(path, pseudonym)
    ratings: dict[str, dict[str, dict[str, int]]] = {}
    seen: dict[tuple[str, str, str], int] = {}
    prefs: dict[tuple[str, str], list[tuple[int, str]]] = {}
    for rownum, row in enumerate(reader, start=2):
        if all((v or "").strip() == "" for v in row.values() if isinstance(v, str)):
            continue  # a blank line
        _check_width(path, rownum, row, header)
        who = (row.get("participant") or "").strip() if "participant" in header else pseudonym
        if not who:
            raise ParticipantsError(f"{path}: row {rownum}, column 'participant': empty")
        if pseudonym is not None and who != pseudonym:
            continue
        try:
            validate_pseudonym(who)
        except ParticipantsError as exc:
            raise ParticipantsError(f"{path}: row {rownum}, column 'participant': {exc}") from None
        scenario, condition, rating, preferred = _csv_row(path, rownum, row, study)
        key = (who, scenario, condition)
        if key in seen:
            raise ParticipantsError(
                f"{path}: row {rownum}: a second rating for {who}, {scenario}, {condition} "
                f"(the first is on row {seen[key]})"
            )
        seen[key] = rownum
        ratings.setdefault(who, {}).setdefault(scenario, {})[condition] = rating
        if preferred:
            prefs.setdefault((who, scenario), []).append((rownum, condition))
    if not ratings:
        raise ParticipantsError(f"{path}: no answers" + (f" for {pseudonym}" if pseudonym else ""))
    return {who: _csv_answers(path, study, who, per, prefs) for who, per in ratings.items()}


def _check_width(path: Path, rownum: int, row: dict[Any, Any], header: list[str]) -> None:
    """A row with more or fewer fields than the header (a shifted column, a stray delimiter) is refused."""
    extra = row.get(None) or []  # DictReader puts surplus fields under the key None
    short = sum(1 for h in header if row.get(h) is None)  # and gives None to the missing ones
    if extra or short:
        n = len(header) + len(extra) - short
        raise ParticipantsError(f"{path}: row {rownum}: {n} fields, but the header has {len(header)}")


def _csv_reader(path: Path, pseudonym: str | None) -> tuple[csv.DictReader, list[str]]:
    """The CSV reader (``,`` or ``;``) with a stripped header holding the needed columns."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParticipantsError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParticipantsError(f"{path}: cannot be read as UTF-8 text: {exc}") from None
    lines = text.splitlines()
    if not lines:
        raise ParticipantsError(f"{path}: is empty; expected a header row")
    delimiter = ";" if lines[0].count(";") > lines[0].count(",") else ","
    reader = csv.DictReader(lines, delimiter=delimiter)
    header = [h.strip() for h in (reader.fieldnames or [])]
    reader.fieldnames = header
    needed = ["scenario", "condition", "rating", "preferred"]
    if pseudonym is None:
        needed.insert(0, "participant")
    missing = [c for c in needed if c not in header]
    if missing:
        raise ParticipantsError(
            f"{path}: missing column(s) {', '.join(missing)}; the header is {', '.join(header) or '(empty)'} "
            f"and must include {', '.join(needed)}"
        )
    return reader, header


def _csv_row(path: Path, rownum: int, row: dict[str, Any], study: Study) -> tuple[str, str, int, bool]:
    """Scenario, condition, rating and the preferred flag of one row, each checked."""

    def cell(column: str) -> str:
        return (row.get(column) or "").strip()

    where = f"{path}: row {rownum}, column"
    scenario = cell("scenario")
    if scenario not in study.scenario_names:
        raise ParticipantsError(
            f"{where} 'scenario': {scenario!r} is not a scenario of the study; "
            f"expected one of {', '.join(study.scenario_names)}"
        )
    condition = cell("condition")
    if condition not in study.conditions:
        raise ParticipantsError(
            f"{where} 'condition': {condition!r} is not a condition of the study; "
            f"expected one of {', '.join(study.conditions)}"
        )
    try:
        rating = parse_rating(cell("rating"), study)
    except ValueError:
        raise ParticipantsError(
            f"{where} 'rating': {cell('rating')!r} is not valid; expected {_scale_text(study)}"
        ) from None
    flag = cell("preferred").lower()
    if flag not in _TRUE | _FALSE:
        raise ParticipantsError(
            f"{where} 'preferred': {cell('preferred')!r} is not valid; expected 1 or 0 (yes/no, true/false, or empty)"
        )
    return scenario, condition, rating, flag in _TRUE


def _csv_answers(
    path: Path,
    study: Study,
    who: str,
    ratings: dict[str, dict[str, int]],
    prefs: dict[tuple[str, str], list[tuple[int, str]]],
) -> QuestionnaireAnswers:
    """One participant's answers: every scenario × condition rated, exactly one preferred per scenario."""
    preferred: dict[str, str] = {}
    for scenario in study.scenario_names:
        if scenario not in ratings:
            raise ParticipantsError(f"{path}: {who}, {scenario}: no ratings")
        for condition in study.conditions:
            if condition not in ratings[scenario]:
                raise ParticipantsError(f"{path}: {who}, {scenario}: no rating for condition {condition}")
        marked = prefs.get((who, scenario), [])
        if len(marked) != 1:
            rows = f" (rows {', '.join(str(r) for r, _ in marked)})" if marked else ""
            raise ParticipantsError(
                f"{path}: {who}, {scenario}: {len(marked)} rows marked preferred{rows}; expected exactly one"
            )
        preferred[scenario] = marked[0][1]
    answers = QuestionnaireAnswers(ratings, preferred)
    validate_answers(study, answers, f"{path}: {who}")
    return answers


# --------------------------------------------------------------------------------------------------
# simulated participants


@dataclass(frozen=True)
class RatingModel:
    """Weights and constants of the simulated participants' rating model (module docstring)."""

    w_time: float = 0.4
    w_switches: float = 0.3
    w_tiles: float = 0.3
    w_tile_difference: float = 0.1
    w_information: float = 0.2
    n_switches: int = 4
    n_tiles: int = 100
    noise_sd: float = 1.0


def _clip01(x: float) -> float:
    return min(1.0, max(0.0, x))


def experienced_quality(
    metrics: Mapping[str, Any], best_information: float, model: RatingModel = RatingModel()
) -> float:
    """q ∈ [0, 1] of one trial (module docstring); ``best_information`` = max λ in the scenario."""
    parts: list[tuple[float, float]] = []
    if metrics.get("completion_time_normalized") is not None:
        parts.append((model.w_time, 1.0 - _clip01(float(metrics["completion_time_normalized"]))))
    if metrics.get("switches_activated") is not None:
        parts.append((model.w_switches, _clip01(float(metrics["switches_activated"]) / model.n_switches)))
    if metrics.get("tiles_real") is not None:
        parts.append((model.w_tiles, _clip01(float(metrics["tiles_real"]) / model.n_tiles)))
    if metrics.get("tile_difference") is not None:
        parts.append((model.w_tile_difference, 1.0 - _clip01(abs(float(metrics["tile_difference"])) / model.n_tiles)))
    if metrics.get("lambda_min_info_mean") is not None:
        lam = float(metrics["lambda_min_info_mean"])
        parts.append((model.w_information, _clip01(lam / best_information) if best_information > 0 else 0.0))
    total = sum(w for w, _ in parts)
    if not parts or total <= 0:
        raise ParticipantsError(
            "simulated rating: a trial has none of the metrics completion_time_normalized, switches_activated, "
            f"tiles_real, tile_difference, lambda_min_info_mean (got {sorted(metrics)})"
        )
    return sum(w * c for w, c in parts) / total


def simulated_ratings(
    performance: Mapping[str, Mapping[str, Mapping[str, Any]]],
    rng: np.random.Generator | int,
    *,
    model: RatingModel = RatingModel(),
    scale: tuple[int, int] = (0, 10),
) -> QuestionnaireAnswers:
    """The simulated participant's answers: ``performance[scenario][condition]`` → metrics dict."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    lo, hi = scale
    ratings: dict[str, dict[str, int]] = {}
    preferred: dict[str, str] = {}
    for scenario in sorted(performance):
        per = performance[scenario]
        if not per:
            raise ParticipantsError(f"simulated rating: no trials for scenario {scenario}")
        lams = [float(m["lambda_min_info_mean"]) for m in per.values() if m.get("lambda_min_info_mean") is not None]
        best = max(lams) if lams else 0.0
        ratings[scenario] = {}
        for condition in sorted(per):
            q = experienced_quality(per[condition], best, model)
            x = lo + (hi - lo) * q + float(rng.normal(0.0, model.noise_sd))
            ratings[scenario][condition] = int(min(hi, max(lo, math.floor(x + 0.5))))
        top = max(ratings[scenario].values())
        tied = sorted(c for c, r in ratings[scenario].items() if r == top)
        preferred[scenario] = str(tied[0] if len(tied) == 1 else rng.choice(tied))
    return QuestionnaireAnswers(ratings, preferred)


def performance_from_registry(registry: Registry, pseudonym: str) -> dict[str, dict[str, dict[str, Any]]]:
    """``performance[scenario][condition]`` from the results stored with the complete attempts."""
    perf: dict[str, dict[str, dict[str, Any]]] = {}
    for a in registry.attempts(pseudonym):
        if a.status == "complete" and a.result:
            perf.setdefault(a.scenario, {})[a.condition] = a.result
    return perf


# --------------------------------------------------------------------------------------------------
# storing


def store_questionnaire(
    data_dir: str | Path,
    pseudonym: str,
    study: Study,
    answers: QuestionnaireAnswers,
    *,
    source: str,
    simulated: bool = False,
    replace: bool = False,
) -> QuestionnaireRecord:
    """Validate and store answers (see :meth:`Registry.add_questionnaire` for ``replace``)."""
    reg = Registry(data_dir)
    p = reg.get(pseudonym)
    if p.withdrawn:
        raise ParticipantsError(f"{pseudonym} withdrew on {p.withdrawn_at}; no questionnaire is recorded")
    reg.check_study(study)
    validate_answers(study, answers, pseudonym)
    return reg.add_questionnaire(pseudonym, answers, source=source, simulated=simulated, replace=replace)


def simulate_questionnaire(
    data_dir: str | Path,
    pseudonym: str,
    study: Study,
    rng: np.random.Generator | int,
    performance: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    *,
    model: RatingModel = RatingModel(),
    replace: bool = False,
) -> QuestionnaireRecord:
    """Answer for a simulated participant (from the stored trial results unless ``performance`` is given)
    and store it with ``simulated = 1``."""
    if performance is None:
        performance = performance_from_registry(Registry(data_dir), pseudonym)
    q = study.questionnaire
    answers = simulated_ratings(performance, rng, model=model, scale=(q.scale_min, q.scale_max))
    return store_questionnaire(data_dir, pseudonym, study, answers, source="simulated", simulated=True, replace=replace)
