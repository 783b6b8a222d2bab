"""The study report of a data folder: ``navstudy report DATA [--out DIR]`` and :func:`build_report`.

From the trial logs (:mod:`analysis.report.trial_table`) and the questionnaires in the registry
(:mod:`analysis.report.questionnaires`), per scenario, the measures of the paper's Section V, each with every
test of :func:`analysis.stats.summary.report_dict` (condition = within factor, participant = subject;
the measures are :mod:`analysis.report.measures`):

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

Written into the output folder (default ``DATA/report``). A folder that already holds a report is
refused unless ``replace`` (``navstudy report --force``): nothing is overwritten without being asked.

``report.html``       from ``templates/report.html.j2`` (:mod:`analysis.report.page`); self-contained
                      (figures embedded as base64 PNG; no external file, font or script);
                      its first line — and the first thing on the page — is :data:`SIMULATED_NOTICE`
                      when any participant is simulated
``results.json``      ``{"simulated", "scenarios": {scenario: {metric: report_dict | {"error": …}}},
                      "preferences": {scenario: {condition: count}}, "against_the_paper": [the paper's
                      seven tests beside this study's (:mod:`analysis.report.paper`)], …}``
``trials.csv``        the trials table (one row per analysed trial)
``questionnaire.csv`` participant, scenario, condition, rating, simulated
``problems.csv``      the files not analysed (or analysed with a caveat) and why
``results.tex``       every test as LaTeX/APA text (``templates/results.tex.j2``, :mod:`analysis.report.latex`)
``fig_*.png|svg``     every figure

When the data folder has power results — ``DATA/power/power.json``, where ``navstudy power DATA`` (or
``navstudy power --simulate --out DATA/power``) writes them — the page and results.tex get a power section
(:func:`analysis.report.text.power_text`, :func:`analysis.report.latex.tex_power`): per scenario the
effects, their power at each N and the N for the target, and the power curves (``fig_power_curve``). A
power.json that is not a power document stops the report with one line naming the file and what is wrong.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from analysis.errors import AnalysisError
from analysis.report import figures as report_figures
from analysis.report.latex import render_tex, tex_power
from analysis.report.measures import SIMULATED_NOTICE, SUBJECT
from analysis.report.page import render_page
from analysis.report.paper import compare
from analysis.report.power_figure import power_figure
from analysis.report.power_results import power_file, read_power
from analysis.report.results import Headline, Study, StudyResults, analyse_study, read_study
from analysis.report.study_figures import StudyFigures, draw_figures
from analysis.report.text import page_text, power_text
from analysis.report.trial_table import TrialProblem

PROBLEM_COLUMNS = ["file", "kind", "excluded", "participant", "scenario", "condition", "attempt", "message"]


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
    caveats: list[str] = field(default_factory=list)
    """Problems of files (or of the registry) that were analysed all the same, one line each."""
    power: Path | None = None
    """The power document shown in the report's power section (None: the data folder has none)."""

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


def build_report(
    data_dir: str | Path, out_dir: str | Path | None = None, *, draw: bool = True, replace: bool = True
) -> ReportResult:
    """Read the data folder, run every test, draw every figure and write the report files.

    ``draw=False`` leaves out the figures (statistics, tables and text only; a few seconds faster).
    ``replace=False``: an output folder that already holds a report is refused (:func:`existing_report`).

    Raises :class:`AnalysisError` for a folder that is not a data folder or has no trial to analyse.
    """
    t0 = time.perf_counter()
    study = read_study(data_dir)
    power_path = power_file(study.data_dir)
    power = read_power(power_path)  # checked before anything is written
    if not replace:
        refuse_existing_report(Path(out_dir) if out_dir is not None else study.data_dir / "report")
    out = report_folder(study.data_dir, out_dir)
    results = analyse_study(study)
    results.document["against_the_paper"] = [c.to_dict() for c in compare(results.document["scenarios"])]
    try:
        figs = draw_figures(study, results, out) if draw else None
        power_fig = report_figures.save(power_figure(power), out, POWER_FIGURE) if power and draw else None
    except OSError as exc:  # an unwritable folder, a full disk
        raise AnalysisError(f"cannot write the figures into {out}: {exc.strerror or exc}") from exc
    section = None if power is None else PowerSection(power, power_path, power_fig)
    paths = write_report(out, study, results, figs, section)
    res = _result(paths, study, results, figs, seconds=time.perf_counter() - t0)
    if section is not None:
        res.power = power_path
        res.figures += [] if power_fig is None else [power_fig.png, power_fig.svg]
    return res


POWER_FIGURE = "fig_power_curve"


@dataclass(frozen=True)
class PowerSection:
    """The data folder's power document, its path and its figure as saved in the report folder (or None)."""

    doc: dict
    path: Path
    figure: report_figures.Saved | None


REPORT_FILES = ("report.html", "results.json", "trials.csv", "questionnaire.csv", "problems.csv", "results.tex")


def existing_report(out: Path) -> list[Path]:
    """The files of an earlier report in ``out`` (the fixed names and the figures ``fig_*.png|svg``)."""
    if not out.is_dir():
        return []
    figs = sorted(p for p in out.glob("fig_*") if p.suffix in (".png", ".svg"))
    return [out / name for name in REPORT_FILES if (out / name).exists()] + figs


def refuse_existing_report(out: Path) -> None:
    """:class:`AnalysisError` when ``out`` already holds a report (or is a file)."""
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"the report folder {out} is a file: give --out a folder")
    found = existing_report(out)
    if found:
        names = ", ".join(p.name for p in found[:3]) + (f" and {len(found) - 3} more" if len(found) > 3 else "")
        raise AnalysisError(
            f"{out} already holds a report ({names}): it is not replaced unless you give --force "
            "(or choose another --out folder)"
        )


def report_folder(data_dir: Path, out_dir: str | Path | None) -> Path:
    """The output folder (default ``DATA/report``), created if needed."""
    out = Path(out_dir) if out_dir is not None else data_dir / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"cannot create the report folder {out}: {exc.strerror or exc}") from exc
    return out


def write_report(out: Path, study: Study, results: StudyResults, figs: StudyFigures | None,
                 power: PowerSection | None = None) -> dict[str, Path]:
    """Write the tables, results.json, results.tex and report.html (with ``power``'s section); their paths."""
    paths = {
        "html": out / "report.html",
        "json": out / "results.json",
        "trials": out / "trials.csv",
        "questionnaire": out / "questionnaire.csv",
        "problems": out / "problems.csv",
        "tex": out / "results.tex",
    }
    tables = {"trials": study.trials, "questionnaire": _questionnaire_table(study),
              "problems": problems_table(study.table.problems)}
    for kind, table in tables.items():
        try:
            table.to_csv(paths[kind], index=False)
        except OSError as exc:
            raise AnalysisError(f"cannot write {paths[kind]}: {exc.strerror or exc}") from exc
    _write(paths["json"], json.dumps(results.document, indent=2, ensure_ascii=False, allow_nan=False) + "\n")
    n = int(study.trials[SUBJECT].nunique())
    tex_section = None if power is None else tex_power(power.doc, power.figure.png.name if power.figure else "")
    html_section = None if power is None else power_text(power.doc, str(power.path), power.figure, n)
    _write(paths["tex"], render_tex(study, results, tex_section))
    _write(paths["html"], render_page(page_text(study, results, figs, html_section)))
    return paths


def problems_table(problems: list[TrialProblem]) -> pd.DataFrame:
    """problems.csv: one row per file not analysed or analysed with a caveat."""
    return pd.DataFrame(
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
            for p in problems
        ],
        columns=PROBLEM_COLUMNS,
    )


def _questionnaire_table(study: Study) -> pd.DataFrame:
    """questionnaire.csv: the ratings, whole numbers written without a decimal point."""
    q = study.questionnaires.ratings.copy()
    q["rating"] = q["rating"].map(lambda v: int(v) if float(v).is_integer() else v)
    return q


def _result(
    paths: dict[str, Path], study: Study, results: StudyResults, figs: StudyFigures | None, *, seconds: float
) -> ReportResult:
    trials, table = study.trials, study.table
    return ReportResult(
        out_dir=paths["html"].parent,
        html=paths["html"],
        results_json=paths["json"],
        trials_csv=paths["trials"],
        questionnaire_csv=paths["questionnaire"],
        problems_csv=paths["problems"],
        tex=paths["tex"],
        figures=[] if figs is None else figs.files,
        simulated=study.simulated,
        n_participants=int(trials[SUBJECT].nunique()),
        n_trials=int(len(trials)),
        files_read=table.files_read,
        read_seconds=table.seconds,
        seconds=seconds,
        excluded=[p.line() for p in table.excluded],
        caveats=[p.line() for p in table.problems if not p.excluded],
        headlines=results.headlines,
        preferences=results.document["preferences"],
        results=results.document,
    )


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise AnalysisError(f"cannot write {path}: {exc.strerror or exc}") from exc
