"""results.tex: every test as LaTeX/APA text, from ``templates/results.tex.j2``.

The LaTeX environment uses ``\\BLOCK{…}``, ``\\VAR{…}`` and ``\\#{…}`` as jinja2's delimiters (LaTeX's own
braces stay text) and no autoescaping: every text goes through the ``tex`` filter (:func:`tex`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from jinja2 import Environment, PackageLoader, StrictUndefined

from analysis.report.measures import SIMULATED_NOTICE, scenario_title
from analysis.report.results import MetricResult, Study, StudyResults
from analysis.stats import apa
from analysis.stats.render import num
from analysis.stats.rm_anova import CORRECTION_NAMES

TEX_ESCAPES = {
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
TRANSFORMED = {"none": "", "arcsine": " (arcsine-transformed)", "sqrt": " (square-root-transformed)"}


def tex(text: object) -> str:
    """Text set in LaTeX as it reads: the special characters escaped, dashes and ÷ in ASCII."""
    return "".join(TEX_ESCAPES.get(c, c) for c in str(text))


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


FILTERS = {
    "tex": tex,
    "num3": lambda x: num(x, 3),
    "unit": lambda x: apa.fmt_unit(_nan(x)),
    "stat": lambda x: apa.fmt_stat(_nan(x)),
    "p": lambda x: f"${apa.fmt_p(_nan(x))}$",
    "df": apa.fmt_df,
    "g": lambda x: apa.MISSING if x is None else f"{x:g}",
}


@dataclass(frozen=True)
class TexMetric:
    """One metric's paragraph: its name in words, the report dict, how the data were transformed and
    the sphericity correction reported (``""`` when none)."""

    title: str
    rep: dict
    transformed: str = ""
    correction: str = ""

    @property
    def error(self) -> str | None:
        return self.rep.get("error")


@dataclass(frozen=True)
class TexScenario:
    title: str
    metrics: list[TexMetric]
    preferences: list[tuple[str, int]]  # most preferred first; empty: no answers

    @property
    def n_preferences(self) -> int:
        return sum(v for _, v in self.preferences)


def tex_metric(m: MetricResult) -> TexMetric:
    title = m.spec.title.replace("λ_min(P⁻¹)", "minimum eigenvalue of the information matrix")
    if "error" in m.rep:
        return TexMetric(title, m.rep)
    chosen = m.rep["anova"]["chosen"]
    correction = "" if chosen == "none" else CORRECTION_NAMES[chosen]
    return TexMetric(title, m.rep, TRANSFORMED[m.rep["transform"]], correction)


def latex_environment() -> Environment:
    env = Environment(
        loader=PackageLoader("analysis.report", "templates"),
        block_start_string=r"\BLOCK{",
        block_end_string="}",
        variable_start_string=r"\VAR{",
        variable_end_string="}",
        comment_start_string=r"\#{",
        comment_end_string="}",
        autoescape=False,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters.update(FILTERS)
    return env


def render_tex(study: Study, results: StudyResults) -> str:
    """results.tex as one string."""
    scenarios = [
        TexScenario(
            scenario_title(s),
            [tex_metric(m) for m in results.metrics[s]],
            sorted(study.preferences.get(s, {}).items(), key=lambda kv: -kv[1]),
        )
        for s in study.scenarios
    ]
    notice = SIMULATED_NOTICE if study.simulated else None
    return latex_environment().get_template("results.tex.j2").render(scenarios=scenarios, notice=notice)
