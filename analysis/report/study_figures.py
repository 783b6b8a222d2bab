"""Every figure of the study report, drawn from the study and its results (:func:`draw_figures`) and
written as PNG and SVG into the report folder: per scenario each tested metric (Figs. 6 and 8),
λ_min(P⁻¹) over time of a representative participant (Fig. 7), the tiles of one participant in #2
(Fig. 5); and the preferred conditions."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from analysis.report import figures
from analysis.report.measures import ALPHA, SUBJECT, WITHIN, scenario_title
from analysis.report.results import MetricResult, Study, StudyResults
from analysis.report.trial_table import condition_order, representative, trial_series
from experiment.log.metrics import scenario_kind


@dataclass(frozen=True)
class RepresentativeFigure:
    """A figure of one participant's trials; ``who`` is None when no participant has a trial in every
    condition (then there is no figure). ``source``: where the tile centres came from (tiles only)."""

    who: str | None
    saved: figures.Saved | None = None
    source: str = ""


@dataclass
class StudyFigures:
    """The saved figures, by what they show; ``files``: every PNG and SVG written, in drawing order."""

    out_dir: Path
    metrics: dict[tuple[str, str], figures.Saved] = field(default_factory=dict)  # (scenario, metric)
    lambda_time: dict[str, RepresentativeFigure] = field(default_factory=dict)
    tiles: dict[str, RepresentativeFigure] = field(default_factory=dict)
    preferences: figures.Saved | None = None
    files: list[Path] = field(default_factory=list)

    def save(self, fig, stem: str) -> figures.Saved:
        saved = figures.save(fig, self.out_dir, stem)
        self.files += [saved.png, saved.svg]
        return saved


def draw_figures(study: Study, results: StudyResults, out_dir: Path) -> StudyFigures:
    """Draw and save every figure (module docstring)."""
    figs = StudyFigures(out_dir)
    for s in study.scenarios:
        for letter, m in zip("abcdefgh", results.metrics[s], strict=False):
            if m.data[m.spec.name].notna().any():
                figs.metrics[(s, m.spec.name)] = figs.save(_metric_figure(m, letter), f"fig_{s}_{m.spec.name}")
        figs.lambda_time[s] = _lambda_figure(study, s, figs)
        if scenario_kind(s) == "monitoring":
            figs.tiles[s] = _tiles_figure(study, s, figs)
    if study.preferences:
        titles = {s: scenario_title(s) for s in study.preferences}
        figs.preferences = figs.save(figures.preferences_figure(study.preferences, titles), "fig_preferences")
    return figs


def _metric_figure(m: MetricResult, letter: str):
    return figures.metric_figure(
        m.data.dropna(),
        dv=m.spec.name,
        title=f"({letter}) {m.spec.fig_title or m.spec.title}",
        ylabel=m.spec.ylabel,
        report=m.rep if m.ok else None,
        alpha=ALPHA,
    )


def _representative_series(study: Study, s: str, metric: str) -> tuple[str | None, dict]:
    """The participant closest to the median in ``metric`` and their series per condition."""
    trials = study.trials
    sub = trials[trials["scenario"] == s]
    who = representative(trials, s, metric, condition_order(sub[WITHIN]))
    if who is None:
        return None, {}
    rows = sub[sub[SUBJECT] == who]
    return who, {r.condition: trial_series(study.data_dir, r.file) for r in rows.itertuples()}


def _lambda_figure(study: Study, s: str, figs: StudyFigures) -> RepresentativeFigure:
    who, series = _representative_series(study, s, "lambda_min_info_mean")
    if who is None:
        return RepresentativeFigure(None)
    title = rf"{scenario_title(s)}: $\lambda_{{\min}}(\mathbf{{P}}^{{-1}})$ of {who}"
    return RepresentativeFigure(who, figs.save(figures.lambda_figure(series, title=title), f"fig_{s}_lambda_time"))


def _tiles_figure(study: Study, s: str, figs: StudyFigures) -> RepresentativeFigure:
    who, series = _representative_series(study, s, "tile_difference")
    if who is None:
        return RepresentativeFigure(None)
    fig, source = figures.tiles_figure(series, title=f"{scenario_title(s)}: tiles of {who}")
    return RepresentativeFigure(who, figs.save(fig, f"fig_{s}_tiles"), source)
