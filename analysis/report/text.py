"""The words and table cells of the HTML report, as plain strings (escaping is the template's job):
:func:`page_text` turns a study, its results and its figures into a :class:`PageText` that
``templates/report.html.j2`` lays out."""

from __future__ import annotations

import base64
from dataclasses import dataclass, field

import pandas as pd

from analysis.report import figures
from analysis.report.measures import ALPHA, SECONDARY, SIMULATED_NOTICE, SUBJECT, WITHIN, metric_title, scenario_title
from analysis.report.paper import Comparison, compare
from analysis.report.power_results import need_text, observed_text, summary_entries, summary_sizes
from analysis.report.results import Headline, MetricResult, Study, StudyResults
from analysis.report.study_figures import RepresentativeFigure, StudyFigures
from analysis.report.trial_table import condition_order
from analysis.stats.render import num, pval
from analysis.stats.rm_anova import CORRECTION_NAMES

TRANSFORM_LABELS = {"none": "none", "arcsine": "arcsine (arcsin √x)", "sqrt": "square root"}
ANOVA_LABELS = {"none": "sphericity assumed", "gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}
TILE_SOURCES = {
    "protocol_toml": "from the protocol in the logs",
    "none": "unknown (not in the protocol of the logs): the visit positions are drawn",
}


@dataclass(frozen=True)
class Row:
    cells: list[str]
    bold: bool = False  # a significant result


@dataclass(frozen=True)
class Table:
    headers: list[str]
    rows: list[Row]


def table(headers: list[str], rows: list[list[str]], bold: list[bool] | None = None) -> Table:
    bold = bold or [False] * len(rows)
    return Table(headers, [Row(r, b) for r, b in zip(rows, bold, strict=True)])


@dataclass(frozen=True)
class Image:
    """A PNG embedded in the page (``src="data:image/png;base64,…"``)."""

    alt: str
    png_base64: str


def image(saved: figures.Saved, alt: str) -> Image:
    return Image(alt, base64.b64encode(saved.png_data).decode("ascii"))


@dataclass(frozen=True)
class MetricText:
    """One tested metric; when ``error`` is set (the tests could not be computed) only the head is shown."""

    anchor: str
    title: str
    name: str
    figure: Image | None
    error: str | None = None
    apa: str = ""
    n_subjects: int = 0
    transform: str = ""
    analysed: str = ""
    sphericity: str = ""
    reported: str = ""
    reason: str = ""
    np2: str = ""
    ng2: str = ""
    friedman: str = ""
    tables: dict[str, Table] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    caveat: str = ""


@dataclass(frozen=True)
class RepresentativeText:
    """λ_min(P⁻¹) over time or the tiles of one participant (``who`` None: nobody has every condition)."""

    who: str | None
    figure: Image | None = None
    tile_source: str = ""


@dataclass(frozen=True)
class ScenarioText:
    id: str
    title: str
    n_participants: int
    n_trials: int
    conditions: str
    metrics: list[MetricText]
    lambda_time: RepresentativeText | None  # None: figures not drawn
    tiles: RepresentativeText | None
    secondary: Table
    preferences: Table | None
    n_preferences: int = 0


@dataclass(frozen=True)
class NotesText:
    """The data notes: what was not analysed and why."""

    n_excluded: int
    excluded_kinds: str
    excluded: Table
    caveats: list[str]
    dropped: list[str]
    noted: Table | None
    questionnaire_notes: list[str]


@dataclass(frozen=True)
class PowerScenario:
    title: str
    table: Table


@dataclass(frozen=True)
class PowerText:
    """The power section: where the power document came from and how it was computed (``how``), one table
    per scenario (effect, power at each N, N for the target, observed effect), the power-curve figure and
    the assumptions; ``stale``: a sentence when the document counts other participants than this report."""

    file: str
    generated: str
    how: str
    target: str
    alpha: str
    scenarios: list[PowerScenario]
    figure: Image | None
    assumptions: list[str]
    stale: str = ""


@dataclass(frozen=True)
class PageText:
    title: str
    notice: str | None  # SIMULATED_NOTICE when any participant is simulated
    simulated_people: str
    n_simulated: int
    data_dir: str
    generated: str
    n_participants: int
    n_trials: int
    files_read: int
    read_seconds: str
    alpha: float
    headlines: Table
    against: Table  # the paper's seven tests beside this study's
    scenarios: list[ScenarioText]
    preferences: Image | None
    notes: NotesText
    power: PowerText | None = None  # the data folder's power results (power/power.json), if any


def anchor(text: str) -> str:
    """An HTML id made of ``text``: every character that is not a letter or digit becomes ``-``."""
    return "".join(c if c.isalnum() else "-" for c in text)


def page_text(study: Study, results: StudyResults, figs: StudyFigures | None, power: PowerText | None = None
              ) -> PageText:
    """Everything the page says (``figs`` None: drawn without figures; ``power``: :func:`power_text`)."""
    trials, table_ = study.trials, study.table
    prefs = None if figs is None else figs.preferences
    prefs_alt = "number of participants who preferred each condition, per scenario"
    return PageText(
        title=f"navstudy report — {study.data_dir.name or study.data_dir}",
        notice=SIMULATED_NOTICE if study.simulated else None,
        simulated_people=", ".join(study.simulated_people),
        n_simulated=len(study.simulated_people),
        data_dir=str(study.data_dir),
        generated=results.document["generated"],
        n_participants=int(trials[SUBJECT].nunique()),
        n_trials=len(trials),
        files_read=table_.files_read,
        read_seconds=f"{table_.seconds:.1f}",
        alpha=ALPHA,
        headlines=headlines_table(results.headlines),
        against=against_table(compare(results.document["scenarios"])),
        scenarios=[scenario_text(study, s, results.metrics[s], figs) for s in study.scenarios],
        preferences=None if prefs is None else image(prefs, prefs_alt),
        notes=notes_text(study, results),
        power=power,
    )


def headlines_table(headlines: list[Headline]) -> Table:
    return table(
        ["scenario", "measure", "result"],
        [[scenario_title(h.scenario), f"{metric_title(h.metric)} ({h.metric})", h.line] for h in headlines],
    )


def against_table(comparisons: list[Comparison]) -> Table:
    """"Against the paper": each of the paper's tests, its published result and this study's."""
    return table(
        ["test", "paper (Sec. V)", "this study", "differences the paper states (✓ same sign here)", "verdict"],
        [
            [
                f"{scenario_title(c.test.scenario)}: {metric_title(c.test.metric)}",
                c.test.text(),
                c.study_text(),
                c.direction_text() if c.test.direction else f"none (n.s.); here {c.direction_text()}",
                c.verdict,
            ]
            for c in comparisons
        ],
    )


def scenario_text(study: Study, s: str, metrics: list[MetricResult], figs: StudyFigures | None) -> ScenarioText:
    sub = study.trials[study.trials["scenario"] == s]
    counts = study.preferences.get(s)
    return ScenarioText(
        id=anchor(s),
        title=scenario_title(s),
        n_participants=sub[SUBJECT].nunique(),
        n_trials=len(sub),
        conditions=", ".join(condition_order(sub[WITHIN]) or study.conditions),
        metrics=[metric_text(m, None if figs is None else figs.metrics.get((s, m.spec.name))) for m in metrics],
        lambda_time=None if figs is None else _lambda_text(figs.lambda_time[s]),
        tiles=_tiles_text(figs.tiles[s]) if figs is not None and s in figs.tiles else None,
        secondary=secondary_table(sub),
        preferences=None if counts is None else preferences_table(counts),
        n_preferences=sum(counts.values()) if counts else 0,
    )


def _lambda_text(fig: RepresentativeFigure) -> RepresentativeText:
    if fig.who is None:
        return RepresentativeText(None)
    alt = f"lambda_min of the information matrix over time for {fig.who}"
    return RepresentativeText(fig.who, image(fig.saved, alt))


def _tiles_text(fig: RepresentativeFigure) -> RepresentativeText:
    if fig.who is None:
        return RepresentativeText(None)
    alt = f"tiles visited by the real and the estimated robot, {fig.who}"
    return RepresentativeText(fig.who, image(fig.saved, alt), TILE_SOURCES.get(fig.source, fig.source))


def metric_text(m: MetricResult, saved: figures.Saved | None) -> MetricText:
    spec, rep = m.spec, m.rep
    alt = f"{spec.title}, {scenario_title(m.scenario)}: mean and 95% CI per condition"
    head = {
        "anchor": f"{anchor(m.scenario)}-{anchor(spec.name)}",
        "title": spec.title,
        "name": spec.name,
        "figure": None if saved is None else image(saved, alt),
        "caveat": spec.caveat,
    }
    if "error" in rep:
        return MetricText(**head, error=rep["error"])
    a = rep["anova"]
    return MetricText(
        **head,
        apa=rep["apa"],
        n_subjects=rep["n_subjects"],
        transform=TRANSFORM_LABELS[rep["transform"]],
        analysed=rep["analysed"],
        sphericity=rep["sphericity"]["apa"] or "Mauchly’s test undefined (fewer participants than conditions)",
        reported="uncorrected" if a["chosen"] == "none" else CORRECTION_NAMES[a["chosen"]],
        reason=a["reason"],
        np2=num(a["np2"]),
        ng2=num(a["ng2"]),
        friedman=rep["friedman"]["apa"] or "undefined (all values tied)",
        tables={
            "descriptives": descriptives_table(rep),
            "normality": normality_table(rep),
            "anova": anova_table(rep),
            "posthoc": posthoc_table(rep),
            "wilcoxon": wilcoxon_table(rep),
        },
        notes=list(rep["notes"]),
    )


def descriptives_table(rep: dict) -> Table:
    return table(
        ["condition", "n", "mean", "SD", "95% CI"],
        [
            [d["level"], str(d["n"]), num(d["mean"]), num(d["sd"]), f"[{num(d['ci95'][0])}, {num(d['ci95'][1])}]"]
            for d in rep["descriptives"]
        ],
    )


def normality_table(rep: dict) -> Table:
    return table(
        ["condition", "n", "W", "p"],
        [[d["level"], str(d["n"]), num(d["W"]), pval(d["p"])] for d in rep["normality"]],
    )


def anova_table(rep: dict) -> Table:
    """Uncorrected, Greenhouse–Geisser and Huynh–Feldt; the reported one in bold."""
    a = rep["anova"]
    rows = []
    for name in ("none", "gg", "hf"):
        c = {"eps": 1.0, "df1": a["df1"], "df2": a["df2"], "p": a["p"]} if name == "none" else a[name]
        corrected = name != "none"
        rows.append(
            [
                ANOVA_LABELS[name],
                num(c["eps"]),
                num(c["df1"], 2) if corrected else f"{c['df1']:.0f}",
                num(c["df2"], 2) if corrected else f"{c['df2']:.0f}",
                num(a["F"]),
                pval(c["p"]),
                "reported" if a["chosen"] == name else "",
            ]
        )
    return table(["", "ε", "df1", "df2", "F", "p", ""], rows, [a["chosen"] == name for name in ("none", "gg", "hf")])


def _significant(rows: list[dict]) -> list[bool]:
    return [r["p_bonf"] is not None and r["p_bonf"] < ALPHA for r in rows]


def posthoc_table(rep: dict) -> Table:
    post = rep["posthoc"]
    return table(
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
        _significant(post),
    )


def wilcoxon_table(rep: dict) -> Table:
    wil = rep["wilcoxon"]
    return table(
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
            for r in wil
        ],
        _significant(wil),
    )


def secondary_table(sub: pd.DataFrame) -> Table:
    """Mean ± SD per condition of the secondary measures, and the trials completed before the limit."""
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
    return table(["measure", *conds], rows)


def preferences_table(counts: dict[str, int]) -> Table:
    return table(["condition", "participants"], [[c, str(v)] for c, v in counts.items()])


def notes_text(study: Study, results: StudyResults) -> NotesText:
    excluded = study.table.excluded
    kinds: dict[str, int] = {}
    for p in excluded:
        kinds[p.kind] = kinds.get(p.kind, 0) + 1
    trials = study.trials
    noted = trials[trials["notes"].astype(str) != ""]
    return NotesText(
        n_excluded=len(excluded),
        excluded_kinds=", ".join(f"{v} {k}" for k, v in sorted(kinds.items())),
        excluded=table(["file", "reason", "detail"], [[p.file, p.kind, p.message] for p in excluded]),
        caveats=[p.line() for p in study.table.problems if not p.excluded],
        dropped=_dropped(results),
        noted=table(["file", "notes"], [[r.file, r.notes] for r in noted.itertuples()]) if len(noted) else None,
        questionnaire_notes=list(study.questionnaires.notes),
    )


def _dropped(results: StudyResults) -> list[str]:
    return [
        f"{s} / {m}: {subject} (incomplete: not in every condition)"
        for s, per in results.document["scenarios"].items()
        for m, rep in per.items()
        for subject in rep.get("dropped_subjects", [])
    ]


def power_how(doc: dict) -> str:
    """How the power document was computed, in one sentence."""
    src = doc.get("source") or {}
    if doc["kind"] == "simulation":
        pool = src.get("pool") or {}
        band = {"wilson": "Wilson", "beta": "Clopper–Pearson"}.get(src.get("band"), str(src.get("band", "")))
        return (f"Monte-Carlo: {src.get('studies', '?')} simulated studies of each size N, drawn from a pool of "
                f"{pool.get('size', '?')} simulated participants (seed {pool.get('seed', '?')}) with a fresh "
                f"Williams plan each and analysed with this report's tests; power = the share of studies with "
                f"p < α ({band} 95 % band in the figure). The observed effects are the whole pool's.")
    return (f"Analytic, from the observed effects of {src.get('data_dir', 'the pilot')} "
            f"(N = {src.get('n_participants', '?')}) taken as the true ones (* the pilot's N).")


def power_text(doc: dict, path: str, saved: figures.Saved | None, n_participants: int | None = None) -> PowerText:
    """The power section of a power document (:mod:`analysis.report.power_results`; ``saved``: its figure)."""
    sizes = summary_sizes(doc)
    pilot_n = (doc.get("source") or {}).get("n_participants")
    head = ["effect", *[f"N={n}" + ("*" if doc["kind"] == "pilot" and n == pilot_n else "") for n in sizes],
            f"N for {doc['target']:g}", "observed effect" + (" (pool)" if doc["kind"] == "simulation" else "")]
    by_scenario: dict[str, list[tuple[list[str], bool]]] = {}
    for entry in summary_entries(doc):
        e = entry.effect
        test = {"anova": "rm-ANOVA", "friedman": "Friedman"}.get(e["test"], f"t-test {e['a']} vs {e['b']}")
        name = f"{e.get('metric_title') or metric_title(e['metric'])}: {test}"
        if entry.error is not None:
            cells = [name, *["—"] * len(sizes), "—", f"not computed: {entry.error}"]
        else:
            cells = [name, *[_power_cell(x) for x in entry.powers], need_text(entry, doc), observed_text(e)]
        reached = entry.powers[-1] is not None and entry.powers[-1] >= doc["target"]
        by_scenario.setdefault(e["scenario"], []).append((cells, reached))
    stale = ""
    if doc["kind"] == "pilot" and n_participants is not None and pilot_n not in (None, n_participants):
        stale = (f"The power document counts {pilot_n} participants and this report {n_participants}: run "
                 "`navstudy power` on this folder again.")
    alt = "power against the number of participants N per scenario and metric, with the target power"
    return PowerText(
        file=path, generated=str(doc.get("generated", "")), how=power_how(doc), target=f"{doc['target']:g}",
        alpha=f"{doc['alpha']:g}",
        scenarios=[PowerScenario(scenario_title(s), table(head, [c for c, _ in rows], [b for _, b in rows]))
                   for s, rows in by_scenario.items()],
        figure=None if saved is None else image(saved, alt), assumptions=[str(a) for a in doc.get("assumptions", [])],
        stale=stale,
    )


def _power_cell(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"
