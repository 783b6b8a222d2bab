"""The report's tests of :func:`analysis.stats.power.test_rows`, vectorised over many studies at once.

A batch is an array ``Y`` of shape (S, n, k): S studies of the same ``n`` complete subjects × ``k`` levels
(on the analysed scale, subjects in the order the report sees them). For each study the same rows as
:func:`~analysis.stats.power.test_rows` (:func:`row_labels`), with the same definitions:

* the one-way repeated-measures ANOVA of :func:`analysis.stats.rm_anova.rm_anova_of` with ``correction="auto"``:
  F = MS_effect / MS_error on (k − 1, (k − 1)(n − 1)) df; Mauchly's test (pingouin's / R's χ² approximation
  with its second-order term) on the covariance matrix M of orthonormal contrasts; ε_GG = tr(M)² / ((k − 1)
  tr(M²)) capped at 1; the Greenhouse–Geisser p when Mauchly's p < α or the test is undefined (n − 1 <
  k − 1, or a non-finite W, χ² or p), else the uncorrected p; effect: partial η²;
* Friedman's χ² with the tie correction (pingouin's Kendall's W formula, Q = n(k − 1)W); NaN when every
  subject has the same value at every level;
* the paired t-tests (:func:`scipy.stats.ttest_rel` along the subjects), Bonferroni over the k(k − 1)/2 pairs,
  NaN where the differences' SD is 0; effect: the mean difference a − b;
* with ``wilcoxon``: :func:`analysis.stats.nonparametric.wilcoxon_p` of every pair, Bonferroni.

Where the report raises (no variance at all, or a residual SS ≤ 10⁻¹² of the total) every row of the study is
NaN, as :func:`experiment.app.studies.study_tests` gives them. Studies too close to one of the report's
exact-zero decisions for the arithmetic here to be sure to take the same branch — every value equal, a
residual SS near the 10⁻¹² threshold, a pair whose differences are all equal but whose SD the report may
compute as a rounding residue — are flagged (:attr:`BatchTests.fallback`): the caller runs the report's own
functions on them.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from analysis.stats.multiple import pairs
from analysis.stats.nonparametric import wilcoxon_p

#: The report's threshold: the ANOVA is undefined when SS_error ≤ this × SS_total (rm_anova._sums_of_squares).
RESIDUAL_ZERO = 1e-12
#: Around that threshold (a factor either way) a study is left to the report's own functions.
RESIDUAL_MARGIN = 100.0


@dataclass(frozen=True)
class BatchTests:
    """``p`` and ``effect`` of shape (S, rows) in :func:`row_labels` order; ``fallback`` (S,): studies the
    caller must compute with the report's own functions (module docstring)."""

    p: np.ndarray
    effect: np.ndarray
    fallback: np.ndarray


def row_labels(levels: Sequence[str], wilcoxon: bool = False) -> list[tuple[str, str, str]]:
    """``(test, a, b)`` of each row, in :func:`analysis.stats.power.test_rows` order."""
    tests = ("ttest", "wilcoxon") if wilcoxon else ("ttest",)
    return [("anova", "", ""), ("friedman", "", "")] + [(t, a, b) for t in tests for a, b in pairs(levels)]


def batch_tests(y: np.ndarray, levels: Sequence[str], *, alpha: float = 0.05, wilcoxon: bool = False) -> BatchTests:
    """The report's tests of every study of ``y`` (S, n, k) (module docstring)."""
    y = np.ascontiguousarray(y, dtype=float)
    s, n, k = y.shape
    if k != len(levels) or n < 3 or k < 2:
        raise ValueError(f"a batch needs n ≥ 3 subjects and k = {len(levels)} ≥ 2 levels, got shape {y.shape}")
    anova_p, np2, undefined, unsure = rm_anova_batch(y, alpha)
    fr_p, fr_w = friedman_batch(y)
    t_p, diff, t_unsure = ttests_batch(y)
    p = [anova_p[:, None], fr_p[:, None], t_p]
    effect = [np2[:, None], fr_w[:, None], diff]
    if wilcoxon:
        p.append(wilcoxon_batch(y))
        effect.append(diff)
    p_all, effect_all = np.concatenate(p, axis=1), np.concatenate(effect, axis=1)
    p_all[undefined], effect_all[undefined] = np.nan, np.nan
    return BatchTests(p_all, effect_all, unsure | t_unsure)


def rm_anova_batch(y: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(reported p, partial η², undefined, unsure) of the rm-ANOVA of each study (module docstring)."""
    s, n, k = y.shape
    by_level = np.ascontiguousarray(y.transpose(0, 2, 1)).reshape(s, k * n)  # the report's to_numpy order
    grand = by_level.mean(axis=1)
    ss_total = ((by_level - grand[:, None]) ** 2).sum(axis=1)
    subj, level = y.mean(axis=2), y.mean(axis=1)
    resid = y - subj[:, :, None] - level[:, None, :] + grand[:, None, None]
    ss_error = (resid**2).sum(axis=(1, 2))
    ss_effect = n * ((level - grand[:, None]) ** 2).sum(axis=1)
    constant = np.ptp(by_level, axis=1) == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = ss_error / ss_total
        df1, df2 = k - 1, (k - 1) * (n - 1)
        f = (ss_effect / df1) / (ss_error / df2)
        np2 = ss_effect / (ss_effect + ss_error)
    undefined = (ss_total == 0) | (ratio <= RESIDUAL_ZERO)
    near = (ratio > RESIDUAL_ZERO / RESIDUAL_MARGIN) & (ratio < RESIDUAL_ZERO * RESIDUAL_MARGIN)
    unsure = (constant & (ss_total != 0)) | near  # all equal: the report's SS_total is 0 or a rounding residue
    p_none = stats.f.sf(f, df1, df2)
    if k == 2:
        return np.where(undefined, np.nan, p_none), np2, undefined, unsure
    eps, mauchly_p = _sphericity(y, level, alpha)
    p_gg = stats.f.sf(f, df1 * eps, df2 * eps)
    gg = ~np.isfinite(mauchly_p) | (mauchly_p < alpha)
    return np.where(undefined, np.nan, np.where(gg, p_gg, p_none)), np2, undefined, unsure


def _contrasts(k: int) -> np.ndarray:
    """(k, k − 1) orthonormal contrasts (pingouin's; ε and Mauchly's W do not depend on the basis)."""
    q, _ = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, :-1]]))
    return q[:, 1:]


def _sphericity(y: np.ndarray, level: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """(ε_GG, Mauchly's p — NaN where the report calls the test undefined) of each study, k ≥ 3."""
    s, n, k = y.shape
    d = k - 1
    centred = y - level[:, None, :]
    cov = np.einsum("sni,snj->sij", centred, centred) / (n - 1)
    c = _contrasts(k)
    m = c.T @ cov @ c
    tr = np.trace(m, axis1=1, axis2=2)
    tr2 = np.einsum("sij,sji->s", m, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        eps = np.minimum(tr**2 / (d * tr2), 1.0)
    if n - 1 < d:
        return eps, np.full(s, np.nan)
    sign, logdet = np.linalg.slogdet(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_w = np.where(sign > 0, logdet - d * np.log(tr / d), -np.inf)
        w = np.exp(log_w)
        df_resid = n - 1
        ddof = d * (d + 1) / 2 - 1
        f = 1 - (2 * d**2 + d + 2) / (6 * d * df_resid)
        w2 = (d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * k + 2) / (288 * (df_resid * d * f) ** 2)
        chi = -df_resid * f * log_w
        p1, p2 = stats.chi2.sf(chi, ddof), stats.chi2.sf(chi, ddof + 4)
        p = p1 + w2 * (p2 - p1)
    defined = np.isfinite(w) & np.isfinite(chi) & np.isfinite(p)
    return eps, np.where(defined, p, np.nan)


def friedman_batch(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p, Kendall's W) of Friedman's test of each study (pingouin's χ² version, tie-corrected)."""
    s, n, k = y.shape
    less = (y[:, :, None, :] < y[:, :, :, None]).sum(axis=3)
    equal = (y[:, :, None, :] == y[:, :, :, None]).sum(axis=3)
    ranks = less + (equal + 1) / 2.0  # average ranks within each subject
    ssbn = (ranks.sum(axis=1) ** 2).sum(axis=1)
    ties = (equal * equal - 1).sum(axis=(1, 2))  # Σ over tie groups of t(t² − 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (12 * ssbn - 3 * n**2 * k * (k + 1) ** 2) / (n**2 * k * (k - 1) * (k + 1) - n * ties)
        q = n * (k - 1) * w
    p = stats.chi2.sf(q, k - 1)
    undefined = np.all(np.ptp(y, axis=2) == 0, axis=1)
    return np.where(undefined, np.nan, p), np.where(undefined, np.nan, w)


def _differences(y: np.ndarray) -> np.ndarray:
    """(S, pairs, n): a − b of every pair of levels (contiguous along the subjects)."""
    k = y.shape[2]
    idx = list(pairs(range(k)))
    a, b = [i for i, _ in idx], [j for _, j in idx]
    return np.ascontiguousarray((y[:, :, a] - y[:, :, b]).transpose(0, 2, 1))


def ttests_batch(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Bonferroni p, mean difference, unsure) of every pair's paired t-test, (S, pairs)."""
    diffs = _differences(y)
    mean, sd = diffs.mean(axis=2), diffs.std(axis=2, ddof=1)
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore")
        p = stats.ttest_1samp(diffs, 0.0, axis=2).pvalue  # what ttest_rel(a, b) computes from a − b
    p = np.where(sd == 0.0, np.nan, p)
    unsure = ((np.ptp(diffs, axis=2) == 0) & (sd != 0.0)).any(axis=1)
    return np.minimum(p * p.shape[1], 1.0), mean, unsure


def wilcoxon_batch(y: np.ndarray) -> np.ndarray:
    """Bonferroni p of every pair's Wilcoxon signed-rank test, (S, pairs)."""
    k = y.shape[2]
    idx = list(pairs(range(k)))
    p = np.array([[wilcoxon_p(study[:, a], study[:, b]) for a, b in idx] for study in y], dtype=float)
    return np.minimum(p * len(idx), 1.0)
