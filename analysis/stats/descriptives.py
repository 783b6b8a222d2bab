"""Per-level descriptive statistics and Shapiro–Wilk tests of a one-way repeated-measures design.

Both take a tidy table (or an already prepared :class:`analysis.stats.tables.Design`) and use the complete
subjects only, the same subjects the tests use.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from analysis.stats.tables import Design, prepare


def descriptives(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    levels: Sequence[str] | None = None,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """n, mean, SD and t-interval of the mean for each level (complete subjects only).

    Columns: ``level``, ``n``, ``mean``, ``sd`` (sample SD, ddof = 1), ``se`` (= sd / √n),
    ``ci_lo``, ``ci_hi`` (mean ∓ t_{(1+confidence)/2, n−1} · se). One row per level, in level order.
    """
    design = prepare(data, dv=dv, within=within, subject=subject, levels=levels)
    return descriptives_of(design, confidence=confidence)


def descriptives_of(design: Design, *, confidence: float = 0.95) -> pd.DataFrame:
    """:func:`descriptives` of a prepared design."""
    rows = []
    for level in design.levels:
        x = design.wide[level].to_numpy(dtype=float)
        n = x.size
        mean = float(x.mean())
        sd = float(x.std(ddof=1))
        se = sd / np.sqrt(n)
        half = float(stats.t.ppf((1 + confidence) / 2, n - 1)) * se
        rows.append(
            {
                "level": level,
                "n": n,
                "mean": mean,
                "sd": sd,
                "se": se,
                "ci_lo": mean - half,
                "ci_hi": mean + half,
            }
        )
    return pd.DataFrame(rows, columns=["level", "n", "mean", "sd", "se", "ci_lo", "ci_hi"])


def normality(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, levels: Sequence[str] | None = None
) -> pd.DataFrame:
    """Shapiro–Wilk test of each level (complete subjects only).

    Columns: ``level``, ``n``, ``W``, ``p``. A level whose values are all equal has no defined test:
    its ``W`` and ``p`` are NaN (see :func:`zero_variance_notes` for the message).
    """
    return normality_of(prepare(data, dv=dv, within=within, subject=subject, levels=levels))


def normality_of(design: Design) -> pd.DataFrame:
    """:func:`normality` of a prepared design."""
    rows = []
    for level in design.levels:
        x = design.wide[level].to_numpy(dtype=float)
        if np.ptp(x) == 0:
            w = p = np.nan
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = stats.shapiro(x)
            w, p = float(res.statistic), float(res.pvalue)
        rows.append({"level": level, "n": x.size, "W": w, "p": p})
    return pd.DataFrame(rows, columns=["level", "n", "W", "p"])


def zero_variance_notes(design: Design, *, analysed: str = "") -> list[str]:
    """One message per level whose values are all equal (its SD is 0)."""
    notes = []
    for level in design.levels:
        x = design.wide[level].to_numpy(dtype=float)
        if np.ptp(x) == 0:
            what = f" {analysed}" if analysed else ""
            notes.append(
                f"level {level!r} has zero variance: all {x.size}{what} values of {design.dv!r} are "
                f"{x[0]:g}; Shapiro–Wilk is undefined for it (reported as null)"
            )
    return notes
