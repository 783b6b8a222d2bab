"""The non-parametric companion: Friedman's test and Bonferroni-adjusted Wilcoxon signed-rank pairs.

Friedman's test ranks the values within each subject, so a monotone transform (arcsine, square
root) leaves it unchanged; the Wilcoxon test ranks the paired *differences*, which a transform does
change, so its results depend on the transform like the parametric tests do.

* Friedman: pingouin's χ² version with the tie correction (same as R ``friedman.test`` and
  ``scipy.stats.friedmanchisquare``): ``Q``, ``df = k − 1``, ``p``; plus Kendall's W = Q / (n (k − 1)).
* Wilcoxon pairs: ``scipy.stats.wilcoxon`` with its defaults (zero differences dropped,
  ``zero_method="wilcox"``; exact null distribution when possible, else the normal approximation
  without continuity correction); ``W`` is the smaller of the two signed-rank sums; two-sided p;
  Bonferroni over all k(k − 1)/2 pairs. Where scipy would run its permutation test (ties or zero
  differences, n ≤ 13), :func:`wilcoxon_p` gives the same p from the exact signed-rank distribution.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats

from analysis.stats.multiple import bonferroni, pairs
from analysis.stats.tables import Design, prepare, to_long


@dataclass(frozen=True)
class FriedmanResult:
    """Friedman's test: ``Q`` (χ² statistic), ``df``, ``p``, ``kendall_w``; ``defined`` is False (and
    the numbers NaN) when every subject has the same value at every level."""

    Q: float
    df: int
    p: float
    kendall_w: float
    defined: bool = True


def friedman(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, levels: Sequence[str] | None = None
) -> FriedmanResult:
    """Friedman's test of a tidy table (complete subjects only)."""
    return friedman_of(prepare(data, dv=dv, within=within, subject=subject, levels=levels))


def friedman_of(design: Design) -> FriedmanResult:
    """:func:`friedman` of a prepared design."""
    df = design.k - 1
    y = design.wide.to_numpy(dtype=float)
    if np.all(np.ptp(y, axis=1) == 0):
        return FriedmanResult(Q=math.nan, df=df, p=math.nan, kendall_w=math.nan, defined=False)
    long = to_long(design.wide, dv="y", within="level", subject="subject")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pg.friedman(data=long, dv="y", within="level", subject="subject", method="chisq")
    q, p, w = float(res["Q"].iloc[0]), float(res["p_unc"].iloc[0]), float(res["W"].iloc[0])
    return FriedmanResult(Q=q, df=df, p=p, kendall_w=w)


PERMUTATION_MAX_N = 13  # scipy.stats.wilcoxon's method="auto": an exact permutation test up to this n


def wilcoxon_p(x: np.ndarray, y: np.ndarray) -> float:
    """The two-sided p of ``scipy.stats.wilcoxon(x, y)`` with its defaults (zero differences dropped;
    NaN when every difference is 0). When scipy would run its permutation test (ties or zeros among the
    differences, n ≤ :data:`PERMUTATION_MAX_N`), the same p is computed from the exact distribution of the
    signed-rank sum T⁺ under the 2ᵐ equally likely signs of the m non-zero differences (a convolution of
    integer counts, the ranks doubled to integers): p = min(1, 2 · min(#{T⁺ ≤ t}, #{T⁺ ≥ t}) / 2ᵐ) — the
    counts scipy gets by enumerating the flips, in microseconds instead of seconds."""
    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    nonzero = np.abs(d[d != 0])
    if nonzero.size == 0:
        return math.nan
    zeros = d.size - nonzero.size
    ties = np.unique(nonzero).size < nonzero.size
    if d.size > PERMUTATION_MAX_N or not (ties or zeros):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return float(stats.wilcoxon(x, y).pvalue)
    ranks2 = np.rint(2 * stats.rankdata(nonzero)).astype(np.int64)  # average ranks are multiples of ½
    counts = np.ones(1, dtype=np.int64)
    for r in ranks2:  # the number of sign patterns giving each value of 2·T⁺
        counts = np.concatenate([counts, np.zeros(r, dtype=np.int64)]) + np.concatenate(
            [np.zeros(r, dtype=np.int64), counts])
    t2 = int(ranks2[d[d != 0] > 0].sum())
    total = float(2 ** nonzero.size)
    p = 2 * min(counts[: t2 + 1].sum() / total, counts[t2:].sum() / total)
    return float(min(1.0, max(0.0, p)))


WILCOXON_COLUMNS = ["a", "b", "n", "n_nonzero", "W", "p_unc", "p_bonf"]


def wilcoxon_pairs(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, levels: Sequence[str] | None = None
) -> pd.DataFrame:
    """Wilcoxon signed-rank test of every pair of levels (complete subjects only).

    Columns: ``a``, ``b``, ``n``, ``n_nonzero`` (pairs with a non-zero difference), ``W``, ``p_unc``,
    ``p_bonf``. A pair whose differences are all zero has no test (NaN).
    """
    return wilcoxon_pairs_of(prepare(data, dv=dv, within=within, subject=subject, levels=levels))


def wilcoxon_pairs_of(design: Design) -> pd.DataFrame:
    """:func:`wilcoxon_pairs` of a prepared design."""
    rows = []
    for a, b in pairs(design.levels):
        x, y = design.wide[a].to_numpy(dtype=float), design.wide[b].to_numpy(dtype=float)
        nonzero = int(np.count_nonzero(x - y))
        if nonzero == 0:
            w = p = math.nan
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                w = float(stats.wilcoxon(x, y, method="asymptotic").statistic)  # the same min(T⁺, T⁻)
            p = wilcoxon_p(x, y)  # scipy's p, without its seconds-long permutation test at n ≤ 13 with ties
        rows.append({"a": a, "b": b, "n": x.size, "n_nonzero": nonzero, "W": w, "p_unc": p})
    out = pd.DataFrame(rows)
    out["p_bonf"] = bonferroni(out["p_unc"].to_numpy())
    return out[WILCOXON_COLUMNS]


def nonparametric_notes(fr: FriedmanResult, table: pd.DataFrame) -> list[str]:
    """Messages for the undefined non-parametric tests."""
    notes = []
    if not fr.defined:
        notes.append("Friedman's test is undefined: every subject has the same value at every level")
    for row in table.itertuples(index=False):
        if row.n_nonzero == 0:
            notes.append(f"Wilcoxon {row.a} vs {row.b}: every paired difference is 0, no test (reported as null)")
    return notes
