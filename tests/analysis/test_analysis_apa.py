"""APA-style lines: number formatting rules and the paper's own results lines."""

from __future__ import annotations

import math

import pandas as pd

from analysis.stats.apa import apa_anova, apa_friedman, apa_mauchly, apa_ttest, apa_wilcoxon, fmt_df, fmt_p, fmt_unit
from analysis.stats.nonparametric import FriedmanResult
from analysis.stats.rm_anova import AnovaResult, Correction, Sphericity, rm_anova


def result(F, p, df1, df2, np2, chosen="none", gg=None):
    gg = gg or Correction(1.0, float(df1), float(df2), p)
    return AnovaResult(
        F=F,
        df1=df1,
        df2=df2,
        p=p,
        np2=np2,
        ng2=np2,
        gg=gg,
        hf=gg,
        chosen=chosen,
        reason="",
        sphericity=Sphericity(1.0, 0.0, 0, 1.0),
        ss_effect=1.0,
        ss_error=1.0,
        ss_subjects=1.0,
        n=10,
        k=4,
    )


def test_p_values():
    assert fmt_p(0.0102) == "p = .010"
    assert fmt_p(0.001) == "p = .001"
    assert fmt_p(0.000999) == "p < .001"
    assert fmt_p(1e-12) == "p < .001"
    assert fmt_p(0.05) == "p = .050"
    assert fmt_p(1.0) == "p = 1.000"
    assert fmt_p(math.nan) == "p = n/a"


def test_degrees_of_freedom_and_unit_numbers():
    assert fmt_df(1.0801, corrected=True) == "1.08"
    assert fmt_df(9.7219, corrected=True) == "9.72"
    assert fmt_df(27.0, corrected=False) == "27"
    assert fmt_unit(0.526) == ".53"
    assert fmt_unit(-0.2) == "-.20"
    assert fmt_unit(1.0) == "1.00"


def test_paper_section_vb_tiles_line():
    # Section V-B: F(1.080, 9.722) = 9.974, p = 0.010 (Greenhouse–Geisser, n = 10, k = 4: eps = 0.36)
    gg = Correction(eps=0.36, df1=1.080, df2=9.722, p=0.0101)
    res = result(F=9.974, p=0.0002, df1=3, df2=27, np2=0.526, chosen="gg", gg=gg)
    assert apa_anova(res) == "F(1.08, 9.72) = 9.97, p = .010, ηp² = .53"


def test_paper_section_va_lines_uncorrected():
    # Section V-A: F(3,27) = 8.143, p = 0.001 and F(3,27) = 51.989, p < 0.001
    assert apa_anova(result(F=8.143, p=0.0012, df1=3, df2=27, np2=0.4752)) == "F(3, 27) = 8.14, p = .001, ηp² = .48"
    assert apa_anova(result(F=51.989, p=1e-10, df1=3, df2=27, np2=0.8524)) == "F(3, 27) = 51.99, p < .001, ηp² = .85"


def test_bushtucker_line_from_the_computed_result():
    wide = pd.DataFrame(
        {
            "stick": [8, 9, 6, 5, 8, 7, 10, 12],
            "testicle": [7, 5, 2, 3, 4, 5, 2, 6],
            "eye": [1, 2, 3, 1, 5, 6, 7, 8],
            "witchetty": [6, 5, 8, 9, 8, 7, 2, 1],
        }
    )
    wide["c"] = range(8)
    res = rm_anova(wide.melt(id_vars="c", var_name="a", value_name="y"), dv="y", within="a", subject="c")
    # JASP: GG df 1.598537, 11.18976, p = 0.06258412, partial eta² 0.3514799
    assert apa_anova(res) == "F(1.60, 11.19) = 3.79, p = .063, ηp² = .35"


def test_other_lines():
    assert apa_ttest(4.775289502271928, 7, 0.012139697255323106, 1.6883197945927066) == (
        "t(7) = 4.78, p = .012 (Bonferroni), d_z = 1.69"
    )
    assert apa_friedman(FriedmanResult(Q=11.5263157894737, df=3, p=0.00919516, kendall_w=0.480263)) == (
        "χ²(3) = 11.53, p = .009, Kendall's W = .48"
    )
    assert apa_wilcoxon(0.0, 0.046875) == "W = 0, p = .047 (Bonferroni)"
    assert apa_wilcoxon(17.5, 1.0) == "W = 17.5, p = 1.000 (Bonferroni)"
    assert apa_mauchly(0.136248, 11.40598, 5, 0.0468458) == "Mauchly's W = .14, χ²(5) = 11.41, p = .047"
