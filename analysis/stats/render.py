"""Plain-text rendering of an :class:`analysis.stats.summary.RMReport`: aligned tables for a terminal."""

from __future__ import annotations

import math
from collections.abc import Sequence

from analysis.stats import apa
from analysis.stats.rm_anova import CORRECTION_NAMES
from analysis.stats.summary import RMReport

DASH = "—"


def table(headers: Sequence[str], rows: Sequence[Sequence[str]], *, left: int = 1, indent: str = "  ") -> str:
    """Aligned columns: the first ``left`` columns left-aligned, the others right-aligned."""
    cells = [list(headers)] + [list(r) for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(headers))]
    lines = []
    for row in cells:
        parts = [c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))]
        lines.append(indent + "  ".join(parts).rstrip())
    return "\n".join(lines)


def num(x: float | None, decimals: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    return f"{x:.{decimals}f}"


def pval(p: float | None) -> str:
    if p is None or math.isnan(p):
        return DASH
    return "<.001" if p < 0.001 else apa.fmt_unit(p, 3)


def render(rep: RMReport) -> str:
    """The whole report as text: the design, then each test's block, blank lines between them."""
    blocks = [
        _design(rep),
        _descriptives(rep),
        _normality(rep),
        _sphericity(rep),
        _anova(rep),
        _posthoc(rep),
        _nonparametric(rep),
    ]
    if rep.notes:
        blocks.append("\n".join(["Notes", *(f"  - {n}" for n in rep.notes)]))
    return "\n\n".join(blocks) + "\n"


def _design(rep: RMReport) -> str:
    dropped = f", {len(rep.dropped_subjects)} incomplete dropped" if rep.dropped_subjects else ""
    return "\n".join(
        [
            f"One-way repeated-measures ANOVA of {rep.dv!r} by {rep.within!r} (subjects: {rep.subject!r})",
            f"{rep.n_subjects} complete subjects{dropped}; levels in order: {', '.join(rep.levels)}",
            f"Transform: {rep.transform}. Descriptives: untransformed data; all tests: {rep.analysed}.",
        ]
    )


def _descriptives(rep: RMReport) -> str:
    rows = [
        [r.level, str(r.n), num(r.mean), num(r.sd), f"[{num(r.ci_lo)}, {num(r.ci_hi)}]"]
        for r in rep.descriptives.itertuples(index=False)
    ]
    return "Descriptives (untransformed)\n" + table(["level", "n", "mean", "sd", "95% CI"], rows)


def _normality(rep: RMReport) -> str:
    rows = [[r.level, str(r.n), num(r.W), pval(r.p)] for r in rep.normality.itertuples(index=False)]
    return f"Shapiro–Wilk ({rep.analysed})\n" + table(["level", "n", "W", "p"], rows)


def _sphericity(rep: RMReport) -> str:
    s = rep.anova.sphericity
    if s.defined:
        return f"Sphericity: {apa.apa_mauchly(s.W, s.chi2, s.dof, s.p)}"
    return "Sphericity: Mauchly's test undefined (fewer subjects than levels)"


ANOVA_LABELS = {"none": "none (sphericity assumed)", "gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}


def _anova(rep: RMReport) -> str:
    a = rep.anova
    rows = []
    for r in a.table().itertuples(index=False):
        corrected = r.correction != "none"
        rows.append(
            [
                ANOVA_LABELS[r.correction] + (" *" if r.chosen else ""),
                num(r.eps),
                f"{r.df1:.3f}" if corrected else f"{r.df1:.0f}",
                f"{r.df2:.3f}" if corrected else f"{r.df2:.0f}",
                num(r.F),
                pval(r.p),
            ]
        )
    reported = "uncorrected" if a.chosen == "none" else CORRECTION_NAMES[a.chosen]
    return "\n".join(
        [
            "ANOVA",
            table(["correction", "eps", "df1", "df2", "F", "p"], rows),
            f"  * reported: {reported} ({a.reason})",
            f"  partial eta² = {num(a.np2)}, generalised eta² = {num(a.ng2)}",
            f"  APA: {rep.apa}",
        ]
    )


def _posthoc(rep: RMReport) -> str:
    rows = [
        [r.a, r.b, num(r.mean_diff), num(r.t), str(r.df), pval(r.p_unc), pval(r.p_bonf), num(r.effect_size)]
        for r in rep.posthoc.itertuples(index=False)
    ]
    return "\n".join(
        [
            f"Post hoc on the {rep.analysed}: paired t-tests, Bonferroni ({len(rep.posthoc)} comparisons)",
            "  d_z = mean(a − b) / sd(a − b)",
            table(["a", "b", "mean diff", "t", "df", "p", "p (Bonf.)", "d_z"], rows, left=2),
        ]
    )


def _nonparametric(rep: RMReport) -> str:
    fr = rep.friedman
    if fr.defined:
        head = f"Friedman: {apa.apa_friedman(fr)}"
    else:
        head = "Friedman: undefined (every subject has the same value at every level)"
    rows = [
        [
            r.a,
            r.b,
            str(r.n_nonzero),
            DASH if math.isnan(r.W) else f"{r.W:g}",
            pval(r.p_unc),
            pval(r.p_bonf),
        ]
        for r in rep.wilcoxon.itertuples(index=False)
    ]
    return "\n".join(
        [
            head,
            f"Wilcoxon signed-rank pairs on the {rep.analysed}, Bonferroni",
            table(["a", "b", "n≠0", "W", "p", "p (Bonf.)"], rows, left=2),
        ]
    )
