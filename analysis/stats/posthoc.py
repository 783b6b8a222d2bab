"""Post hoc pairwise paired t-tests with Bonferroni adjustment, in the user's level order.

For the pair (a, b), with d = a − b per subject over the n complete subjects:
``t = mean(d) / (sd(d) / √n)``, ``df = n − 1``, two-sided ``p_unc``; ``p_bonf = min(1, m · p_unc)``
with m = k(k − 1)/2 comparisons. Effect size: Cohen's d_z = mean(d) / sd(d) (sd with ddof = 1),
the standardised mean of the paired differences (= t / √n; Lakens 2013, eq. 7), kind ``"cohen_dz"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd
from scipy import stats

from analysis.stats.multiple import bonferroni, pairs
from analysis.stats.tables import Design, prepare

EFFECT_SIZE_KIND = "cohen_dz"
EFFECT_SIZE_DEFINITION = "Cohen's d_z: mean of the paired differences (a − b) divided by their SD (ddof = 1)"

COLUMNS = ["a", "b", "n", "mean_diff", "t", "df", "p_unc", "p_bonf", "effect_size", "effect_size_kind"]


def posthoc_ttests(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, levels: Sequence[str] | None = None
) -> pd.DataFrame:
    """All pairwise paired t-tests of a tidy table (complete subjects only).

    Columns: ``a``, ``b``, ``n``, ``mean_diff`` (mean of a − b), ``t``, ``df``, ``p_unc``, ``p_bonf``,
    ``effect_size`` (Cohen's d_z), ``effect_size_kind`` (``"cohen_dz"``). A pair whose differences are
    all equal has no t-test: its ``t``, p-values and effect size are NaN (see :func:`posthoc_notes`).
    """
    return posthoc_ttests_of(prepare(data, dv=dv, within=within, subject=subject, levels=levels))


def posthoc_ttests_of(design: Design) -> pd.DataFrame:
    """:func:`posthoc_ttests` of a prepared design."""
    rows = []
    for a, b in pairs(design.levels):
        d = design.wide[a].to_numpy(dtype=float) - design.wide[b].to_numpy(dtype=float)
        n = d.size
        mean, sd = float(d.mean()), float(d.std(ddof=1))
        if (d == d[0]).all():  # not sd == 0: equal differences with an inexact mean leave rounding noise
            t = p = dz = math.nan
        else:
            res = stats.ttest_rel(design.wide[a].to_numpy(dtype=float), design.wide[b].to_numpy(dtype=float))
            t, p, dz = float(res.statistic), float(res.pvalue), mean / sd
        rows.append(
            {
                "a": a,
                "b": b,
                "n": n,
                "mean_diff": mean,
                "t": t,
                "df": n - 1,
                "p_unc": p,
                "effect_size": dz,
                "effect_size_kind": EFFECT_SIZE_KIND,
            }
        )
    out = pd.DataFrame(rows)
    out["p_bonf"] = bonferroni(out["p_unc"].to_numpy())
    return out[COLUMNS]


def posthoc_notes(table: pd.DataFrame) -> list[str]:
    """One message per pair without a t-test (all its paired differences equal)."""
    notes = []
    for row in table.itertuples(index=False):
        if math.isnan(row.t):
            notes.append(
                f"post hoc {row.a} vs {row.b}: every paired difference is {row.mean_diff:g}, so the t-test "
                f"and d_z are undefined (reported as null)"
            )
    return notes
