"""The study against the paper: the seven tests of Section V of Cognetti et al. (RA-L 2020), published
result beside this study's, so a lab replicating the study sees at a glance what replicated.

The published numbers are package data (``paper_results.toml``: F, df, p, the verdict, the differences the
paper states and the sentences they come from); :func:`load_paper_tests` reads them. :func:`compare`
puts each beside the same scenario × metric of a study's results (the report's ``results.json``
``scenarios`` part, or any ``{scenario: {metric: report_dict}}``):

* this study's F, df and p — the ANOVA line the report gives (its sphericity correction);
* the direction: each difference the paper states ("N > CG-V": the mean of N above that of CG-V), held
  against this study's condition means (untransformed, as the report's descriptives);
* a verdict (:data:`VERDICTS`): for a test the paper found significant, *replicated* when this study's p
  is below α and every stated difference has the same sign; *same direction, not significant*;
  *significant, another direction*; or *not replicated*. For a test the paper found not significant,
  *replicated (no effect)* when p ≥ α, else *not replicated (an effect)*. *inconclusive (no variance)*
  when at least half of the conditions have no variance (e.g. every trial ran to the time limit: the
  test then rests on a handful of values). *not computed* when the report could not run the test (its
  reason is given).

The comparison is of verdicts and signs only: a study's F is not expected to equal the paper's.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources

from analysis.errors import AnalysisError
from analysis.report.measures import ALPHA
from analysis.stats import apa
from experiment.log.metrics import scenario_kind

__all__ = ["VERDICTS", "Comparison", "PaperTest", "compare", "load_paper_tests", "paper_preferences"]

RESULTS_FILE = "paper_results.toml"
VERDICTS = (
    "replicated",
    "replicated (no effect)",
    "same direction, not significant",
    "significant, another direction",
    "not replicated",
    "not replicated (an effect)",
    "inconclusive (no variance)",
    "not computed",
)


@dataclass(frozen=True)
class PaperTest:
    """One published test (``paper_results.toml``)."""

    id: str
    scenario: str
    metric: str
    F: float
    df1: float
    df2: float
    p: float
    p_relation: str
    significant: bool
    transform: str
    direction: tuple[str, ...]
    quote: str
    printed: str = ""
    direction_quote: str = ""

    @property
    def claims(self) -> list[tuple[str, str]]:
        """The stated differences as ``(higher, lower)`` condition pairs."""
        out = []
        for d in self.direction:
            a, _, b = d.partition(" > ")
            out.append((a.strip(), b.strip()))
        return out

    def text(self) -> str:
        """The result as the paper prints it (``F(3,27) = 8.143, p = 0.001``)."""
        return self.printed or f"F({self.df1:g},{self.df2:g}) = {self.F:g}, p {self.p_relation} {self.p:g}"


@dataclass(frozen=True)
class Comparison:
    """One paper test beside this study's (module docstring)."""

    test: PaperTest
    verdict: str
    error: str | None = None
    F: float | None = None
    df1: float | None = None
    df2: float | None = None
    p: float | None = None
    corrected: bool = False
    means: dict[str, float] = field(default_factory=dict)
    holds: tuple[tuple[str, bool], ...] = ()
    constant: tuple[str, ...] = ()  # conditions in which every participant has the same value

    @property
    def caveat(self) -> str:
        """A warning when most conditions have no variance (e.g. every trial ran to the time limit): the
        test then rests on the few values that differ, and its verdict says little."""
        if self.means and 2 * len(self.constant) >= len(self.means):
            return f"no variance in {', '.join(self.constant)}: the test rests on the few values that differ"
        return ""

    @property
    def computed(self) -> bool:
        return self.error is None

    @property
    def significant(self) -> bool | None:
        return None if self.p is None else self.p < ALPHA

    def study_text(self) -> str:
        """``F(2.10, 18.90) = 3.40, p = .052`` (or why it was not computed)."""
        if not self.computed:
            return f"not computed: {self.error}"
        text = (f"F({apa.fmt_df(self.df1, self.corrected)}, {apa.fmt_df(self.df2, self.corrected)}) = "
                f"{apa.fmt_stat(self.F)}, {apa.fmt_p(self.p)}")
        return f"{text} ({self.caveat})" if self.caveat else text

    def direction_text(self) -> str:
        """Each stated difference with ✓ (this study's means agree) or ✗; the order of the means when the
        paper states none."""
        if self.holds:
            return ", ".join(f"{d} {'✓' if ok else '✗'}" for d, ok in self.holds)
        return self.order_text() if self.means else "—"

    def order_text(self) -> str:
        """This study's condition means, highest first: ``CG-H 52.1 > CG-V 50.3 > …``."""
        ranked = sorted(self.means.items(), key=lambda kv: -kv[1])
        return " > ".join(f"{c} {_short(m)}" for c, m in ranked)

    def to_dict(self) -> dict:
        t = self.test
        return {
            "id": t.id, "scenario": t.scenario, "metric": t.metric, "paper": t.text(),
            "paper_significant": t.significant, "paper_direction": list(t.direction),
            "study": self.study_text(), "F": self.F, "df1": self.df1, "df2": self.df2, "p": self.p,
            "significant": self.significant, "means": self.means,
            "direction_holds": {d: ok for d, ok in self.holds}, "verdict": self.verdict, "caveat": self.caveat,
        }



def _short(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


def load_paper_tests() -> list[PaperTest]:
    """The seven published tests, in the paper's order."""
    try:
        text = resources.files("analysis.report").joinpath(RESULTS_FILE).read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (OSError, tomllib.TOMLDecodeError) as exc:  # a broken installation, not a user's mistake
        raise AnalysisError(f"cannot read the paper's published results ({RESULTS_FILE}): {exc}") from exc
    return [PaperTest(**{**t, "direction": tuple(t.get("direction", ()))}) for t in data["test"]]


def paper_preferences() -> dict[str, str]:
    """The paper's sentence on the preferred condition, per scenario."""
    text = resources.files("analysis.report").joinpath(RESULTS_FILE).read_text(encoding="utf-8")
    return {p["scenario"]: p["quote"] for p in tomllib.loads(text).get("preference", [])}


def _find(scenarios: Mapping[str, Mapping[str, dict]], test: PaperTest) -> dict | None:
    kind = scenario_kind(test.scenario)
    for name, per in scenarios.items():
        if (name == test.scenario or scenario_kind(name) == kind) and test.metric in per:
            return per[test.metric]
    return None


def compare_one(test: PaperTest, rep: dict | None, alpha: float = ALPHA) -> Comparison:
    """One paper test against this study's report_dict of the same scenario × metric (None: absent)."""
    if rep is None:
        return Comparison(test, "not computed", error="the study has no such measure")
    if "error" in rep:
        return Comparison(test, "not computed", error=str(rep["error"]))
    a = rep["anova"]
    reported = a["reported"]
    means = {d["level"]: float(d["mean"]) for d in rep["descriptives"] if d.get("mean") is not None}
    constant = tuple(d["level"] for d in rep["descriptives"] if d.get("sd") == 0)
    holds = tuple((f"{hi} > {lo}", hi in means and lo in means and means[hi] > means[lo]) for hi, lo in test.claims)
    p = reported.get("p")
    if p is None or a.get("F") is None or (isinstance(p, float) and math.isnan(p)):
        return Comparison(test, "not computed", error="the ANOVA is undefined (no variance)", means=means,
                          holds=holds)
    sig = p < alpha
    every = all(ok for _, ok in holds)
    if test.significant:
        verdict = ("replicated" if every else "significant, another direction") if sig else \
                  ("same direction, not significant" if every else "not replicated")
    else:
        verdict = "not replicated (an effect)" if sig else "replicated (no effect)"
    if constant and 2 * len(constant) >= len(means):
        verdict = "inconclusive (no variance)"
    return Comparison(test, verdict, F=float(a["F"]), df1=float(reported["df1"]), df2=float(reported["df2"]),
                      p=float(p), corrected=a.get("chosen", "none") != "none", means=means, holds=holds,
                      constant=constant)


def compare(scenarios: Mapping[str, Mapping[str, dict]], alpha: float = ALPHA) -> list[Comparison]:
    """Every paper test against ``scenarios`` (``{scenario: {metric: report_dict}}``), in the paper's order."""
    return [compare_one(t, _find(scenarios, t), alpha) for t in load_paper_tests()]
