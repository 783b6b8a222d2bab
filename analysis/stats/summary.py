"""All the tests of one dependent variable in a one-way repeated-measures design, as one result.

:func:`rm_report` runs, on a tidy table: listwise deletion of incomplete subjects, the transform,
descriptives (of the *untransformed* data), and — on the *transformed* data — Shapiro–Wilk per level,
Mauchly's test, the ANOVA with both sphericity corrections and the decision rule, Bonferroni-adjusted
paired t-tests, Friedman's test and Bonferroni-adjusted Wilcoxon pairs. :func:`report_dict` is the same
as a JSON-ready dict (the ``navstudy anova --json`` file; the study report calls it per scenario ×
metric). Its keys::

    dv, within, subject, transform, n_subjects, dropped_subjects: [subject, ...]
    levels: [level, ...]                       (the order used everywhere)
    descriptives: [{level, n, mean, sd, se, ci95: [lo, hi]}]      untransformed data
    normality: [{level, n, W, p}]                                  Shapiro–Wilk, analysed data
    sphericity: {W, chi2, dof, p, apa}                             Mauchly
    anova: {F, df1, df2, p, np2, ng2, ss_effect, ss_error, ss_subjects,
            gg: {eps, df1, df2, p}, hf: {eps, df1, df2, p},
            chosen: none|gg|hf, correction_requested, reason, reported: {eps, df1, df2, p}}
    posthoc: [{a, b, n, mean_diff, t, df, p_unc, p_bonf, effect_size, effect_size_kind, apa}]
                                               mean_diff = mean(a − b), analysed scale
    friedman: {Q, df, p, kendall_w, apa}
    wilcoxon: [{a, b, n, n_nonzero, W, p_unc, p_bonf, apa}]
    apa: the ANOVA line with the chosen correction
    analysed: what the tests ran on ("arcsine-transformed (...) data"), definitions: {...}
    notes: [message, ...]                      dropped subjects, undefined tests, ...

Numbers are plain floats/ints; an undefined number is ``null`` (never NaN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import pandas as pd

from analysis.errors import AnalysisError
from analysis.stats import apa
from analysis.stats.descriptives import descriptives_of, normality_of, zero_variance_notes
from analysis.stats.nonparametric import FriedmanResult, friedman_of, nonparametric_notes, wilcoxon_pairs_of
from analysis.stats.posthoc import EFFECT_SIZE_DEFINITION, EFFECT_SIZE_KIND, posthoc_notes, posthoc_ttests_of
from analysis.stats.rm_anova import CORRECTIONS, AnovaResult, Sphericity, rm_anova_of
from analysis.stats.tables import prepare, validate_long
from analysis.stats.transforms import TRANSFORMS, apply_transform, check_transform

DEFINITIONS = {
    "np2": "partial eta squared: SS_effect / (SS_effect + SS_error)",
    "ng2": "generalised eta squared: SS_effect / (SS_effect + SS_subjects + SS_error)",
    EFFECT_SIZE_KIND: EFFECT_SIZE_DEFINITION,
    "gg": "Greenhouse–Geisser: df1 and df2 multiplied by eps_GG",
    "hf": "Huynh–Feldt: df1 and df2 multiplied by eps_HF = (n(k−1)eps_GG − 2) / ((k−1)(n−1−(k−1)eps_GG)), capped at 1",
    "kendall_w": "Kendall's W = Q / (n (k − 1))",
}


@dataclass(frozen=True)
class RMReport:
    """The results of :func:`rm_report`; tables are tidy DataFrames (see the module docstring)."""

    dv: str
    within: str
    subject: str
    transform: str
    correction_requested: str
    levels: list[str]
    n_subjects: int
    dropped_subjects: list[str]
    descriptives: pd.DataFrame
    normality: pd.DataFrame
    anova: AnovaResult
    posthoc: pd.DataFrame
    friedman: FriedmanResult
    wilcoxon: pd.DataFrame
    notes: list[str] = field(default_factory=list)

    @property
    def analysed(self) -> str:
        return f"{TRANSFORMS[self.transform]} data"

    @property
    def apa(self) -> str:
        return apa.apa_anova(self.anova)

    def to_dict(self) -> dict:
        """The JSON-ready dict (see the module docstring)."""
        return {
            "dv": self.dv,
            "within": self.within,
            "subject": self.subject,
            "transform": self.transform,
            "n_subjects": self.n_subjects,
            "dropped_subjects": list(self.dropped_subjects),
            "levels": list(self.levels),
            "descriptives": _descriptives_dicts(self.descriptives),
            "normality": _normality_dicts(self.normality),
            "sphericity": _sphericity_dict(self.anova.sphericity),
            "anova": _anova_dict(self.anova, self.correction_requested),
            "posthoc": _posthoc_dicts(self.posthoc),
            "friedman": _friedman_dict(self.friedman),
            "wilcoxon": _wilcoxon_dicts(self.wilcoxon),
            "apa": self.apa,
            "analysed": self.analysed,
            "descriptives_of": "untransformed data",
            "definitions": dict(DEFINITIONS),
            "notes": list(self.notes),
        }


def _descriptives_dicts(table: pd.DataFrame) -> list[dict]:
    return [
        {
            "level": r.level,
            "n": int(r.n),
            "mean": _num(r.mean),
            "sd": _num(r.sd),
            "se": _num(r.se),
            "ci95": [_num(r.ci_lo), _num(r.ci_hi)],
        }
        for r in table.itertuples(index=False)
    ]


def _normality_dicts(table: pd.DataFrame) -> list[dict]:
    return [{"level": r.level, "n": int(r.n), "W": _num(r.W), "p": _num(r.p)} for r in table.itertuples(index=False)]


def _sphericity_dict(s: Sphericity) -> dict:
    return {
        "W": _num(s.W),
        "chi2": _num(s.chi2),
        "dof": int(s.dof),
        "p": _num(s.p),
        "apa": apa.apa_mauchly(s.W, s.chi2, s.dof, s.p) if s.defined else None,
    }


def _anova_dict(a: AnovaResult, requested: str) -> dict:
    return {
        "F": _num(a.F),
        "df1": int(a.df1),
        "df2": int(a.df2),
        "p": _num(a.p),
        "np2": _num(a.np2),
        "ng2": _num(a.ng2),
        "ss_effect": _num(a.ss_effect),
        "ss_error": _num(a.ss_error),
        "ss_subjects": _num(a.ss_subjects),
        "gg": _corr(a.gg),
        "hf": _corr(a.hf),
        "chosen": a.chosen,
        "correction_requested": requested,
        "reason": a.reason,
        "reported": _corr(a.reported),
    }


def _posthoc_dicts(table: pd.DataFrame) -> list[dict]:
    return [
        {
            "a": r.a,
            "b": r.b,
            "n": int(r.n),
            "mean_diff": _num(r.mean_diff),
            "t": _num(r.t),
            "df": int(r.df),
            "p_unc": _num(r.p_unc),
            "p_bonf": _num(r.p_bonf),
            "effect_size": _num(r.effect_size),
            "effect_size_kind": r.effect_size_kind,
            "apa": apa.apa_ttest(r.t, int(r.df), r.p_bonf, r.effect_size),
        }
        for r in table.itertuples(index=False)
    ]


def _friedman_dict(fr: FriedmanResult) -> dict:
    return {
        "Q": _num(fr.Q),
        "df": int(fr.df),
        "p": _num(fr.p),
        "kendall_w": _num(fr.kendall_w),
        "apa": apa.apa_friedman(fr) if fr.defined else None,
    }


def _wilcoxon_dicts(table: pd.DataFrame) -> list[dict]:
    return [
        {
            "a": r.a,
            "b": r.b,
            "n": int(r.n),
            "n_nonzero": int(r.n_nonzero),
            "W": _num(r.W),
            "p_unc": _num(r.p_unc),
            "p_bonf": _num(r.p_bonf),
            "apa": apa.apa_wilcoxon(r.W, r.p_bonf),
        }
        for r in table.itertuples(index=False)
    ]


def rm_report(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    transform: str = "none",
    correction: str = "auto",
    levels: Sequence[str] | None = None,
    alpha: float = 0.05,
) -> RMReport:
    """Run every test of one dependent variable (see the module docstring) and return an :class:`RMReport`.

    ``transform``: ``"none"``, ``"arcsine"`` or ``"sqrt"`` (:mod:`analysis.stats.transforms`), applied to
    every row before the tests. ``correction``: ``"auto"``, ``"none"``, ``"gg"`` or ``"hf"``
    (:func:`analysis.stats.rm_anova.choose_correction`). ``levels``: the level order (default: N, CG-N,
    CG-V, CG-H when those are the levels, else order of first appearance).
    Raises :class:`AnalysisError` for bad input or when the ANOVA is undefined.
    """
    check_transform(transform)
    if correction not in CORRECTIONS:
        raise AnalysisError(f"unknown correction {correction!r}; choose one of: {', '.join(CORRECTIONS)}")
    raw = prepare(data, dv=dv, within=within, subject=subject, levels=levels)
    tidy = validate_long(data, dv=dv, within=within, subject=subject)
    transformed = apply_transform(tidy, dv, transform)
    design = prepare(transformed, dv=dv, within=within, subject=subject, levels=raw.levels)
    notes = list(design.notes)
    analysed = "" if transform == "none" else TRANSFORMS[transform].split(" (")[0]
    notes += zero_variance_notes(design, analysed=analysed)
    anova = rm_anova_of(design, correction=correction, alpha=alpha)
    if not anova.sphericity.defined:
        notes.append(
            f"Mauchly's test needs at least as many subjects as levels ({design.n} subjects, "
            f"{design.k} levels): reported as null"
        )
    post = posthoc_ttests_of(design)
    notes += posthoc_notes(post)
    fr = friedman_of(design)
    wil = wilcoxon_pairs_of(design)
    notes += nonparametric_notes(fr, wil)
    return RMReport(
        dv=dv,
        within=within,
        subject=subject,
        transform=transform,
        correction_requested=correction,
        levels=list(design.levels),
        n_subjects=design.n,
        dropped_subjects=list(design.dropped),
        descriptives=descriptives_of(raw),
        normality=normality_of(design),
        anova=anova,
        posthoc=post,
        friedman=fr,
        wilcoxon=wil,
        notes=notes,
    )


def report_dict(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    transform: str = "none",
    correction: str = "auto",
    levels: Sequence[str] | None = None,
    alpha: float = 0.05,
) -> dict:
    """:func:`rm_report` as a JSON-ready dict (``json.dumps(..., allow_nan=False)`` works on it)."""
    return rm_report(
        data,
        dv=dv,
        within=within,
        subject=subject,
        transform=transform,
        correction=correction,
        levels=levels,
        alpha=alpha,
    ).to_dict()


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _corr(c) -> dict:
    return {"eps": _num(c.eps), "df1": _num(c.df1), "df2": _num(c.df2), "p": _num(c.p)}
