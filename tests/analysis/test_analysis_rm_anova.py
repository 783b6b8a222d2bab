"""Repeated-measures ANOVA, Mauchly's test and the GG / HF corrections against published references.

References
----------
* Bushtucker data (Field, *Discovering Statistics Using SPSS*, 3rd ed., ch. 13; *Discovering Statistics
  Using R*, 2012, ch. 13: 8 celebrities × 4 animals eaten, time to retch in seconds). The expected
  numbers are JASP's, copied from the unit tests of JASP's repeated-measures ANOVA
  (github.com/jasp-stats/jaspAnova, tests/testthat/test-anovarepeatedmeasures.R, "Field - Chapter 8
  results match"); R's ``ez::ezANOVA`` prints the same (GGe 0.5328456, p[GG] 0.06258412,
  HFe 0.6657636, p[HF] 0.04833061, Mauchly W 0.136248, p 0.04684581).
* pingouin's shipped data sets with the values pingouin's own tests check against JAMOVI and R ez
  (github.com/raphaelvallat/pingouin, tests/test_parametric.py and tests/test_distribution.py).
* statsmodels ``AnovaRM`` (an independent implementation of the uncorrected F test).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from analysis.errors import AnalysisError
from analysis.stats.rm_anova import choose_correction, hf_epsilon, rm_anova, sphericity
from analysis.stats.tables import PAPER_LEVELS

BUSHTUCKER = {
    "stick": [8, 9, 6, 5, 8, 7, 10, 12],
    "testicle": [7, 5, 2, 3, 4, 5, 2, 6],
    "eye": [1, 2, 3, 1, 5, 6, 7, 8],
    "witchetty": [6, 5, 8, 9, 8, 7, 2, 1],
}


def bushtucker() -> pd.DataFrame:
    wide = pd.DataFrame(BUSHTUCKER)
    wide["celebrity"] = [f"C{i}" for i in range(1, 9)]
    return wide.melt(id_vars="celebrity", var_name="animal", value_name="retch")


def bush_anova(**kw):
    return rm_anova(bushtucker(), dv="retch", within="animal", subject="celebrity", **kw)


# -- Bushtucker vs JASP ------------------------------------------------------------------------------


def test_bushtucker_uncorrected_anova_matches_jasp():
    res = bush_anova()
    assert (res.df1, res.df2) == (3, 21)
    assert pytest.approx(3.79380603096984, rel=1e-10) == res.F
    assert res.p == pytest.approx(0.0255702968630395, rel=1e-8)
    assert res.ss_effect == pytest.approx(83.125)
    assert res.ss_error == pytest.approx(153.375)
    # JASP effect-size table: eta² = partial eta² = 0.351479915433403, general eta² = 0.327424913835549
    assert res.np2 == pytest.approx(0.351479915433403, rel=1e-10)
    assert res.ng2 == pytest.approx(0.327424913835549, rel=1e-10)


def test_bushtucker_mauchly_matches_jasp():
    s = sphericity(bushtucker(), dv="retch", within="animal", subject="celebrity")
    assert s.defined
    assert pytest.approx(0.136248029372535, rel=1e-9) == s.W
    assert s.chi2 == pytest.approx(11.4059814340564, rel=1e-9)
    assert s.dof == 5
    assert s.p == pytest.approx(0.0468458123067897, rel=1e-8)


def test_bushtucker_greenhouse_geisser_matches_jasp():
    gg = bush_anova().gg
    assert gg.eps == pytest.approx(0.532845552798473, rel=1e-10)
    assert gg.df1 == pytest.approx(1.59853665839542, rel=1e-10)
    assert gg.df2 == pytest.approx(11.1897566087679, rel=1e-10)
    assert gg.p == pytest.approx(0.0625841206869634, rel=1e-8)


def test_bushtucker_huynh_feldt_matches_jasp():
    hf = bush_anova().hf
    assert hf.eps == pytest.approx(0.66576361409737, rel=1e-10)
    assert hf.df1 == pytest.approx(1.99729084229211, rel=1e-10)
    assert hf.df2 == pytest.approx(13.9810358960448, rel=1e-10)
    assert hf.p == pytest.approx(0.0483306135519432, rel=1e-8)


def test_decision_rule_picks_gg_when_mauchly_rejects():
    res = bush_anova()  # Mauchly p = .047 < .05
    assert res.chosen == "gg"
    assert res.reason == "Mauchly's test rejects sphericity, p = 0.047 < 0.05"
    assert res.reported == res.gg
    assert bush_anova(alpha=0.01).chosen == "none"  # p = .047 ≥ .01
    for forced in ("none", "gg", "hf"):
        r = bush_anova(correction=forced)
        assert (r.chosen, r.reason) == (forced, "requested")
    assert bush_anova(correction="hf").reported == bush_anova().hf
    none = bush_anova(correction="none").reported
    assert (none.eps, none.df1, none.df2, none.p) == (1.0, 3.0, 21.0, bush_anova().p)


def test_unknown_correction_is_an_error():
    with pytest.raises(AnalysisError) as exc:
        bush_anova(correction="greenhouse")
    assert str(exc.value) == "unknown correction 'greenhouse'; choose one of: auto, none, gg, hf"


def test_level_order_changes_nothing_numeric():
    ref = bush_anova()
    for order in (["witchetty", "eye", "testicle", "stick"], ["eye", "stick", "witchetty", "testicle"]):
        r = bush_anova(levels=order)
        assert pytest.approx(ref.F, rel=1e-12) == r.F
        assert r.gg.eps == pytest.approx(ref.gg.eps, rel=1e-12)
        assert r.hf.eps == pytest.approx(ref.hf.eps, rel=1e-12)
        assert pytest.approx(ref.sphericity.W, rel=1e-10) == r.sphericity.W


# -- statsmodels AnovaRM (independent F) ----------------------------------------------------------------


def simulated_study(seed: int = 7, n: int = 10) -> pd.DataFrame:
    """Normalised completion times in (0, 1), 10 participants × the paper's 4 conditions, shuffled rows."""
    rng = np.random.default_rng(seed)
    effect = {"N": 0.0, "CG-N": -0.03, "CG-V": -0.08, "CG-H": -0.10}
    rows = []
    for i in range(n):
        base = rng.normal(0.6, 0.08)
        for cond, e in effect.items():
            rows.append((f"P{i + 1:02d}", cond, float(np.clip(base + e + rng.normal(0, 0.05 + 0.02 * i), 0.05, 0.95))))
    df = pd.DataFrame(rows, columns=["participant", "condition", "time_norm"])
    return df.sample(frac=1.0, random_state=seed).reset_index(drop=True)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_f_matches_statsmodels_anovarm(seed):
    df = simulated_study(seed)
    res = rm_anova(df, dv="time_norm", within="condition", subject="participant")
    sm = AnovaRM(df, "time_norm", "participant", within=["condition"]).fit().anova_table
    assert pytest.approx(float(sm["F Value"].iloc[0]), rel=1e-10) == res.F
    assert (res.df1, res.df2) == (int(sm["Num DF"].iloc[0]), int(sm["Den DF"].iloc[0]))
    assert res.p == pytest.approx(float(sm["Pr > F"].iloc[0]), rel=1e-8)


def test_paper_levels_get_the_paper_order_not_alphabetical():
    df = simulated_study(4)
    assert sorted(df["condition"].unique()) != list(PAPER_LEVELS)  # alphabetical would differ
    from analysis.stats.tables import prepare

    design = prepare(df, dv="time_norm", within="condition", subject="participant")
    assert design.levels == ["N", "CG-N", "CG-V", "CG-H"]


# -- pingouin data sets, values checked by pingouin against JAMOVI / R ez ---------------------------------


def test_rm_anova_wide_matches_jamovi_with_listwise_deletion():
    wide = pg.read_dataset("rm_anova_wide")  # 12 subjects, 3 with a missing value
    wide["subject"] = [f"S{i}" for i in range(len(wide))]
    long = wide.melt(id_vars="subject", var_name="time", value_name="score")
    res = rm_anova(long, dv="score", within="time", subject="subject")
    assert (res.n, res.df1, res.df2) == (9, 3, 24)
    assert round(res.F, 5) == 5.20065
    assert round(res.p, 5) == 0.00656
    assert round(res.ng2, 5) == 0.34639
    assert round(res.np2, 5) == 0.39397
    assert round(res.gg.eps, 5) == 0.69433
    assert round(res.gg.p, 5) == 0.01670
    assert round(res.sphericity.W, 5) == 0.30678


def test_mixed_anova_time_factor_matches_jamovi():
    df = pg.read_dataset("mixed_anova")  # the within factor Time of 60 subjects (groups ignored)
    res = rm_anova(df, dv="Scores", within="Time", subject="Subject")
    assert round(res.F, 5) == 3.91280
    assert round(res.p, 5) == 0.02263
    assert round(res.ng2, 5) == 0.03998
    assert round(res.np2, 5) == 0.06219
    # R ez::ezANOVA: GGe 0.9987509, HFe 1 (capped), Mauchly W .999, p .964
    assert res.gg.eps == pytest.approx(0.9987509, abs=1e-7)
    assert res.hf.eps == 1.0
    assert round(res.sphericity.W, 3) == 0.999
    assert round(res.sphericity.p, 3) == 0.964
    assert res.chosen == "none"


def test_rm_anova2_metric_main_effect_matches_ez():
    data = pg.read_dataset("rm_anova2")
    metric = data.groupby(["Subject", "Metric"], as_index=False)["Performance"].mean()
    res = rm_anova(metric, dv="Performance", within="Metric", subject="Subject")
    # R ez (pingouin tests): GGe 0.9691030, HFe 1; Mauchly W 0.968, dof 2, p 0.8784418; JAMOVI F 26.95919
    assert round(res.F, 5) == 26.95919
    assert res.gg.eps == pytest.approx(0.9691030, abs=1e-7)
    assert res.hf.eps == 1.0
    assert round(res.sphericity.W, 3) == 0.968
    assert res.sphericity.dof == 2
    assert res.sphericity.p == pytest.approx(0.8784418, abs=1e-7)


# -- Huynh–Feldt formula -------------------------------------------------------------------------------


def test_hf_epsilon_formula_and_guards():
    # JASP / ez on the Bushtucker data: GG 0.532845552798473 → HF 0.66576361409737 (n = 8, k = 4)
    assert hf_epsilon(0.532845552798473, 8, 4) == pytest.approx(0.66576361409737, rel=1e-10)
    assert hf_epsilon(0.9987509, 60, 3) == 1.0  # capped at 1
    assert hf_epsilon(0.7, 10, 2) == 1.0  # 2 levels
    # n = 3, k = 4, GG = 0.9: denominator 3 (2 − 2.7) < 0 → 1, never a negative epsilon
    assert hf_epsilon(0.9, 3, 4) == 1.0


# -- two levels, degenerate designs ----------------------------------------------------------------------


def test_two_levels_sphericity_is_trivial_and_f_is_t_squared():
    df = bushtucker()
    two = df[df["animal"].isin(["stick", "eye"])]
    res = rm_anova(two, dv="retch", within="animal", subject="celebrity")
    s = res.sphericity
    assert (s.W, s.chi2, s.dof, s.p, s.defined) == (1.0, 0.0, 0, 1.0, True)
    assert (res.gg.eps, res.hf.eps) == (1.0, 1.0)
    assert res.chosen == "none"
    assert res.reason == "2 levels: sphericity holds trivially"
    t = stats.ttest_rel(BUSHTUCKER["stick"], BUSHTUCKER["eye"])
    assert pytest.approx(t.statistic**2, rel=1e-10) == res.F
    assert res.p == pytest.approx(t.pvalue, rel=1e-8)


def test_mauchly_undefined_with_fewer_subjects_than_levels_chooses_gg():
    df = bushtucker()
    few = df[df["celebrity"].isin(["C1", "C2", "C3"])]  # 3 subjects, 4 levels
    res = rm_anova(few, dv="retch", within="animal", subject="celebrity")
    assert not res.sphericity.defined
    assert np.isnan(res.sphericity.W)
    assert res.chosen == "gg"
    assert res.reason == "Mauchly's test is undefined with fewer subjects than levels; Greenhouse–Geisser to be safe"
    assert choose_correction(res.sphericity, k=4, requested="auto")[0] == "gg"


def test_zero_residual_variance_is_a_clear_error():
    # every subject = its own offset + the same level effect: SS_error = 0
    df = pd.DataFrame(
        [(f"S{s}", lvl, s + eff) for s in range(5) for lvl, eff in (("a", 0.0), ("b", 1.0), ("c", 3.0))],
        columns=["s", "level", "y"],
    )
    with pytest.raises(AnalysisError) as exc:
        rm_anova(df, dv="y", within="level", subject="s")
    assert str(exc.value) == (
        "the ANOVA of 'y' is undefined: the residual (subject × level) variance is zero, every subject shows "
        "exactly the same differences between the levels"
    )


def test_all_values_equal_is_a_clear_error():
    df = pd.DataFrame([(f"S{s}", lvl, 4.0) for s in range(4) for lvl in "abc"], columns=["s", "level", "y"])
    with pytest.raises(AnalysisError) as exc:
        rm_anova(df, dv="y", within="level", subject="s")
    assert str(exc.value) == "all 12 values of 'y' are equal (4): there is no variance to test"
