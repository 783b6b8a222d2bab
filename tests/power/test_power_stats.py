"""analysis.stats.power against independent references: a G*Power figure, pingouin's documented example,
statsmodels, closed-form binomial bands and a seeded Monte-Carlo run of the report's own ANOVA."""

import math
import warnings

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from statsmodels.stats.power import TTestPower

from analysis.stats import power as pw
from analysis.stats.rm_anova import rm_anova_of
from analysis.stats.tables import prepare, to_long


def _effect(f: float, k: int, rho: float, eps: float = 1.0, n: int = 10) -> pw.ObservedEffect:
    """A population effect in G*Power's terms (f relative to one measurement's SD)."""
    eta = f * f / (1 + f * f)
    return pw.ObservedEffect(n=n, k=k, partial_eta_sq=math.nan, cohens_f=math.nan, eta_sq=eta, f_gpower=f,
                             mean_corr=rho, epsilon=eps)


def test_n_needed_matches_a_gpower_figure():
    # G*Power, ANOVA repeated measures within factors: f = .25, α = .05, 1 − β = .95, 3 measurements,
    # r = 0 among them → total sample size 84 (quoted at stats.stackexchange.com/posts/68754).
    eff = _effect(0.25, k=3, rho=0.0)
    assert pw.anova_n_for_power(eff, target=0.95) == 84
    assert pw.anova_power(eff, 83) < 0.95 <= pw.anova_power(eff, 84)


def _design(wide: pd.DataFrame):
    wide = wide.reset_index(drop=True)
    wide.index = [f"S{i}" for i in range(len(wide))]
    return prepare(to_long(wide, dv="y", within="level", subject="subject"), dv="y", within="level",
                   subject="subject", levels=list(wide.columns))


def test_observed_effect_reproduces_pingouins_documented_example():
    # pingouin.power_rm_anova's docstring: the rm_anova_wide data set, complete rows: n2 = 0.346,
    # eps = 0.694; with the mean correlation of successive measures, −0.1996, the power is 0.771.
    wide = pg.read_dataset("rm_anova_wide").dropna()
    eff = pw.observed_effect(_design(wide))
    assert (eff.n, eff.k) == (9, 4)
    assert eff.eta_sq == pytest.approx(0.346, abs=5e-4)
    assert eff.epsilon == pytest.approx(0.694, abs=5e-4)
    documented = pw.ObservedEffect(**{**eff.__dict__, "eta_sq": 0.346, "epsilon": 0.694, "mean_corr": -0.1996})
    assert pw.anova_power(documented, 9) == pytest.approx(0.771, abs=5e-4)
    # ρ here is the Fisher-z mean of *all* pairs (conditions have no order), computed by hand
    r = [wide.iloc[:, i].corr(wide.iloc[:, j]) for i in range(4) for j in range(i + 1, 4)]
    assert eff.mean_corr == pytest.approx(math.tanh(np.mean(np.arctanh(r))), abs=1e-12)


def _compound(rng, n: int, means: np.ndarray, rho: float) -> pd.DataFrame:
    k = means.size
    cov = np.full((k, k), rho) + (1 - rho) * np.eye(k)
    return pd.DataFrame(rng.multivariate_normal(means, cov, size=n), columns=[f"c{i}" for i in range(k)])


def _means(f: float, k: int) -> np.ndarray:
    m = np.linspace(-1, 1, k)
    return m / m.std() * f  # SD of the means (ddof 0) = f with unit SD of a measurement


def test_large_sample_recovers_the_convention_and_partial_eta_squared_differs_by_one_minus_rho():
    rng = np.random.default_rng(7)
    f, rho, k = 0.3, 0.6, 4
    eff = pw.observed_effect(_design(_compound(rng, 4000, _means(f, k), rho)))
    assert eff.f_gpower == pytest.approx(f, rel=0.05)
    assert eff.mean_corr == pytest.approx(rho, abs=0.02)
    assert eff.epsilon > 0.98
    # partial η² is relative to the residual variance σ²(1 − ρ) on (k − 1)(n − 1) df:
    # f_p² = η²p / (1 − η²p) → k/(k − 1) · f² / (1 − ρ), not f² / (1 − ρ) — so η²p is not G*Power's η²
    assert eff.cohens_f**2 == pytest.approx(k / (k - 1) * f * f / (1 - rho), rel=0.05)


def test_analytic_power_agrees_with_a_seeded_monte_carlo_of_the_reports_anova():
    rng = np.random.default_rng(20240615)
    f, rho, k, n, reps = 0.3, 0.5, 4, 10, 300
    means = _means(f, k)
    hits = sum(rm_anova_of(_design(_compound(rng, n, means, rho))).p < 0.05 for _ in range(reps))
    expected = pw.anova_power(_effect(f, k, rho), n)
    lo, hi = pw.proportion_band(hits, reps, confidence=0.99)
    assert 0.3 < expected < 0.8  # a check in the informative middle of the curve
    assert lo <= expected <= hi, (hits / reps, expected)


def test_pair_power_equals_statsmodels_where_it_is_defined_and_stays_finite_where_it_is_not():
    ap = pw.pair_alpha(0.05, 4)
    assert ap == pytest.approx(0.05 / 6)
    for n in (5, 10, 34, 100):
        for dz in (0.2, 0.5, -1.0, 2.2):
            ref = TTestPower().power(effect_size=abs(dz), nobs=n, alpha=ap)
            mine = pw.pair_power(dz, n, ap)
            assert math.isfinite(mine) and 0 <= mine <= 1
            if math.isfinite(ref):
                assert mine == pytest.approx(ref, abs=1e-12)
    assert pw.pair_power(2.2, 10, ap) > pw.pair_power(2.2, 9, ap)  # where statsmodels gives NaN
    assert pw.pair_power(0.0, 10, 0.05) == pytest.approx(0.05)
    # statsmodels' solve_power: d_z = 0.5, α = .05 two-sided, power .8 → 33.4, so 34 whole pairs
    assert pw.pair_n_for_power(0.5, 0.8, 0.05) == math.ceil(TTestPower().solve_power(0.5, alpha=0.05, power=0.8))


def test_binomial_bands_match_their_closed_forms():
    lo, hi = pw.proportion_band(0, 10, method="beta")  # Clopper–Pearson: upper = 1 − (α/2)^(1/n)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 10), abs=1e-12)
    x, n, z = 7, 20, 1.959963984540054
    p = x / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert pw.proportion_band(x, n) == pytest.approx((centre - half, centre + half), abs=1e-12)


def test_monte_carlo_power_counts_significant_and_undefined_studies():
    rows = pd.DataFrame({
        "scenario": "s", "metric": "m", "test": "anova", "a": "", "b": "",
        "n": [6] * 4 + [8] * 4,
        "p": [0.01, 0.2, float("nan"), 0.049, 0.001, 0.002, 0.003, 0.9],
    })
    out = pw.monte_carlo_power(rows, alpha=0.05).set_index("n")
    assert out.loc[6, ["studies", "significant", "undefined"]].tolist() == [4, 2, 1]
    assert out.loc[6, "power"] == 0.5 and out.loc[8, "power"] == 0.75
    assert out.loc[8, "lo"] < 0.75 < out.loc[8, "hi"]
    reach = pw.smallest_n_reaching(out.reset_index(), 0.7)
    assert reach["n"] == 8 and reach["n_sure"] is None


def test_no_effect_has_power_alpha_and_no_n():
    eff = _effect(0.0, 4, 0.5)
    assert pw.anova_power(eff, 20) == pytest.approx(0.05)
    assert pw.anova_n_for_power(eff) is None


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 10).flatmap(lambda n: st.tuples(st.lists(st.integers(0, 4), min_size=n, max_size=n),
                                                      st.lists(st.integers(0, 4), min_size=n, max_size=n))),
       st.sampled_from(["none", "sqrt"]))
def test_the_wilcoxon_p_is_scipys_exactly_with_ties_and_zeros(xy, transform):
    """Integer ratings (ties and zero differences everywhere): the convolution gives scipy's permutation p."""
    x, y = (np.asarray(v, dtype=float) for v in xy)
    if transform == "sqrt":
        x, y = np.sqrt(x), np.sqrt(y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = stats.wilcoxon(x, y).pvalue if np.any(x != y) else math.nan
    assert pw.wilcoxon_p(x, y) == pytest.approx(ref, rel=0, abs=0, nan_ok=True)


def test_the_wilcoxon_p_at_13_with_ties_and_beyond():
    rng = np.random.default_rng(5)
    x, y = rng.integers(0, 6, 13).astype(float), rng.integers(0, 6, 13).astype(float)
    assert pw.wilcoxon_p(x, y) == stats.wilcoxon(x, y).pvalue  # scipy's 2¹³ sign flips, seconds
    x, y = rng.normal(size=9), rng.normal(size=9)  # no ties: scipy's own exact distribution
    assert pw.wilcoxon_p(x, y) == stats.wilcoxon(x, y).pvalue
    x, y = rng.integers(0, 6, 20).astype(float), rng.integers(0, 6, 20).astype(float)  # n > 13: asymptotic
    assert pw.wilcoxon_p(x, y) == stats.wilcoxon(x, y).pvalue


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 13).flatmap(lambda n: st.lists(st.lists(st.integers(0, 4), min_size=3, max_size=3),
                                                     min_size=n, max_size=n)))
def test_the_reports_wilcoxon_pairs_are_scipys(rows):
    """The report's table (analysis.stats.nonparametric.wilcoxon_pairs_of, p through wilcoxon_p) holds scipy's
    statistic and p of every pair, ties and zero differences included."""
    from analysis.stats.nonparametric import wilcoxon_pairs_of

    wide = pd.DataFrame(np.sqrt(np.asarray(rows, dtype=float)), columns=["a", "b", "c"])
    table = wilcoxon_pairs_of(_design(wide))
    for r in table.itertuples(index=False):
        x, y = wide[r.a].to_numpy(), wide[r.b].to_numpy()
        if np.all(x == y):
            assert math.isnan(r.W) and math.isnan(r.p_unc)
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = stats.wilcoxon(x, y)
        assert (r.W, r.p_unc) == (ref.statistic, ref.pvalue)
