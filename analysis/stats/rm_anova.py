"""One-way repeated-measures ANOVA with Mauchly's test and Greenhouse–Geisser / Huynh–Feldt corrections.

Built on pingouin (sums of squares, F, Greenhouse–Geisser ε, Mauchly's test), with what pingouin
leaves out added here: both effect sizes at once, non-integer corrected degrees of freedom, the
Huynh–Feldt ε capped at 1 and guarded for small n, the corrected p-values for both corrections, an
explicit decision rule, and the user's level order (pingouin orders levels alphabetically; none of
the numbers here depend on the order, but tables and messages do).

Definitions (k levels, n complete subjects):

* ``F = MS_effect / MS_error``, ``df1 = k − 1``, ``df2 = (k − 1)(n − 1)``;
* ``np2`` (partial η²) = SS_effect / (SS_effect + SS_error);
* ``ng2`` (generalised η², Olejnik & Algina 2003; = η² in a one-way design) =
  SS_effect / (SS_effect + SS_subjects + SS_error);
* ε_GG = tr(M)² / ((k − 1) tr(M²)) with M the covariance matrix of orthonormal contrasts;
* ε_HF = (n (k − 1) ε_GG − 2) / ((k − 1)(n − 1 − (k − 1) ε_GG)), capped at 1 (1 when the denominator
  is not positive);
* a corrected test keeps F and uses ``df1 · ε`` and ``df2 · ε``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import pandas as pd
import pingouin as pg
from scipy import stats

from analysis.errors import AnalysisError
from analysis.stats.tables import Design, prepare, to_long

#: Accepted values of ``correction``.
CORRECTIONS = ("auto", "none", "gg", "hf")
CORRECTION_NAMES = {"none": "none", "gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}


@dataclass(frozen=True)
class Sphericity:
    """Mauchly's test of sphericity.

    ``W`` (Mauchly's W), ``chi2`` (its χ² approximation), ``dof`` (= k(k−1)/2 − 1), ``p``. With 2 levels
    sphericity holds trivially: W = 1, chi2 = 0, dof = 0, p = 1. With fewer subjects than levels the
    test is undefined: ``W``, ``chi2`` and ``p`` are NaN and ``defined`` is False.
    """

    W: float
    chi2: float
    dof: int
    p: float
    defined: bool = True


@dataclass(frozen=True)
class Correction:
    """A sphericity correction: ``eps`` and the corrected ``df1`` = (k−1)ε, ``df2`` = (k−1)(n−1)ε, ``p``."""

    eps: float
    df1: float
    df2: float
    p: float


@dataclass(frozen=True)
class AnovaResult:
    """The one-way repeated-measures ANOVA.

    ``F``, uncorrected ``df1``, ``df2`` and ``p``; ``np2`` and ``ng2`` (see the module docstring);
    ``gg`` and ``hf`` (:class:`Correction`); ``chosen`` ∈ {"none", "gg", "hf"} and ``reason`` (why);
    ``sphericity`` (:class:`Sphericity`); the sums of squares; ``n`` subjects and ``k`` levels.
    """

    F: float
    df1: int
    df2: int
    p: float
    np2: float
    ng2: float
    gg: Correction
    hf: Correction
    chosen: str
    reason: str
    sphericity: Sphericity
    ss_effect: float
    ss_error: float
    ss_subjects: float
    n: int
    k: int

    @property
    def reported(self) -> Correction:
        """df1, df2 and p of the chosen correction (ε = 1 and the uncorrected test for ``"none"``)."""
        if self.chosen == "gg":
            return self.gg
        if self.chosen == "hf":
            return self.hf
        return Correction(eps=1.0, df1=float(self.df1), df2=float(self.df2), p=self.p)

    def table(self) -> pd.DataFrame:
        """Tidy table, one row per correction: ``correction``, ``eps``, ``df1``, ``df2``, ``F``, ``p``,
        ``chosen`` (bool)."""
        none = Correction(eps=1.0, df1=float(self.df1), df2=float(self.df2), p=self.p)
        rows = [("none", none), ("gg", self.gg), ("hf", self.hf)]
        return pd.DataFrame(
            [
                {
                    "correction": name,
                    "eps": c.eps,
                    "df1": c.df1,
                    "df2": c.df2,
                    "F": self.F,
                    "p": c.p,
                    "chosen": name == self.chosen,
                }
                for name, c in rows
            ]
        )

    def as_dict(self) -> dict:
        d = asdict(self)
        d["reported"] = asdict(self.reported)
        return d


def hf_epsilon(gg: float, n: int, k: int) -> float:
    """Huynh–Feldt ε from the Greenhouse–Geisser ε, ``n`` subjects and ``k`` levels, capped at 1.

    ε_HF = (n(k−1)ε_GG − 2) / ((k−1)(n − 1 − (k−1)ε_GG)); with 2 levels, or when the denominator is
    not positive (tiny n, where the estimate grows without bound), ε_HF = 1.
    """
    d = k - 1
    if d <= 1:
        return 1.0
    num = n * d * gg - 2.0
    den = d * (n - 1 - d * gg)
    if den <= 0:
        return 1.0
    return float(min(num / den, 1.0))


def sphericity(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, levels: Sequence[str] | None = None
) -> Sphericity:
    """Mauchly's test of sphericity of a tidy table (complete subjects only)."""
    return sphericity_of(prepare(data, dv=dv, within=within, subject=subject, levels=levels))


def sphericity_of(design: Design) -> Sphericity:
    """:func:`sphericity` of a prepared design (pingouin's Mauchly test, R's χ² approximation)."""
    n, k = design.n, design.k
    if k == 2:
        return Sphericity(W=1.0, chi2=0.0, dof=0, p=1.0)
    dof = k * (k - 1) // 2 - 1
    if n - 1 < k - 1:
        return Sphericity(W=math.nan, chi2=math.nan, dof=dof, p=math.nan, defined=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pg.sphericity(design.wide.reset_index(drop=True))
    W, chi2, p = float(res.W), float(res.chi2), float(res.pval)
    if not (math.isfinite(W) and math.isfinite(chi2) and math.isfinite(p)):
        return Sphericity(W=math.nan, chi2=math.nan, dof=dof, p=math.nan, defined=False)
    return Sphericity(W=W, chi2=chi2, dof=int(res.dof), p=p)


def rm_anova(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    levels: Sequence[str] | None = None,
    correction: str = "auto",
    alpha: float = 0.05,
) -> AnovaResult:
    """One-way repeated-measures ANOVA of a tidy table (incomplete subjects dropped).

    ``correction``: ``"auto"`` (Greenhouse–Geisser when Mauchly's p < ``alpha`` or Mauchly's test is
    undefined, else none), or force ``"none"``, ``"gg"`` or ``"hf"``. Both corrections are always
    computed; ``chosen`` says which one the APA line reports.
    """
    return rm_anova_of(
        prepare(data, dv=dv, within=within, subject=subject, levels=levels),
        correction=correction,
        alpha=alpha,
    )


def rm_anova_of(design: Design, *, correction: str = "auto", alpha: float = 0.05) -> AnovaResult:
    """:func:`rm_anova` of a prepared design."""
    if correction not in CORRECTIONS:
        raise AnalysisError(f"unknown correction {correction!r}; choose one of: {', '.join(CORRECTIONS)}")
    n, k = design.n, design.k
    ss_effect, ss_error, ss_subjects, df1, df2, F, eps_gg = _sums_of_squares(design)
    p = float(stats.f.sf(F, df1, df2))
    np2 = ss_effect / (ss_effect + ss_error)
    ng2 = ss_effect / (ss_effect + ss_subjects + ss_error)
    eps_hf = hf_epsilon(eps_gg, n, k)
    gg = Correction(eps_gg, df1 * eps_gg, df2 * eps_gg, float(stats.f.sf(F, df1 * eps_gg, df2 * eps_gg)))
    hf = Correction(eps_hf, df1 * eps_hf, df2 * eps_hf, float(stats.f.sf(F, df1 * eps_hf, df2 * eps_hf)))
    spher = sphericity_of(design)
    chosen, reason = choose_correction(spher, k=k, requested=correction, alpha=alpha)
    return AnovaResult(
        F=F,
        df1=df1,
        df2=df2,
        p=p,
        np2=np2,
        ng2=ng2,
        gg=gg,
        hf=hf,
        chosen=chosen,
        reason=reason,
        sphericity=spher,
        ss_effect=ss_effect,
        ss_error=ss_error,
        ss_subjects=ss_subjects,
        n=n,
        k=k,
    )


def _sums_of_squares(design: Design) -> tuple[float, float, float, int, int, float, float]:
    """(SS_effect, SS_error, SS_subjects, df1, df2, F, ε_GG) of a design (pingouin), or
    :class:`AnalysisError` when there is no variance, or no residual variance, to test."""
    wide = design.wide
    y = wide.to_numpy(dtype=float)
    grand = y.mean()
    ss_total = float(((y - grand) ** 2).sum())
    if (y == y.flat[0]).all():  # not ss_total == 0: equal values with an inexact mean leave rounding noise
        raise AnalysisError(
            f"all {y.size} values of {design.dv!r} are equal ({y.flat[0]:g}): there is no variance to test"
        )
    long = to_long(wide, dv="y", within="level", subject="subject")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        aov = pg.rm_anova(
            data=long,
            dv="y",
            within="level",
            subject="subject",
            detailed=True,
            correction=False,
            effsize="np2",
        )
        eps_gg = float(pg.epsilon(wide.reset_index(drop=True), correction="gg")) if design.k > 2 else 1.0
    ss_effect, ss_error = float(aov.at[0, "SS"]), float(aov.at[1, "SS"])
    ss_subjects = float(design.k * ((y.mean(axis=1) - grand) ** 2).sum())
    if ss_error <= 1e-12 * ss_total:
        raise AnalysisError(
            f"the ANOVA of {design.dv!r} is undefined: the residual (subject × {design.within}) variance is "
            f"zero, every subject shows exactly the same differences between the levels"
        )
    df1, df2 = int(aov.at[0, "DF"]), int(aov.at[1, "DF"])
    return ss_effect, ss_error, ss_subjects, df1, df2, float(aov.at[0, "F"]), eps_gg


def choose_correction(spher: Sphericity, *, k: int, requested: str = "auto", alpha: float = 0.05) -> tuple[str, str]:
    """The correction to report and why: ``(chosen, reason)``.

    ``"auto"``: none with 2 levels (sphericity holds trivially); Greenhouse–Geisser when Mauchly's
    p < alpha, or when Mauchly's test is undefined (fewer subjects than levels); else none. Any other
    value is the user's choice and is kept.
    """
    if requested not in CORRECTIONS:
        raise AnalysisError(f"unknown correction {requested!r}; choose one of: {', '.join(CORRECTIONS)}")
    if requested != "auto":
        return requested, "requested"
    if k == 2:
        return "none", "2 levels: sphericity holds trivially"
    if not spher.defined:
        return (
            "gg",
            "Mauchly's test is undefined with fewer subjects than levels; Greenhouse–Geisser to be safe",
        )
    if spher.p < alpha:
        return "gg", f"Mauchly's test rejects sphericity, p = {spher.p:.3f} < {alpha:g}"
    return "none", f"Mauchly's test does not reject sphericity, p = {spher.p:.3f} ≥ {alpha:g}"


__all__ = [
    "CORRECTIONS",
    "AnovaResult",
    "Correction",
    "Sphericity",
    "choose_correction",
    "hf_epsilon",
    "rm_anova",
    "rm_anova_of",
    "sphericity",
    "sphericity_of",
]
