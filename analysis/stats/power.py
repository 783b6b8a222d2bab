"""Statistical power of the report's tests: analytic (from observed effect sizes) and Monte-Carlo.

**Analytic, one-way repeated-measures ANOVA** (:func:`observed_effect`, :func:`anova_power`,
:func:`anova_n_for_power`), through :func:`pingouin.power_rm_anova` (tested by its authors against
G*Power and R's pwr). From a tidy table of one scenario × metric, on the scale the report tests
(after its transform), the complete participants only:

* partial η² = SS_effect / (SS_effect + SS_error) and Cohen's f = √(η²_p / (1 − η²_p)) — the effect
  relative to the residual (participant × condition) variance, as the report prints it;
* η² = SS_effect / (SS_effect + SS_subjects + SS_error) (the generalised η² of a one-way within design)
  and f_G = √(η² / (1 − η²)): the effect relative to the total variance of one measurement, which is the
  effect size G*Power and pingouin mean (their non-centrality is λ = f_G² · N · k · ε / (1 − ρ));
* ρ, the mean correlation among the repeated measures: Pearson r of every pair of conditions, averaged
  through Fisher's z (all pairs: conditions have no natural order);
* ε, the Greenhouse–Geisser epsilon (1 with two conditions).

pingouin is given (η², k, N, ρ, ε). Passing the *partial* η² instead would be a common mistake: η²_p is
relative to the residual variance σ²(1 − ρ) on (k − 1)(N − 1) df, so η²_p / (1 − η²_p) ≈ k/(k − 1) · f_G² /
(1 − ρ) — with ρ it counts the correlation twice, and even without ρ it overstates λ by k/(k − 1). The
assumptions of the analytic numbers (:data:`ANALYTIC_ASSUMPTIONS`): the observed effect is the true one
(a plug-in — observed effects of a small pilot are biased upwards and noisy, so the N needed is optimistic
and uncertain); normal residuals; the uncorrected F test with df scaled by ε; equal correlations.

**Analytic, post hoc pairs** (:func:`pair_power`, :func:`pair_n_for_power`): a two-sided paired t-test at
the Bonferroni level α / m (m = k(k − 1)/2 pairs), effect Cohen's d_z, from the non-central t
distribution (as :class:`statsmodels.stats.power.TTestPower`, without its NaN far in the tail).

**Monte-Carlo** (:func:`monte_carlo_power`): from a table of simulated studies (one row per study × test
with its p-value), power = the fraction of studies with p < α — a test that could not be computed in a
study (e.g. no variance) counts as not significant — with a binomial confidence band (Wilson by default,
or Clopper–Pearson ``"beta"``; :func:`statsmodels.stats.proportion.proportion_confint`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from analysis.stats.multiple import bonferroni, pairs
from analysis.stats.nonparametric import friedman_of, wilcoxon_p
from analysis.stats.posthoc import posthoc_ttests_of
from analysis.stats.rm_anova import rm_anova_of
from analysis.stats.tables import Design, prepare, validate_long
from analysis.stats.transforms import apply_transform

ANALYTIC_ASSUMPTIONS = (
    "the observed effect sizes are taken as the true ones (plug-in): from a small pilot they are biased "
    "upwards and uncertain, so the N needed is optimistic",
    "normal residuals, equal correlations among the conditions (ρ, the Fisher-z mean of all pairs), the F "
    "test's degrees of freedom scaled by the Greenhouse–Geisser ε observed",
    "the ANOVA's effect size is η² = SS_effect/(SS_effect + SS_subjects + SS_error) with ρ "
    "(pingouin/G*Power convention, λ = f²·N·k·ε/(1 − ρ)); partial η² and Cohen's f are reported beside it",
    "post hoc pairs: two-sided paired t-tests at the Bonferroni level α/m, effect Cohen's d_z",
    "a participant is complete (every condition) or left out, as in the report",
)
MONTE_CARLO_ASSUMPTIONS = (
    "power = share of simulated studies with p < α; a test undefined in a study counts as not significant",
    "the band is a binomial confidence interval of that share (Monte-Carlo error only, not model error)",
    "studies are drawn from a finite pool of simulated participants without replacement within a study: "
    "with a study size near the pool size the studies overlap and the spread is underestimated",
)


@dataclass(frozen=True)
class ObservedEffect:
    """The effect sizes of one metric's ANOVA (module docstring): ``n`` complete participants, ``k`` levels."""

    n: int
    k: int
    partial_eta_sq: float
    cohens_f: float
    eta_sq: float
    f_gpower: float
    mean_corr: float
    epsilon: float

    def as_dict(self) -> dict:
        return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in asdict(self).items()}


def f_from_eta_sq(eta_sq: float) -> float:
    """Cohen's f = √(η² / (1 − η²))."""
    return math.sqrt(eta_sq / (1.0 - eta_sq)) if eta_sq < 1.0 else math.inf


def mean_correlation(wide: np.ndarray) -> float:
    """Fisher-z mean of the Pearson r of every pair of columns (subjects × levels); NaN if undefined."""
    y = np.asarray(wide, dtype=float)
    if y.shape[0] < 3 or y.shape[1] < 2:
        return math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.corrcoef(y, rowvar=False)[np.triu_indices(y.shape[1], 1)]
        r = np.clip(r[np.isfinite(r)], -0.999999, 0.999999)
    return float(np.tanh(np.arctanh(r).mean())) if r.size else math.nan


def analysed_design(data: pd.DataFrame, *, dv: str, within: str, subject: str, transform: str = "none",
                    levels: Sequence[str] | None = None) -> Design:
    """The complete-case design on the analysed (transformed) scale, exactly as the report's tests see it
    (the level order of the untransformed data unless ``levels`` are given)."""
    if levels is None:
        levels = prepare(data, dv=dv, within=within, subject=subject).levels
    tidy = apply_transform(validate_long(data, dv=dv, within=within, subject=subject), dv, transform)
    return prepare(tidy, dv=dv, within=within, subject=subject, levels=levels)


TEST_COLUMNS = ["test", "a", "b", "p", "effect"]


def test_rows(design: Design, *, alpha: float = 0.05, wilcoxon: bool = True) -> list[list]:
    """The p-values of the report's tests on one prepared design (analysed scale): the functions and
    arguments of :func:`analysis.stats.summary.rm_report` — the rm-ANOVA with the automatic sphericity
    correction (its reported p), Friedman, the Bonferroni-adjusted paired t-tests and (``wilcoxon``)
    Wilcoxon pairs — without the descriptives and normality tests, which decide nothing. Rows
    :data:`TEST_COLUMNS`; ``effect``: partial η², Kendall's W, the mean difference a − b.

    ``wilcoxon=False`` leaves the Wilcoxon pairs out. Their p are :func:`wilcoxon_p`: scipy's, but with ties
    or zero differences and n ≤ 13 — where scipy runs a permutation test over all 2ⁿ sign flips, up to
    seconds per pair — the same exact p from the signed-rank sum's null distribution."""
    a = rm_anova_of(design, correction="auto", alpha=alpha)
    fr = friedman_of(design)
    post = posthoc_ttests_of(design)
    rows = [["anova", "", "", float(a.reported.p), float(a.np2)],
            ["friedman", "", "", float(fr.p), float(fr.kendall_w)]]
    rows += [["ttest", r.a, r.b, float(r.p_bonf), float(r.mean_diff)] for r in post.itertuples(index=False)]
    if wilcoxon:
        diffs = {(r.a, r.b): float(r.mean_diff) for r in post.itertuples(index=False)}
        rows += wilcoxon_rows(design, diffs)
    return rows


def wilcoxon_rows(design: Design, diffs: dict[tuple[str, str], float]) -> list[list]:
    """The Bonferroni-adjusted Wilcoxon pairs of :func:`analysis.stats.nonparametric.wilcoxon_pairs_of`
    (same p: :func:`wilcoxon_p`), as :func:`test_rows` rows."""
    levels = list(pairs(design.levels))
    p = [wilcoxon_p(design.wide[a].to_numpy(dtype=float), design.wide[b].to_numpy(dtype=float))
         for a, b in levels]
    adjusted = bonferroni(np.asarray(p, dtype=float))
    return [["wilcoxon", a, b, float(q), diffs[(a, b)]] for (a, b), q in zip(levels, adjusted, strict=True)]


def observed_effect(design: Design) -> ObservedEffect:
    """Partial η², Cohen's f, η² (G*Power's), f_G, ρ and ε of a prepared design (module docstring)."""
    a = rm_anova_of(design)
    return ObservedEffect(
        n=design.n, k=design.k, partial_eta_sq=a.np2, cohens_f=f_from_eta_sq(a.np2), eta_sq=a.ng2,
        f_gpower=f_from_eta_sq(a.ng2), mean_corr=mean_correlation(design.wide.to_numpy(dtype=float)),
        epsilon=float(a.gg.eps),
    )


def _rho(effect: ObservedEffect) -> float:
    return 0.0 if not math.isfinite(effect.mean_corr) else min(max(effect.mean_corr, -0.99), 0.99)


def anova_power(effect: ObservedEffect, n: int, alpha: float = 0.05) -> float:
    """Power of the rm-ANOVA with ``n`` participants for ``effect`` (pingouin.power_rm_anova)."""
    import pingouin as pg

    if n < 2 or effect.eta_sq <= 0:
        return math.nan if n < 2 else alpha
    eps = min(max(effect.epsilon, 1.0 / (effect.k - 1)), 1.0) if math.isfinite(effect.epsilon) else 1.0
    return float(pg.power_rm_anova(eta_squared=min(effect.eta_sq, 0.999999), m=effect.k, n=n, alpha=alpha,
                                   corr=_rho(effect), epsilon=eps))


def anova_n_for_power(effect: ObservedEffect, target: float = 0.8, alpha: float = 0.05,
                      n_max: int = 100_000) -> int | None:
    """The smallest whole N with :func:`anova_power` ≥ ``target`` (None: beyond ``n_max`` or no effect)."""
    return _smallest_n(lambda n: anova_power(effect, n, alpha), target, n_max)


def pair_alpha(alpha: float, k: int) -> float:
    """The Bonferroni level of one of the k(k − 1)/2 pairs."""
    return alpha / max(1, k * (k - 1) // 2)


def pair_power(dz: float, n: int, alpha_pair: float) -> float:
    """Power of a two-sided paired t-test (effect d_z, ``n`` pairs) at level ``alpha_pair``.

    The non-central t with df = n − 1 and δ = |d_z|·√n, both tails: sf(t_crit; δ) + sf(t_crit; −δ) — the
    lower tail written through the symmetry cdf(−t; δ) = sf(t; −δ), because scipy's ``nct.cdf`` returns
    NaN far in that tail (statsmodels' TTestPower, which calls it, then gives NaN for large d_z; elsewhere
    the two agree to 1e-15, see the tests).
    """
    from scipy import stats

    if n < 2 or not math.isfinite(dz):
        return math.nan
    df, delta = n - 1, abs(dz) * math.sqrt(n)
    crit = float(stats.t.isf(alpha_pair / 2.0, df))
    return float(min(1.0, stats.nct.sf(crit, df, delta) + stats.nct.sf(crit, df, -delta)))


def pair_n_for_power(dz: float, target: float, alpha_pair: float, n_max: int = 100_000) -> int | None:
    """The smallest whole N with :func:`pair_power` ≥ ``target`` (None beyond ``n_max``)."""
    if not math.isfinite(dz) or dz == 0:
        return None
    return _smallest_n(lambda n: pair_power(dz, n, alpha_pair), target, n_max)


def _smallest_n(power_at, target: float, n_max: int) -> int | None:
    """Bisection on whole N for a power that grows with N."""
    lo, hi = 2, 2
    while not power_at(hi) >= target:
        if hi >= n_max:
            return None
        lo, hi = hi, min(n_max, hi * 2)
    if power_at(lo) >= target:
        return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if power_at(mid) >= target else (mid, hi)
    return hi


def pair_effects(design: Design) -> list[dict]:
    """Cohen's d_z of every pair (a − b) of a prepared design, in the report's pair order."""
    out = []
    for a, b in pairs(design.levels):
        d = design.wide[a].to_numpy(dtype=float) - design.wide[b].to_numpy(dtype=float)
        sd = float(d.std(ddof=1)) if d.size > 1 else math.nan
        out.append({"a": a, "b": b, "dz": float(d.mean()) / sd if sd and math.isfinite(sd) else math.nan})
    return out


def analytic_power(design: Design, sizes: Sequence[int], *, alpha: float = 0.05, target: float = 0.8) -> dict:
    """For one metric: the observed effect, the ANOVA's and every pair's power at the pilot's N and at
    ``sizes``, and the N needed for ``target`` (JSON-ready, None for undefined numbers)."""
    eff = observed_effect(design)
    ap = pair_alpha(alpha, design.k)
    out = {
        "effect": eff.as_dict(),
        "anova": {
            "power_at_n": _num(anova_power(eff, eff.n, alpha)),
            "n_for_target": anova_n_for_power(eff, target, alpha),
            "curve": {str(n): _num(anova_power(eff, n, alpha)) for n in sizes},
        },
        "pairs": [],
        "pair_alpha": ap,
    }
    for p in pair_effects(design):
        out["pairs"].append({
            "a": p["a"], "b": p["b"], "dz": _num(p["dz"]),
            "power_at_n": _num(pair_power(p["dz"], eff.n, ap)),
            "n_for_target": pair_n_for_power(p["dz"], target, ap),
            "curve": {str(n): _num(pair_power(p["dz"], n, ap)) for n in sizes},
        })
    return out


def proportion_band(successes: int, trials: int, confidence: float = 0.95, method: str = "wilson") -> tuple[float,
                                                                                                            float]:
    """Binomial confidence interval of ``successes / trials`` (``"wilson"`` or Clopper–Pearson ``"beta"``)."""
    from statsmodels.stats.proportion import proportion_confint

    if trials <= 0:
        return math.nan, math.nan
    lo, hi = proportion_confint(int(successes), int(trials), alpha=1.0 - confidence, method=method)
    return float(lo), float(hi)


GROUP = ["scenario", "metric", "test", "a", "b", "n"]


def monte_carlo_power(results: pd.DataFrame, *, alpha: float = 0.05, confidence: float = 0.95,
                      method: str = "wilson") -> pd.DataFrame:
    """Power per scenario × metric × test × pair × N from simulated studies.

    ``results``: one row per study and test, columns :data:`GROUP` + ``p`` (NaN: not computed in that
    study). Returns :data:`GROUP` + ``studies``, ``undefined``, ``significant``, ``power``, ``lo``, ``hi``.
    """
    p = pd.to_numeric(results["p"], errors="coerce")
    frame = results[GROUP].assign(sig=(p < alpha).astype(int), undef=p.isna().astype(int))
    g = frame.groupby(GROUP, sort=False, dropna=False)
    out = g.agg(studies=("sig", "size"), undefined=("undef", "sum"), significant=("sig", "sum")).reset_index()
    out["power"] = out["significant"] / out["studies"]
    bands = [proportion_band(s, t, confidence, method) for s, t in zip(out["significant"], out["studies"],
                                                                       strict=True)]
    out["lo"] = [b[0] for b in bands]
    out["hi"] = [b[1] for b in bands]
    return out


def smallest_n_reaching(curve: pd.DataFrame, target: float) -> dict[str, int | None]:
    """Of a Monte-Carlo curve of one effect (rows of :func:`monte_carlo_power`): the smallest simulated N
    whose power ≥ ``target`` (``"n"``) and whose lower band ≥ ``target`` (``"n_sure"``), None if none."""
    ordered = curve.sort_values("n")
    hit = ordered[ordered["power"] >= target]
    sure = ordered[ordered["lo"] >= target]
    return {"n": int(hit["n"].iloc[0]) if len(hit) else None, "n_sure": int(sure["n"].iloc[0]) if len(sure) else None}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)
