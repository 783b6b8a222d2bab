"""Descriptives, Shapiro–Wilk, post hoc t-tests, Friedman and Wilcoxon against independent references.

The Bushtucker data and its JASP results: see test_analysis_rm_anova.py (jasp-stats/jaspAnova,
tests/testthat/test-anovarepeatedmeasures.R, "Field - Chapter 8 results match"; older JASP versions'
"Fields Book - Chapter 8" test for the descriptives and the d column).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats

from analysis.stats.descriptives import descriptives, normality, zero_variance_notes
from analysis.stats.multiple import bonferroni
from analysis.stats.nonparametric import friedman, wilcoxon_pairs
from analysis.stats.posthoc import posthoc_notes, posthoc_ttests
from analysis.stats.tables import prepare

BUSHTUCKER = {
    "stick": [8, 9, 6, 5, 8, 7, 10, 12],
    "testicle": [7, 5, 2, 3, 4, 5, 2, 6],
    "eye": [1, 2, 3, 1, 5, 6, 7, 8],
    "witchetty": [6, 5, 8, 9, 8, 7, 2, 1],
}
KW = {"dv": "retch", "within": "animal", "subject": "celebrity"}


def bushtucker() -> pd.DataFrame:
    wide = pd.DataFrame(BUSHTUCKER)
    wide["celebrity"] = [f"C{i}" for i in range(1, 9)]
    return wide.melt(id_vars="celebrity", var_name="animal", value_name="retch")


def test_descriptives_match_jasp_and_the_t_table():
    d = descriptives(bushtucker(), **KW)
    assert d["level"].tolist() == ["stick", "testicle", "eye", "witchetty"]
    assert d["n"].tolist() == [8, 8, 8, 8]
    np.testing.assert_allclose(d["mean"], [8.125, 4.25, 4.125, 5.75])
    # JASP descriptives table: SD 2.232071, 1.832251, 2.748376, 2.915476
    np.testing.assert_allclose(d["sd"], [2.232071, 1.832251, 2.748376, 2.915476], atol=5e-7)
    # 95 % t-interval with t(.975, 7) = 2.364624 (printed t tables)
    half = 2.364624 * np.array([2.232071, 1.832251, 2.748376, 2.915476]) / math.sqrt(8)
    np.testing.assert_allclose(d["ci_lo"], d["mean"] - half, atol=2e-6)
    np.testing.assert_allclose(d["ci_hi"], d["mean"] + half, atol=2e-6)


def test_shapiro_per_level_and_zero_variance_message():
    ref = normality(bushtucker(), **KW)
    for row in ref.itertuples(index=False):
        w = stats.shapiro(BUSHTUCKER[row.level])
        assert (row.W, row.p) == pytest.approx((w.statistic, w.pvalue))
    flat = bushtucker()
    flat.loc[flat["animal"] == "eye", "retch"] = 5.0
    n = normality(flat, **KW)
    assert math.isnan(n.loc[n["level"] == "eye", "W"].item())
    design = prepare(flat, **KW)
    assert zero_variance_notes(design) == [
        "level 'eye' has zero variance: all 8 values of 'retch' are 5; Shapiro–Wilk is undefined for it "
        "(reported as null)"
    ]


# -- post hoc t-tests -------------------------------------------------------------------------------

# JASP post hoc table (se not pooled, Bonferroni): (a, b, mean difference, t, p_bonf)
JASP_POSTHOC = [
    ("stick", "testicle", 3.875, 4.77528950227193, 0.0121396972553231),
    ("stick", "eye", 4.0, 5.46504040851178, 0.00564485983507569),
    ("stick", "witchetty", 2.375, 1.32517191772833, 1.0),
    ("testicle", "eye", 0.125, 0.104015217053423, 1.0),
    ("testicle", "witchetty", -1.5, -1.12249721603218, 1.0),
    ("eye", "witchetty", -1.625, -0.891942561653215, 1.0),
]
# JASP (Fields Book - Chapter 8 test, older version) d column, = |t| / √8 (Cohen's d_z)
JASP_D = [
    1.68831979459271,
    1.93218356615859,
    0.468519024631843,
    0.0367749326625332,
    0.396862696659689,
    0.315349316886945,
]


def test_posthoc_matches_jasp_in_the_given_order():
    ph = posthoc_ttests(bushtucker(), **KW)
    assert list(ph.columns) == [
        "a",
        "b",
        "n",
        "mean_diff",
        "t",
        "df",
        "p_unc",
        "p_bonf",
        "effect_size",
        "effect_size_kind",
    ]
    for row, (a, b, md, t, pb), d in zip(ph.itertuples(index=False), JASP_POSTHOC, JASP_D, strict=True):
        assert (row.a, row.b, row.df) == (a, b, 7)
        assert row.mean_diff == pytest.approx(md)
        assert row.t == pytest.approx(t, rel=1e-10)
        assert row.p_bonf == pytest.approx(pb, rel=1e-8)
        assert abs(row.effect_size) == pytest.approx(d, rel=1e-10)
        assert math.copysign(1, row.effect_size) == math.copysign(1, t)
        assert row.effect_size_kind == "cohen_dz"


def test_posthoc_agrees_with_pingouin_despite_its_alphabetical_order():
    ours = posthoc_ttests(bushtucker(), **KW, levels=["witchetty", "eye", "testicle", "stick"])
    assert (ours["a"].iloc[0], ours["b"].iloc[0]) == ("witchetty", "eye")
    pgt = pg.pairwise_tests(data=bushtucker(), dv="retch", within="animal", subject="celebrity", padjust="bonf")
    for r in pgt.itertuples(index=False):
        mine = ours[((ours.a == r.A) & (ours.b == r.B)) | ((ours.a == r.B) & (ours.b == r.A))]
        sign = 1 if mine["a"].item() == r.A else -1
        assert mine["t"].item() == pytest.approx(sign * r.T, rel=1e-10)
        assert mine["p_unc"].item() == pytest.approx(r.p_unc, rel=1e-8)
        assert mine["p_bonf"].item() == pytest.approx(r.p_corr, rel=1e-8)


def test_bonferroni():
    np.testing.assert_allclose(bonferroni([0.01, 0.2, 0.5]), [0.03, 0.6, 1.0])


def test_posthoc_pair_with_constant_difference_is_null_with_a_note():
    df = bushtucker()
    eye = df["animal"] == "eye"
    df.loc[eye, "retch"] = df.loc[df["animal"] == "stick", "retch"].to_numpy() - 2.0
    ph = posthoc_ttests(df, **KW)
    row = ph[(ph.a == "stick") & (ph.b == "eye")]
    assert math.isnan(row["t"].item()) and math.isnan(row["p_bonf"].item())
    assert posthoc_notes(ph) == [
        "post hoc stick vs eye: every paired difference is 2, so the t-test and d_z are undefined (reported as null)"
    ]
    # the other pairs keep m = 6 comparisons
    other = ph[(ph.a == "stick") & (ph.b == "testicle")]
    assert other["p_bonf"].item() == pytest.approx(min(1.0, 6 * other["p_unc"].item()))


# -- Friedman and Wilcoxon --------------------------------------------------------------------------


def test_friedman_matches_jasp_and_scipy():
    fr = friedman(bushtucker(), **KW)
    # JASP: Q 11.5263157894737, df 3, Kendall's W 0.480263157894737, p 0.00919516147593829
    assert pytest.approx(11.5263157894737, rel=1e-10) == fr.Q
    assert fr.df == 3
    assert fr.kendall_w == pytest.approx(0.480263157894737, rel=1e-10)
    assert fr.p == pytest.approx(0.00919516147593829, rel=1e-8)
    sp = stats.friedmanchisquare(*BUSHTUCKER.values())
    assert (fr.Q, fr.p) == pytest.approx((sp.statistic, sp.pvalue), rel=1e-10)


def test_friedman_with_ties_matches_scipy():
    wide = pg.read_dataset("rm_anova_wide").dropna().round(0)  # rounding creates within-subject ties
    wide["s"] = range(len(wide))
    long = wide.melt(id_vars="s", var_name="t", value_name="y")
    fr = friedman(long, dv="y", within="t", subject="s")
    sp = stats.friedmanchisquare(*[wide[c] for c in ["Before", "1 week", "2 week", "3 week"]])
    assert (fr.Q, fr.p) == pytest.approx((sp.statistic, sp.pvalue), rel=1e-10)


def test_wilcoxon_pairs_exact_reference_and_bonferroni():
    w = wilcoxon_pairs(bushtucker(), **KW)
    first = w.iloc[0]
    assert (first.a, first.b, first.n_nonzero) == ("stick", "testicle", 8)
    # all 8 differences stick − testicle are positive: W = 0 and the exact two-sided p = 2 / 2⁸
    assert first.W == 0.0
    assert first.p_unc == pytest.approx(2 / 2**8, rel=1e-12)
    assert first.p_bonf == pytest.approx(6 * 2 / 2**8, rel=1e-12)


def test_friedman_is_invariant_under_the_transforms_but_wilcoxon_is_not():
    df = bushtucker()
    prop = df.assign(retch=df["retch"] / 13.0)
    ref_f, ref_w = friedman(prop, **KW), wilcoxon_pairs(prop, **KW)
    for transformed in (np.arcsin(np.sqrt(prop["retch"])), np.sqrt(prop["retch"])):
        t = prop.assign(retch=transformed)
        assert pytest.approx(ref_f.Q, rel=1e-12) == friedman(t, **KW).Q
    # signed ranks of the differences change: testicle − eye under arcsine (ranks of |d| reorder)
    arc = wilcoxon_pairs(prop.assign(retch=np.arcsin(np.sqrt(prop["retch"]))), **KW)
    assert arc["p_unc"].iloc[3] != pytest.approx(ref_w["p_unc"].iloc[3])
