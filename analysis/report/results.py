"""The numbers of the study report: the data folder read once (:func:`read_study`), every test of every
scenario × metric (:func:`analyse_study`), and the ``results.json`` document that holds them."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from analysis.errors import AnalysisError
from analysis.report.measures import ALPHA, SUBJECT, WITHIN, MetricSpec, metric_specs
from analysis.report.questionnaires import Questionnaires, read_questionnaires
from analysis.report.trial_table import TrialTable, condition_order, read_trials, scenario_order
from analysis.stats.summary import report_dict


@dataclass
class Study:
    """A data folder as the report sees it: the trials table, the questionnaires and who is simulated."""

    data_dir: Path
    table: TrialTable
    questionnaires: Questionnaires
    simulated_people: list[str]
    scenarios: list[str]
    conditions: list[str]
    preferences: dict[str, dict[str, int]]  # {scenario: {condition: count}}, scenarios in report order

    @property
    def trials(self) -> pd.DataFrame:
        return self.table.trials

    @property
    def simulated(self) -> bool:
        return bool(self.simulated_people)


def read_study(data_dir: str | Path) -> Study:
    """Read the trials and the questionnaires of a data folder (:class:`AnalysisError` if it is none)."""
    data_dir = Path(data_dir)
    table = read_trials(data_dir)
    q = read_questionnaires(data_dir)
    trials = table.trials
    simulated = set(trials.loc[trials["simulated"].astype(bool), SUBJECT]) | set(q.simulated_participants)
    if table.registry is not None:
        simulated |= {p for p, s in table.registry.simulated.items() if s}
    conditions = condition_order(set(trials[WITHIN]) | set(q.ratings[WITHIN]))
    prefs = q.preference_counts(conditions) if len(q.preferred) else {}
    return Study(
        data_dir=data_dir,
        table=table,
        questionnaires=q,
        simulated_people=sorted(simulated),
        scenarios=scenario_order(set(trials["scenario"]) | set(q.ratings["scenario"])),
        conditions=conditions,
        preferences={s: prefs[s] for s in scenario_order(prefs)},
    )


@dataclass
class Headline:
    scenario: str
    metric: str
    line: str
    ok: bool

    def text(self) -> str:
        return f"{self.scenario} / {self.metric}: {self.line}"


@dataclass(frozen=True)
class MetricResult:
    """One tested metric of one scenario: the tidy data it was tested on and :func:`analyse_metric`."""

    scenario: str
    spec: MetricSpec
    data: pd.DataFrame
    rep: dict

    @property
    def ok(self) -> bool:
        return "error" not in self.rep


@dataclass
class StudyResults:
    """``document``: the content of results.json; ``metrics``: scenario → its tested metrics, in order."""

    document: dict
    metrics: dict[str, list[MetricResult]] = field(default_factory=dict)

    @property
    def headlines(self) -> list[Headline]:
        return [headline_of(m.scenario, m.spec.name, m.rep) for per in self.metrics.values() for m in per]


def metric_data(spec: MetricSpec, scenario: str, trials: pd.DataFrame, q: Questionnaires) -> pd.DataFrame:
    """Tidy participant, condition, <metric> rows of one scenario."""
    if spec.source == "questionnaire":
        sub = q.ratings[q.ratings["scenario"] == scenario]
        data = sub[[SUBJECT, WITHIN, "rating"]].rename(columns={"rating": spec.name})
    else:
        data = trials.loc[trials["scenario"] == scenario, [SUBJECT, WITHIN, spec.name]]
    data = data.reset_index(drop=True)
    data[spec.name] = data[spec.name].astype(float)
    return data


def analyse_metric(spec: MetricSpec, data: pd.DataFrame) -> dict:
    """:func:`report_dict` of one metric, or ``{"dv", "transform", "error", "n_rows"}`` when the tests
    cannot be computed (no data, too few complete participants, zero variance, …)."""
    if data.empty:
        what = "questionnaire ratings" if spec.source == "questionnaire" else "trials"
        return {"dv": spec.name, "transform": spec.transform, "error": f"no {what} for this scenario", "n_rows": 0}
    levels = condition_order(data[WITHIN])
    try:
        return report_dict(
            data,
            dv=spec.name,
            within=WITHIN,
            subject=SUBJECT,
            transform=spec.transform,
            correction="auto",
            levels=levels,
            alpha=ALPHA,
        )
    except AnalysisError as exc:
        return {"dv": spec.name, "transform": spec.transform, "error": str(exc), "n_rows": int(len(data))}


def headline_of(scenario: str, metric: str, rep: dict) -> Headline:
    if "error" in rep:
        return Headline(scenario, metric, f"not computed: {rep['error']}", False)
    how = "" if rep["transform"] == "none" else f", {rep['transform']}"
    return Headline(scenario, metric, f"{rep['apa']} (n = {rep['n_subjects']}{how})", True)


def analyse_study(study: Study) -> StudyResults:
    """Every test of every scenario × metric, and the results.json document (module docstring of
    :mod:`analysis.report.build`)."""
    metrics = {s: _tested(study, s) for s in study.scenarios}
    return StudyResults(_document(study, metrics), metrics)


def _tested(study: Study, scenario: str) -> list[MetricResult]:
    out = []
    for spec in metric_specs(scenario, study.trials):
        data = metric_data(spec, scenario, study.trials, study.questionnaires)
        out.append(MetricResult(scenario, spec, data, analyse_metric(spec, data)))
    return out


def _document(study: Study, metrics: dict[str, list[MetricResult]]) -> dict:
    trials, table = study.trials, study.table
    return {
        "simulated": study.simulated,
        "scenarios": {s: {m.spec.name: m.rep for m in per} for s, per in metrics.items()},
        "preferences": study.preferences,
        "data_dir": str(study.data_dir),
        "generated": datetime.now(UTC).isoformat(timespec="seconds"),
        "n_trials": int(len(trials)),
        "participants": sorted(set(trials[SUBJECT])),
        "simulated_participants": study.simulated_people,
        "not_analysed": [{"file": p.file, "kind": p.kind, "message": p.message} for p in table.excluded],
        "read_seconds": round(table.seconds, 3),
    }
