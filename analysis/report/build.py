"""The study report of a data folder: ``navstudy report DATA [--out DIR]`` and :func:`build_report`.

From the trial logs (:mod:`analysis.report.trial_table`) and the questionnaires in the registry
(:mod:`analysis.report.questionnaires`), per scenario, the measures of the paper's Section V, each with every
test of :func:`analysis.stats.summary.report_dict` (condition = within factor, participant = subject):

=============================  ==========  ==========================================================
metric                         transform   what
=============================  ==========  ==========================================================
completion_time_normalized     arcsine     completion time ÷ time limit (Figs. 6a; #2 text)
lambda_min_info_mean           none        mean λ_min(P⁻¹) over the trial (Figs. 6b, 8a)
tile_difference (#2 only)      none        tiles visited by the estimated − by the real robot (Fig. 8b)
perceived_effectiveness        sqrt        the 0–10 rating of each condition (Fig. 6c)
=============================  ==========  ==========================================================

plus the preferred condition per scenario (counts), λ_min(P⁻¹) over time of a representative
participant (Fig. 7), the tiles of one participant in #2 (Fig. 5), and descriptive tables of the
secondary measures (completion time in s, estimation error, path length, operator effort).

Written into the output folder (default ``DATA/report``, files replaced on every run):

``report.html``       self-contained (figures embedded as base64 PNG; no external file, font or script);
                      its first line — and the first thing on the page — is :data:`SIMULATED_NOTICE`
                      when any participant is simulated
``results.json``      ``{"simulated", "scenarios": {scenario: {metric: report_dict | {"error": …}}},
                      "preferences": {scenario: {condition: count}}, …}``
``trials.csv``        the trials table (one row per analysed trial)
``questionnaire.csv`` participant, scenario, condition, rating, simulated
``problems.csv``      the files not analysed (or analysed with a caveat) and why
``results.tex``       every test as LaTeX/APA text
``fig_*.png|svg``     every figure
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from analysis.errors import AnalysisError
from analysis.report import figures
from analysis.report.questionnaires import Questionnaires, read_questionnaires
from analysis.report.trial_table import (
    TrialTable,
    condition_order,
    read_trials,
    representative,
    scenario_order,
    trial_series,
)
from analysis.stats import apa
from analysis.stats.render import num, pval
from analysis.stats.rm_anova import CORRECTION_NAMES
from analysis.stats.summary import report_dict
from experiment.log.metrics import scenario_kind

SIMULATED_NOTICE = "SIMULATED PARTICIPANTS — pilot data, not a study result"
WITHIN, SUBJECT = "condition", "participant"
ALPHA = 0.05

SCENARIO_TITLES = {
    "power_grid": "Scenario #1 — power grid activation",
    "infrastructure_monitoring": "Scenario #2 — infrastructure monitoring",
    "monitoring": "Scenario #2 — infrastructure monitoring",
}


@dataclass(frozen=True)
class MetricSpec:
    name: str
    transform: str
    title: str
    ylabel: str
    source: str = "trials"  # or "questionnaire"
    fig_title: str = ""  # matplotlib text (mathtext) when it differs from the title
    only: str | None = None  # scenario kind it applies to


METRIC_SPECS: tuple[MetricSpec, ...] = (
    MetricSpec("completion_time_normalized", "arcsine", "Normalised completion time", "completion time ÷ time limit"),
    MetricSpec(
        "lambda_min_info_mean",
        "none",
        "Mean λ_min(P⁻¹)",
        r"mean $\lambda_{\min}(\mathbf{P}^{-1})$",
        fig_title=r"Mean $\lambda_{\min}(\mathbf{P}^{-1})$",
    ),
    MetricSpec("tile_difference", "none", "Tile difference", "tiles: estimated − real", only="monitoring"),
    MetricSpec("perceived_effectiveness", "sqrt", "Perceived effectiveness", "rating (0–10)", source="questionnaire"),
)
SECONDARY = (
    ("completion_time_s", "completion time (s)"),
    ("estimation_error_mean_m", "mean estimation error (m)"),
    ("path_length_m", "path length (m)"),
    ("operator_effort", "operator effort ∫‖u_h‖dt (m)"),
    ("switches_activated", "switches activated"),
    ("tiles_real", "tiles visited, real robot"),
    ("tiles_estimated", "tiles visited, estimated robot"),
)


def scenario_title(s: str) -> str:
    return SCENARIO_TITLES.get(s, f"Scenario {s}")


def metric_specs(scenario: str, trials: pd.DataFrame) -> list[MetricSpec]:
    """The metrics reported for a scenario: tile difference for #2 only (or for an unknown scenario
    that has tile counts)."""
    kind = scenario_kind(scenario)
    out = []
    for spec in METRIC_SPECS:
        if spec.only == "monitoring" and kind != "monitoring":
            sub = trials[trials["scenario"] == scenario]
            if kind == "power_grid" or sub[spec.name].isna().all():
                continue
        out.append(spec)
    return out


@dataclass
class Headline:
    scenario: str
    metric: str
    line: str
    ok: bool

    def text(self) -> str:
        return f"{self.scenario} / {self.metric}: {self.line}"


@dataclass
class ReportResult:
    """Where the report went and its headline numbers."""

    out_dir: Path
    html: Path
    results_json: Path
    trials_csv: Path
    questionnaire_csv: Path
    problems_csv: Path
    tex: Path
    figures: list[Path]
    simulated: bool
    n_participants: int
    n_trials: int
    files_read: int
    read_seconds: float
    seconds: float
    excluded: list[str]
    headlines: list[Headline]
    preferences: dict[str, dict[str, int]]
    results: dict = field(repr=False, default_factory=dict)

    def summary_lines(self) -> list[str]:
        lines = []
        if self.simulated:
            lines.append(SIMULATED_NOTICE)
        lines.append(
            f"{self.n_trials} trials of {self.n_participants} participants analysed "
            f"({self.files_read} trial files read in {self.read_seconds:.1f} s; {len(self.excluded)} not analysed)"
        )
        lines += [h.text() for h in self.headlines]
        return lines


# --------------------------------------------------------------------------------------------------
# statistics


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


# --------------------------------------------------------------------------------------------------
# the report


def build_report(data_dir: str | Path, out_dir: str | Path | None = None, *, draw: bool = True) -> ReportResult:
    """Read the data folder, run every test, draw every figure and write the report files.

    ``draw=False`` leaves out the figures (statistics, tables and text only; a few seconds faster).

    Raises :class:`AnalysisError` for a folder that is not a data folder or has no trial to analyse.
    """
    t0 = time.perf_counter()
    data_dir = Path(data_dir)
    table = read_trials(data_dir)
    q = read_questionnaires(data_dir)
    out = Path(out_dir) if out_dir is not None else data_dir / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"cannot create the report folder {out}: {exc.strerror or exc}") from exc
    trials = table.trials
    simulated_people = sorted(
        set(trials.loc[trials["simulated"].astype(bool), SUBJECT]) | set(q.simulated_participants)
    )
    if table.registry is not None:
        simulated_people = sorted(set(simulated_people) | {p for p, s in table.registry.simulated.items() if s})
    simulated = bool(simulated_people)
    scenarios = scenario_order(set(trials["scenario"]) | set(q.ratings["scenario"]))
    conditions = condition_order(set(trials[WITHIN]) | set(q.ratings[WITHIN]))

    results: dict = {
        "simulated": simulated,
        "scenarios": {},
        "preferences": {},
        "data_dir": str(data_dir),
        "generated": datetime.now(UTC).isoformat(timespec="seconds"),
        "n_trials": int(len(trials)),
        "participants": sorted(set(trials[SUBJECT])),
        "simulated_participants": simulated_people,
        "not_analysed": [{"file": p.file, "kind": p.kind, "message": p.message} for p in table.excluded],
    }
    headlines: list[Headline] = []
    figs: list[Path] = []
    sections: list[str] = []
    tex: list[str] = []
    prefs = q.preference_counts(conditions) if len(q.preferred) else {}
    results["preferences"] = {s: prefs[s] for s in scenario_order(prefs)}

    for s in scenarios:
        results["scenarios"][s] = {}
        parts: list[str] = [f'<section id="{_id(s)}"><h2>{_e(scenario_title(s))}</h2>']
        tex.append(f"\\subsection*{{{_tex(scenario_title(s))}}}")
        sub = trials[trials["scenario"] == s]
        parts.append(
            f"<p>{sub[SUBJECT].nunique()} participants, {len(sub)} trials; conditions in order "
            f"{', '.join(condition_order(sub[WITHIN]) or conditions)}.</p>"
        )
        for k, spec in enumerate(metric_specs(s, trials)):
            data = metric_data(spec, s, trials, q)
            rep = analyse_metric(spec, data)
            results["scenarios"][s][spec.name] = rep
            headlines.append(headline_of(s, spec.name, rep))
            letter = "abcdefgh"[k]
            img = ""
            if draw and data[spec.name].notna().any():
                fig = figures.metric_figure(
                    data.dropna(),
                    dv=spec.name,
                    title=f"({letter}) {spec.fig_title or spec.title}",
                    ylabel=spec.ylabel,
                    report=None if "error" in rep else rep,
                    alpha=ALPHA,
                )
                img = _img(
                    _save(fig, out, f"fig_{s}_{spec.name}", figs),
                    f"{spec.title}, {scenario_title(s)}: mean and 95% CI per condition",
                )
            parts.append(_metric_html(s, spec, rep, img))
            tex.append(_metric_tex(spec, rep))
        if draw:
            parts.append(_lambda_section(table, s, conditions, out, figs))
        if draw and scenario_kind(s) == "monitoring":
            parts.append(_tiles_section(table, s, conditions, out, figs))
        parts.append(_secondary_html(sub))
        if s in prefs:
            parts.append(_preferences_html(s, prefs[s]))
            tex.append(_preferences_tex(prefs[s]))
        parts.append("</section>")
        sections.append("\n".join(parts))

    if draw and prefs:
        fig = figures.preferences_figure(results["preferences"], {s: scenario_title(s) for s in prefs})
        saved = _save(fig, out, "fig_preferences", figs)
        sections.append(
            '<section id="preferences"><h2>Preferred condition</h2>'
            + _img(saved, "number of participants who preferred each condition, per scenario")
            + "</section>"
        )

    paths = {
        "html": out / "report.html",
        "json": out / "results.json",
        "trials": out / "trials.csv",
        "questionnaire": out / "questionnaire.csv",
        "problems": out / "problems.csv",
        "tex": out / "results.tex",
    }
    trials.to_csv(paths["trials"], index=False)
    qcsv = q.ratings.copy()
    qcsv["rating"] = qcsv["rating"].map(lambda v: int(v) if float(v).is_integer() else v)
    qcsv.to_csv(paths["questionnaire"], index=False)
    pd.DataFrame(
        [
            {
                "file": p.file,
                "kind": p.kind,
                "excluded": int(p.excluded),
                "participant": p.participant,
                "scenario": p.scenario,
                "condition": p.condition,
                "attempt": p.attempt,
                "message": p.message,
            }
            for p in table.problems
        ],
        columns=["file", "kind", "excluded", "participant", "scenario", "condition", "attempt", "message"],
    ).to_csv(paths["problems"], index=False)
    results["read_seconds"] = round(table.seconds, 3)
    _write(paths["json"], json.dumps(results, indent=2, ensure_ascii=False, allow_nan=False) + "\n")
    _write(paths["tex"], _tex_document(tex, simulated))
    seconds = time.perf_counter() - t0
    page = _page(
        data_dir=data_dir,
        table=table,
        q=q,
        simulated=simulated,
        simulated_people=simulated_people,
        headlines=headlines,
        sections=sections,
        results=results,
    )
    _write(paths["html"], page)
    return ReportResult(
        out_dir=out,
        html=paths["html"],
        results_json=paths["json"],
        trials_csv=paths["trials"],
        questionnaire_csv=paths["questionnaire"],
        problems_csv=paths["problems"],
        tex=paths["tex"],
        figures=figs,
        simulated=simulated,
        n_participants=int(trials[SUBJECT].nunique()),
        n_trials=int(len(trials)),
        files_read=table.files_read,
        read_seconds=table.seconds,
        seconds=seconds,
        excluded=[p.line() for p in table.excluded],
        headlines=headlines,
        preferences=results["preferences"],
        results=results,
    )


# --------------------------------------------------------------------------------------------------
# figures of time series


def _lambda_section(table: TrialTable, s: str, conditions: Sequence[str], out: Path, figs: list[Path]) -> str:
    trials = table.trials
    sub = trials[trials["scenario"] == s]
    conds = condition_order(sub[WITHIN])
    who = representative(trials, s, "lambda_min_info_mean", conds)
    head = "<h3>λ<sub>min</sub>(P<sup>−1</sup>) over time (representative participant)</h3>"
    if who is None:
        return head + "<p>No participant has a trial in every condition.</p>"
    rows = sub[sub[SUBJECT] == who]
    series = {r.condition: trial_series(table.data_dir, r.file) for r in rows.itertuples()}
    fig = figures.lambda_figure(series, title=rf"{scenario_title(s)}: $\lambda_{{\min}}(\mathbf{{P}}^{{-1}})$ of {who}")
    saved = _save(fig, out, f"fig_{s}_lambda_time", figs)
    return (
        head
        + _img(saved, f"lambda_min of the information matrix over time for {who}")
        + f"<p class=caption>{_e(who)} is the participant closest to the median of mean λ<sub>min</sub>"
        "(P<sup>−1</sup>) over the conditions (smallest Σ |value − median| / SD).</p>"
    )


def _tiles_section(table: TrialTable, s: str, conditions: Sequence[str], out: Path, figs: list[Path]) -> str:
    trials = table.trials
    sub = trials[trials["scenario"] == s]
    conds = condition_order(sub[WITHIN])
    head = "<h3>Tiles visited by the real and by the estimated robot (one participant)</h3>"
    who = representative(trials, s, "tile_difference", conds)
    if who is None:
        return head + "<p>No participant has a trial in every condition.</p>"
    rows = sub[sub[SUBJECT] == who]
    series = {r.condition: trial_series(table.data_dir, r.file) for r in rows.itertuples()}
    fig, source = figures.tiles_figure(series, title=f"{scenario_title(s)}: tiles of {who}")
    saved = _save(fig, out, f"fig_{s}_tiles", figs)
    where = {
        "protocol_toml": "from the protocol in the logs",
        "none": "unknown (neither in the protocol nor inferable): the visit positions are drawn",
    }.get(source, source)
    return (
        head
        + _img(saved, f"tiles visited by the real and the estimated robot, {who}")
        + f"<p class=caption>{_e(who)}: the participant closest to the median tile difference. Tile centres "
        f"{_e(where)}. Orange tiles were shown to the participant as visited but the real robot never "
        "passed over them.</p>"
    )


# --------------------------------------------------------------------------------------------------
# HTML


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _id(s: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in s)


def _img(saved: figures.Saved, alt: str) -> str:
    data = base64.b64encode(saved.png_data).decode("ascii")
    return f'<figure><img alt="{_e(alt)}" src="data:image/png;base64,{data}"></figure>'


def _save(fig, out: Path, stem: str, figs: list[Path]) -> figures.Saved:
    saved = figures.save(fig, out, stem)
    figs += [saved.png, saved.svg]
    return saved


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise AnalysisError(f"cannot write {path}: {exc.strerror or exc}") from exc


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], *, bold: Sequence[bool] = ()) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = []
    for i, r in enumerate(rows):
        cls = ' class="sig"' if i < len(bold) and bold[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _metric_html(scenario: str, spec: MetricSpec, rep: dict, img: str) -> str:
    anchor = f"{_id(scenario)}-{_id(spec.name)}"
    out = [f'<div class="metric" id="{anchor}"><h3>{_e(spec.title)} <code>{_e(spec.name)}</code></h3>']
    out.append(img)
    if "error" in rep:
        out.append(f'<p class="error">Not computed: {_e(rep["error"])}</p></div>')
        return "\n".join(out)
    transform = {"none": "none", "arcsine": "arcsine (arcsin √x)", "sqrt": "square root"}[rep["transform"]]
    out.append(f'<p class="apa">{_e(rep["apa"])}</p>')
    out.append(
        f"<p>{rep['n_subjects']} complete participants; transform: {_e(transform)}; descriptives of the "
        f"untransformed data, all tests on the {_e(rep['analysed'])}.</p>"
    )
    out.append("<h4>Descriptives</h4>")
    out.append(
        _table(
            ["condition", "n", "mean", "SD", "95% CI"],
            [
                [d["level"], str(d["n"]), num(d["mean"]), num(d["sd"]), f"[{num(d['ci95'][0])}, {num(d['ci95'][1])}]"]
                for d in rep["descriptives"]
            ],
        )
    )
    out.append("<h4>Shapiro–Wilk</h4>")
    out.append(
        _table(
            ["condition", "n", "W", "p"],
            [[d["level"], str(d["n"]), num(d["W"]), pval(d["p"])] for d in rep["normality"]],
        )
    )
    sph = rep["sphericity"]
    out.append(
        f"<h4>Sphericity</h4><p>{_e(sph['apa'] or 'Mauchly’s test undefined (fewer participants than conditions)')}</p>"
    )
    a = rep["anova"]
    rows, marks = [], []
    for name in ("none", "gg", "hf"):
        c = {"eps": 1.0, "df1": a["df1"], "df2": a["df2"], "p": a["p"]} if name == "none" else a[name]
        eps, df1, df2, p = c["eps"], c["df1"], c["df2"], c["p"]
        corrected = name != "none"
        rows.append(
            [
                {"none": "sphericity assumed", "gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}[name],
                num(eps),
                num(df1, 2) if corrected else f"{df1:.0f}",
                num(df2, 2) if corrected else f"{df2:.0f}",
                num(a["F"]),
                pval(p),
                "reported" if a["chosen"] == name else "",
            ]
        )
        marks.append(a["chosen"] == name)
    out.append("<h4>Repeated-measures ANOVA</h4>")
    out.append(_table(["", "ε", "df1", "df2", "F", "p", ""], rows, bold=marks))
    reported = "uncorrected" if a["chosen"] == "none" else CORRECTION_NAMES[a["chosen"]]
    out.append(
        f"<p>Reported: {_e(reported)} ({_e(a['reason'])}); partial η² = {num(a['np2'])}, "
        f"generalised η² = {num(a['ng2'])}.</p>"
    )
    out.append("<h4>Post hoc: paired t-tests, Bonferroni</h4>")
    post = rep["posthoc"]
    out.append(
        _table(
            ["a", "b", "mean diff (a − b)", "t", "df", "p", "p (Bonferroni)", "d_z"],
            [
                [
                    r["a"],
                    r["b"],
                    num(r["mean_diff"]),
                    num(r["t"]),
                    str(r["df"]),
                    pval(r["p_unc"]),
                    pval(r["p_bonf"]),
                    num(r["effect_size"]),
                ]
                for r in post
            ],
            bold=[r["p_bonf"] is not None and r["p_bonf"] < ALPHA for r in post],
        )
    )
    fr = rep["friedman"]
    out.append(f"<h4>Friedman</h4><p>{_e(fr['apa'] or 'undefined (all values tied)')}</p>")
    out.append("<h4>Wilcoxon signed-rank pairs, Bonferroni</h4>")
    out.append(
        _table(
            ["a", "b", "n ≠ 0", "W", "p", "p (Bonferroni)"],
            [
                [
                    r["a"],
                    r["b"],
                    str(r["n_nonzero"]),
                    "—" if r["W"] is None else f"{r['W']:g}",
                    pval(r["p_unc"]),
                    pval(r["p_bonf"]),
                ]
                for r in rep["wilcoxon"]
            ],
            bold=[r["p_bonf"] is not None and r["p_bonf"] < ALPHA for r in rep["wilcoxon"]],
        )
    )
    if rep["notes"]:
        out.append("<h4>Notes</h4><ul>" + "".join(f"<li>{_e(n)}</li>" for n in rep["notes"]) + "</ul>")
    out.append("</div>")
    return "\n".join(out)


def _secondary_html(sub: pd.DataFrame) -> str:
    conds = condition_order(sub[WITHIN])
    rows = []
    for col, label in SECONDARY:
        if col not in sub or sub[col].isna().all():
            continue
        cells = [label]
        for c in conds:
            x = sub.loc[sub[WITHIN] == c, col].dropna().to_numpy(dtype=float)
            cells.append("—" if x.size == 0 else f"{x.mean():.3g} ± {x.std(ddof=1) if x.size > 1 else 0.0:.2g}")
        rows.append(cells)
    done = [
        f"{int(sub.loc[sub[WITHIN] == c, 'completed'].astype(bool).sum())}/{int((sub[WITHIN] == c).sum())}"
        for c in conds
    ]
    rows.append(["trials completed before the limit", *done])
    return "<h3>Secondary measures (descriptive only)</h3><p>Mean ± SD over the analysed trials.</p>" + _table(
        ["measure", *conds], rows
    )


def _preferences_html(s: str, counts: dict[str, int]) -> str:
    n = sum(counts.values())
    return f"<h3>Preferred condition</h3><p>{n} participants answered.</p>" + _table(
        ["condition", "participants"], [[c, str(v)] for c, v in counts.items()]
    )


def _problem_list(table: TrialTable, q: Questionnaires, results: dict) -> str:
    items = []
    excluded = table.excluded
    kinds: dict[str, int] = {}
    for p in excluded:
        kinds[p.kind] = kinds.get(p.kind, 0) + 1
    if excluded:
        summary = ", ".join(f"{v} {k}" for k, v in sorted(kinds.items()))
        items.append(f"<p>{len(excluded)} file(s) or attempt(s) not analysed ({_e(summary)}):</p>")
        items.append(_table(["file", "reason", "detail"], [[p.file, p.kind, p.message] for p in excluded]))
    else:
        items.append("<p>Every trial file found was analysed.</p>")
    caveats = [p for p in table.problems if not p.excluded]
    if caveats:
        items.append("<p>Read with a caveat:</p><ul>" + "".join(f"<li>{_e(p.line())}</li>" for p in caveats) + "</ul>")
    dropped = []
    for s, per in results["scenarios"].items():
        for m, rep in per.items():
            for subject in rep.get("dropped_subjects", []):
                dropped.append(f"{s} / {m}: {subject} (incomplete: not in every condition)")
    if dropped:
        items.append(
            "<p>Participants dropped from a test (listwise deletion):</p><ul>"
            + "".join(f"<li>{_e(d)}</li>" for d in dropped)
            + "</ul>"
        )
    noted = table.trials[table.trials["notes"].astype(str) != ""]
    if len(noted):
        items.append(
            "<p>Trials with notes (e.g. /trial/outcome disagreeing with the recomputed metrics; the recomputed "
            "values are used):</p>" + _table(["file", "notes"], [[r.file, r.notes] for r in noted.itertuples()])
        )
    for n in q.notes:
        items.append(f"<p>{_e(n)}</p>")
    return "\n".join(items)


_CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:62rem;margin:1.5rem auto;padding:0 1rem;
color:#222;line-height:1.4}
.banner{background:#b30000;color:#fff;font-weight:bold;padding:.6rem 1rem;font-size:1.15rem;margin:0 0 1rem 0}
h1{font-size:1.5rem}h2{border-bottom:2px solid #ccc;padding-bottom:.2rem;margin-top:2.2rem}h3{margin-top:1.6rem}
h4{margin:1rem 0 .3rem 0;font-size:.95rem}
table{border-collapse:collapse;font-size:.85rem;margin:.3rem 0}th,td{border:1px solid #ccc;padding:.15rem .5rem;
text-align:right}th:first-child,td:first-child{text-align:left}tr.sig td{font-weight:bold}
.apa{font-weight:bold;font-size:1.05rem}.error{color:#b30000;font-weight:bold}.caption{font-size:.85rem;color:#444}
figure{margin:.5rem 0}img{max-width:100%}code{font-size:.85em;color:#555}.metric{margin-bottom:1.5rem}
"""


def _page(
    *,
    data_dir: Path,
    table: TrialTable,
    q: Questionnaires,
    simulated: bool,
    simulated_people: list[str],
    headlines: list[Headline],
    sections: list[str],
    results: dict,
) -> str:
    title = f"navstudy report — {data_dir.name or data_dir}"
    first = f"<!-- {SIMULATED_NOTICE} -->\n" if simulated else ""
    banner = f'<p class="banner">{_e(SIMULATED_NOTICE)}</p>\n' if simulated else ""
    trials = table.trials
    intro = (
        f"<p>Data folder <code>{_e(data_dir)}</code>; generated {_e(results['generated'])}. "
        f"{trials[SUBJECT].nunique()} participants, {len(trials)} trials analysed "
        f"({table.files_read} trial files read in {table.seconds:.1f} s). One-way repeated-measures designs: "
        f"condition within participants, α = {ALPHA}; sphericity correction Greenhouse–Geisser when Mauchly’s "
        "p &lt; .05; post hoc paired t-tests with Bonferroni adjustment; Friedman and Wilcoxon tests as the "
        "non-parametric check.</p>"
    )
    if simulated:
        intro += (
            f"<p><b>{len(simulated_people)} simulated participant(s)</b> "
            f"({_e(', '.join(simulated_people))}): the numbers below describe the simulation, not people.</p>"
        )
    titles = {spec.name: spec.title for spec in METRIC_SPECS}
    heads = _table(
        ["scenario", "measure", "result"],
        [[scenario_title(h.scenario), f"{titles.get(h.metric, h.metric)} ({h.metric})", h.line] for h in headlines],
    )
    notes = _problem_list(table, q, results)
    defs = (
        "<h2>Definitions</h2><ul>"
        "<li>Completion time: #1, the time of the last switch's activation; #2, the time the operator "
        "ended the trial; otherwise the time limit. Normalised: ÷ the time limit.</li>"
        "<li>Mean λ<sub>min</sub>(P<sup>−1</sup>): the mean over the control steps of the smallest "
        "eigenvalue of the EKF's information matrix.</li>"
        "<li>Tile difference: tiles visited by the estimated robot (what the participant saw) − tiles "
        "visited by the real robot.</li>"
        "<li>Perceived effectiveness: the post-session 0–10 rating of each condition.</li>"
        "<li>All metrics are recomputed from the logged messages; /trial/outcome is only cross-checked. "
        "Only the latest complete attempt of each participant × scenario × condition is analysed.</li></ul>"
    )
    return (
        f'{first}<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e((SIMULATED_NOTICE + ' — ') if simulated else '')}{_e(title)}</title>"
        f"<style>{_CSS}</style></head>\n<body>\n{banner}<h1>{_e(title)}</h1>\n{intro}\n"
        f"<h2>Results at a glance</h2>{heads}\n"
        + "\n".join(sections)
        + f'\n<section id="data-notes"><h2>Data notes: excluded trials and participants</h2>{notes}</section>\n'
        + defs
        + "\n</body></html>\n"
    )


# --------------------------------------------------------------------------------------------------
# LaTeX


def _tex(text: str) -> str:
    rep = {
        "\\": r"\textbackslash{}",
        "&": r"\&",
        "%": r"\%",
        "$": r"\$",
        "#": r"\#",
        "_": r"\_",
        "{": r"\{",
        "}": r"\}",
        "~": r"\textasciitilde{}",
        "^": r"\^{}",
        "—": "---",
        "–": "--",
        "−": "--",
        "÷": "/",
    }
    return "".join(rep.get(c, c) for c in text)


def _stat(x: float | None) -> str:
    return apa.fmt_stat(math.nan if x is None else x)


def _p_tex(p: float | None) -> str:
    return f"${apa.fmt_p(math.nan if p is None else p)}$"


def _metric_tex(spec: MetricSpec, rep: dict) -> str:
    name = _tex(spec.title.replace("λ_min(P⁻¹)", "minimum eigenvalue of the information matrix"))
    if "error" in rep:
        return f"\\paragraph{{{name}.}} Not computed: {_tex(rep['error'])}\n"
    a = rep["anova"]
    corrected = a["chosen"] != "none"
    r = a["reported"]
    tr = {"none": "", "arcsine": " (arcsine-transformed)", "sqrt": " (square-root-transformed)"}[rep["transform"]]
    desc = "; ".join(
        f"{_tex(d['level'])}: $M = {num(d['mean'], 3)}$, $SD = {num(d['sd'], 3)}$" for d in rep["descriptives"]
    )
    lines = [f"\\paragraph{{{name}.}} {desc}."]
    sw = [
        f"{_tex(d['level'])}: $W = {apa.fmt_unit(math.nan if d['W'] is None else d['W'])}$, {_p_tex(d['p'])}"
        for d in rep["normality"]
    ]
    lines.append(f"Shapiro--Wilk tests{_tex(tr)}: " + "; ".join(sw) + ".")
    sph = rep["sphericity"]
    if sph["W"] is not None:
        lines.append(
            f"Mauchly's test: $W = {apa.fmt_unit(sph['W'])}$, $\\chi^2({sph['dof']}) = {apa.fmt_stat(sph['chi2'])}$, "
            f"{_p_tex(sph['p'])}."
        )
    corr = ""
    if corrected:
        corr = f", {_tex(CORRECTION_NAMES[a['chosen']])}-corrected ($\\varepsilon = {apa.fmt_unit(r['eps'])}$)"
    lines.append(
        f"A one-way repeated-measures ANOVA{tr}{corr} gave "
        f"$F({apa.fmt_df(r['df1'], corrected)}, {apa.fmt_df(r['df2'], corrected)}) = {apa.fmt_stat(a['F'])}$, "
        f"{_p_tex(r['p'])}, $\\eta_p^2 = {apa.fmt_unit(a['np2'])}$."
    )
    post = [
        f"{_tex(x['a'])} vs.\\ {_tex(x['b'])}: $t({x['df']}) = {_stat(x['t'])}$, "
        f"{_p_tex(x['p_bonf'])}, $d_z = {_stat(x['effect_size'])}$"
        for x in rep["posthoc"]
    ]
    lines.append("Bonferroni-adjusted paired $t$-tests: " + "; ".join(post) + ".")
    fr = rep["friedman"]
    if fr["Q"] is not None:
        lines.append(
            f"Friedman test: $\\chi^2({fr['df']}) = {apa.fmt_stat(fr['Q'])}$, {_p_tex(fr['p'])}, "
            f"Kendall's $W = {apa.fmt_unit(math.nan if fr['kendall_w'] is None else fr['kendall_w'])}$."
        )
    wil = [f"{_tex(x['a'])} vs.\\ {_tex(x['b'])}: $W = {_g(x['W'])}$, {_p_tex(x['p_bonf'])}" for x in rep["wilcoxon"]]
    lines.append("Bonferroni-adjusted Wilcoxon signed-rank tests: " + "; ".join(wil) + ".")
    return "\n".join(lines) + "\n"


def _preferences_tex(counts: dict[str, int]) -> str:
    n = sum(counts.values())
    parts = ", ".join(f"{_tex(c)} {v}" for c, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    return f"\\paragraph{{Preferred condition.}} Of {n} participants: {parts}.\n"


def _tex_document(blocks: list[str], simulated: bool) -> str:
    head = "% navstudy report: every test as APA text (paste into a LaTeX document; no packages needed)\n"
    if simulated:
        head += f"% {SIMULATED_NOTICE}\n\\noindent\\textbf{{{_tex(SIMULATED_NOTICE)}}}\n\n"
    return head + "\n".join(blocks) + "\n"


def _g(x: float | None) -> str:
    return apa.MISSING if x is None else f"{x:g}"
