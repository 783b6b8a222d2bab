"""results.tex: every test as LaTeX/APA text, from ``templates/results.tex.j2``.

The LaTeX environment uses ``\\BLOCK{…}``, ``\\VAR{…}`` and ``\\#{…}`` as jinja2's delimiters (LaTeX's own
braces stay text) and no autoescaping: every text goes through the ``tex`` filter (:func:`tex`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from jinja2 import Environment, PackageLoader, StrictUndefined

from analysis.report.measures import SIMULATED_NOTICE, metric_title, scenario_title
from analysis.report.power_results import PowerEntry, summary_entries, summary_sizes
from analysis.report.results import MetricResult, Study, StudyResults
from analysis.report.text import power_how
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


def _words(title: str) -> str:
    return title.replace("λ_min(P⁻¹)", "minimum eigenvalue of the information matrix")


def tex_metric(m: MetricResult) -> TexMetric:
    title = _words(m.spec.title)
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


@dataclass(frozen=True)
class TexPowerRow:
    """One effect of the power table: its name (text), the power at each N, the N for the target and the
    observed effect (both LaTeX already)."""

    effect: str
    powers: list[str]
    need: str
    observed: str


@dataclass(frozen=True)
class TexPower:
    how: str  # LaTeX already
    sizes: list[int]
    pilot_n: int | None
    target: float
    alpha: float
    scenarios: list[tuple[str, list[TexPowerRow]]]
    figure: str  # the figure file beside results.tex ("" when none was drawn)


def _tex_observed(e: dict) -> str:
    obs = e.get("observed") or {}
    if obs.get("partial_eta_sq") is not None:
        rho = "" if obs.get("mean_corr") is None else rf", $\bar\rho = {obs['mean_corr']:.2f}$"
        return rf"$\eta_p^2 = {obs['partial_eta_sq']:.2f}$, $f = {obs['cohens_f']:.2f}${rho}"
    return rf"$d_z = {obs['dz']:.2f}$" if obs.get("dz") is not None else ""


def _tex_power_row(entry: PowerEntry, doc: dict) -> TexPowerRow:
    e = entry.effect
    test = {"anova": "rm-ANOVA", "friedman": "Friedman"}.get(e["test"], f"t-test {e['a']} vs. {e['b']}")
    name = tex(f"{_words(e.get('metric_title') or metric_title(e['metric']))}: {test}")
    if entry.error is not None:
        return TexPowerRow(name, ["---"] * len(entry.powers), "---", r"\emph{not computed}")
    if entry.need is not None:
        need = str(entry.need)
    else:
        need = f"$> {max(doc['sizes'])}$" if doc["kind"] == "simulation" else "---"
    return TexPowerRow(name, ["---" if x is None else f"{x:.2f}" for x in entry.powers], need, _tex_observed(e))


def tex_power(doc: dict, figure: str = "") -> TexPower:
    """The power section of results.tex from a power document (:mod:`analysis.report.power_results`)."""
    rows: dict[str, list[TexPowerRow]] = {}
    for entry in summary_entries(doc):
        rows.setdefault(entry.effect["scenario"], []).append(_tex_power_row(entry, doc))
    pilot_n = (doc.get("source") or {}).get("n_participants") if doc["kind"] == "pilot" else None
    how = tex(power_how(doc)).replace("α", r"$\alpha$")  # the sentence as LaTeX
    return TexPower(how, summary_sizes(doc), pilot_n, doc["target"], doc["alpha"],
                    [(scenario_title(s), r) for s, r in rows.items()], figure)


def render_tex(study: Study, results: StudyResults, power: TexPower | None = None) -> str:
    """results.tex as one string (``power``: the data folder's power section, :func:`tex_power`)."""
    scenarios = [
        TexScenario(
            scenario_title(s),
            [tex_metric(m) for m in results.metrics[s]],
            sorted(study.preferences.get(s, {}).items(), key=lambda kv: -kv[1]),
        )
        for s in study.scenarios
    ]
    notice = SIMULATED_NOTICE if study.simulated else None
    return latex_environment().get_template("results.tex.j2").render(scenarios=scenarios, notice=notice,
                                                                       power=power)
