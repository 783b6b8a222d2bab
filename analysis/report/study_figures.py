"""Every figure of the study report, drawn from the study and its results (:func:`draw_figures`) and
written as PNG and SVG into the report folder: per scenario each tested metric (Figs. 6 and 8),
λ_min(P⁻¹) over time of a representative participant (Fig. 7), the tiles of one participant in #2
(Fig. 5); and the preferred conditions.

The figures are planned first (what to draw, from which data: :class:`FigureJob`), then drawn and saved in
parallel processes (one per core, up to :data:`MAX_WORKERS`) — each figure alone, so the files are the
same however many processes draw them — and collected in drawing order."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.report import figures
from analysis.report.measures import ALPHA, SUBJECT, WITHIN, scenario_title
from analysis.report.results import MetricResult, Study, StudyResults
from analysis.report.trial_table import condition_order, representative
from experiment.log.metrics import scenario_kind

#: At most this many processes draw the figures (a pool costs ~0.1 s; one figure ~0.2–1 s).
MAX_WORKERS = 8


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


@dataclass(frozen=True)
class FigureJob:
    """One figure to draw and save as ``stem``: ``draw(*args, **kwargs)`` returns the figure (or, for the
    tiles, the figure and where its tile centres came from). ``key``: where it goes in :class:`StudyFigures`
    (``("metric", scenario, metric)``, ``("lambda", scenario, who)``, ``("tiles", scenario, who)`` or
    ``("preferences",)``); ``cost``: a rough rank, the dearest are started first."""

    key: tuple
    stem: str
    draw: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    cost: int = 1


def draw_figures(study: Study, results: StudyResults, out_dir: Path, *, workers: int | None = None) -> StudyFigures:
    """Draw and save every figure (module docstring). ``workers``: processes that draw (default: one per
    core, up to :data:`MAX_WORKERS`; 1 = in this process); the files do not depend on it."""
    figs = StudyFigures(out_dir)
    jobs = plan_figures(study, results, figs)
    for job, (saved, source) in zip(jobs, _draw_all(jobs, Path(out_dir), workers), strict=True):
        figs.files += [saved.png, saved.svg]
        kind, *where = job.key
        if kind == "metric":
            figs.metrics[(where[0], where[1])] = saved
        elif kind == "lambda":
            figs.lambda_time[where[0]] = RepresentativeFigure(where[1], saved)
        elif kind == "tiles":
            figs.tiles[where[0]] = RepresentativeFigure(where[1], saved, source)
        else:
            figs.preferences = saved
    return figs


def plan_figures(study: Study, results: StudyResults, figs: StudyFigures) -> list[FigureJob]:
    """The figures to draw, in drawing order; each representative figure is first recorded in ``figs`` as
    ``RepresentativeFigure(None)`` (no figure: no participant has a trial in every condition)."""
    jobs: list[FigureJob] = []
    for s in study.scenarios:
        for letter, m in zip("abcdefgh", results.metrics[s], strict=False):
            if m.data[m.spec.name].notna().any():
                jobs.append(FigureJob(("metric", s, m.spec.name), f"fig_{s}_{m.spec.name}", *_metric_figure(m, letter)))
        figs.lambda_time[s] = RepresentativeFigure(None)  # its place in the order; replaced once drawn
        who, series = _representative_series(study, s, "lambda_min_info_mean")
        if who is not None:
            title = rf"{scenario_title(s)}: $\lambda_{{\min}}(\mathbf{{P}}^{{-1}})$ of {who}"
            jobs.append(FigureJob(("lambda", s, who), f"fig_{s}_lambda_time", figures.lambda_figure, (series,),
                                  {"title": title}, cost=3))
        if scenario_kind(s) == "monitoring":
            figs.tiles[s] = RepresentativeFigure(None)
            who, series = _representative_series(study, s, "tile_difference")
            if who is not None:
                jobs.append(FigureJob(("tiles", s, who), f"fig_{s}_tiles", figures.tiles_figure, (series,),
                                      {"title": f"{scenario_title(s)}: tiles of {who}"}, cost=5))
    if study.preferences:
        titles = {s: scenario_title(s) for s in study.preferences}
        jobs.append(FigureJob(("preferences",), "fig_preferences", figures.preferences_figure,
                              (study.preferences, titles)))
    return jobs


def draw_one(job: FigureJob, out_dir: Path) -> tuple[figures.Saved, str]:
    """Draw and save one figure: what :func:`analysis.report.figures.save` wrote, and the tiles' source."""
    drawn = job.draw(*job.args, **job.kwargs)
    fig, source = drawn if isinstance(drawn, tuple) else (drawn, "")
    return figures.save(fig, out_dir, job.stem), source


def _draw_all(jobs: list[FigureJob], out_dir: Path, workers: int | None) -> list[tuple[figures.Saved, str]]:
    """:func:`draw_one` of every job, in job order; in parallel processes when there are cores for it."""
    if workers is None:
        workers = min(os.cpu_count() or 1, MAX_WORKERS, len(jobs))
    if workers > 1 and len(jobs) > 1:
        out_dir.mkdir(parents=True, exist_ok=True)  # an unwritable folder fails here, not in a worker
        try:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                dearest_first = sorted(range(len(jobs)), key=lambda i: -jobs[i].cost)
                futures = {i: pool.submit(draw_one, jobs[i], out_dir) for i in dearest_first}
                return [futures[i].result() for i in range(len(jobs))]
        except (OSError, BrokenProcessPool):  # no processes here (sandbox, no /dev/shm): draw in this one
            pass
    return [draw_one(job, out_dir) for job in jobs]


def _metric_figure(m: MetricResult, letter: str) -> tuple[Callable[..., Any], tuple, dict]:
    """(draw, args, kwargs) of one metric's figure."""
    return figures.metric_figure, (m.data.dropna(),), {
        "dv": m.spec.name,
        "title": f"({letter}) {m.spec.fig_title or m.spec.title}",
        "ylabel": m.spec.ylabel,
        "report": m.rep if m.ok else None,
        "alpha": ALPHA,
    }


def _representative_series(study: Study, s: str, metric: str) -> tuple[str | None, dict]:
    """The participant closest to the median in ``metric`` and their series per condition (kept from the
    first read of the trial files: :meth:`~analysis.report.trial_table.TrialTable.series_of`)."""
    trials = study.trials
    sub = trials[trials["scenario"] == s]
    who = representative(trials, s, metric, condition_order(sub[WITHIN]))
    if who is None:
        return None, {}
    rows = sub[sub[SUBJECT] == who]
    return who, {r.condition: study.table.series_of(r.file) for r in rows.itertuples()}
