"""APA-style result lines: ``F(1.08, 9.72) = 9.97, p = .010, ηp² = .53``.

Rules: statistics with 2 decimals; p with 3 decimals and no leading zero, ``p < .001`` below .001;
quantities bounded by 1 (η², ε, d_z is not) without the leading zero; degrees of freedom as integers
when uncorrected and with 2 decimals when sphericity-corrected.
"""

from __future__ import annotations

import math

from analysis.stats.nonparametric import FriedmanResult
from analysis.stats.rm_anova import AnovaResult

MISSING = "n/a"


def fmt_p(p: float) -> str:
    """``"p = .010"``, ``"p < .001"``, ``"p = 1.000"``; ``"p = n/a"`` for NaN."""
    if p is None or math.isnan(p):
        return f"p = {MISSING}"
    if p < 0.001:
        return "p < .001"
    return "p = " + _no_leading_zero(f"{p:.3f}")


def fmt_df(df: float, corrected: bool) -> str:
    """Degrees of freedom: ``"3"`` uncorrected, ``"1.08"`` corrected."""
    return f"{df:.2f}" if corrected else f"{round(df):d}"


def fmt_unit(x: float, decimals: int = 2) -> str:
    """A number bounded by 1 in absolute value, without the leading zero: ``.53``, ``-.20``, ``1.00``."""
    if x is None or math.isnan(x):
        return MISSING
    return _no_leading_zero(f"{x:.{decimals}f}")


def fmt_stat(x: float, decimals: int = 2) -> str:
    """A test statistic with ``decimals`` decimals (``n/a`` for NaN)."""
    if x is None or math.isnan(x):
        return MISSING
    return f"{x:.{decimals}f}"


def apa_anova(res: AnovaResult) -> str:
    """The line of the ANOVA with the chosen correction: ``F(df1, df2) = F, p = …, ηp² = …``."""
    rep = res.reported
    corrected = res.chosen != "none"
    return (
        f"F({fmt_df(rep.df1, corrected)}, {fmt_df(rep.df2, corrected)}) = {fmt_stat(res.F)}, "
        f"{fmt_p(rep.p)}, ηp² = {fmt_unit(res.np2)}"
    )


def apa_ttest(t: float, df: int, p_bonf: float, dz: float) -> str:
    """A post hoc line: ``t(9) = 3.21, p = .032 (Bonferroni), d_z = 1.02``."""
    return f"t({df:d}) = {fmt_stat(t)}, {fmt_p(p_bonf)} (Bonferroni), d_z = {fmt_stat(dz)}"


def apa_friedman(fr: FriedmanResult) -> str:
    """``χ²(3) = 11.53, p = .009, W = .48`` (W: Kendall's coefficient of concordance)."""
    return f"χ²({fr.df:d}) = {fmt_stat(fr.Q)}, {fmt_p(fr.p)}, Kendall's W = {fmt_unit(fr.kendall_w)}"


def apa_wilcoxon(w: float, p_bonf: float) -> str:
    """``W = 0, p = .047 (Bonferroni)``."""
    stat = MISSING if w is None or math.isnan(w) else f"{w:g}"
    return f"W = {stat}, {fmt_p(p_bonf)} (Bonferroni)"


def apa_mauchly(W: float, chi2: float, dof: int, p: float) -> str:
    """``Mauchly's W = .14, χ²(5) = 11.41, p = .047``."""
    return f"Mauchly's W = {fmt_unit(W)}, χ²({dof:d}) = {fmt_stat(chi2)}, {fmt_p(p)}"


def _no_leading_zero(text: str) -> str:
    if text.startswith("0."):
        return text[1:]
    if text.startswith("-0."):
        return "-" + text[2:]
    return text
