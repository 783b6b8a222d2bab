"""Simulated studies drawn from a pool, each analysed with the report's tests (Monte-Carlo power).

Study ``j`` of size ``n``: ``n`` distinct pool participants drawn with
``numpy.random.default_rng(derive_seed("study", seed, n, j))``, enrolled in draw order as P01 … Pn under a
fresh Williams plan (:func:`participants.counterbalance.make_plans`, its relabelling seeded by
``derive_seed("plan", seed, n, j)``); their trials and ratings are the study's data (each trial gets its
position in the plan; the simulated operator has no order effects, so the data do not depend on it). On it the
report's tests run as ``navstudy report`` runs them (the reference path, :func:`study_tests`): the same tidy
data per scenario × metric of :func:`analysis.report.measures.metric_specs`
(:func:`analysis.report.results.metric_data`), the same transform, and the report's test functions
(:func:`analysis.stats.power.test_rows`: the rm-ANOVA with the p of the correction the report chooses,
Friedman, the Bonferroni-adjusted paired t-tests, and with ``wilcoxon=True`` the Wilcoxon pairs, off by
default). One row per study × test: its p-value (NaN when the report could not compute it) and its effect
(partial η², Kendall's W, the mean difference a − b on the analysed scale). A test compares these with
:func:`analysis.report.results.analyse_metric` on the same study.

The fast path (:func:`fast_batch`, what :func:`simulate_studies` runs) gives the same rows without forming the
study: since the data do not depend on the plan, each scenario × metric is one (pool participants × conditions)
matrix on the analysed scale, made once per pool by the report's own :func:`~analysis.report.results.metric_data`
and transform (:func:`pool_matrices`: which participants are complete, which hold a value the report refuses —
not finite, outside the transform's domain — so that a study with them has no tests). A study takes its members'
rows in the order the report sees them (enrolment names for the trials, the ratings' own order for the
questionnaire), drops the incomplete ones as the report does, and the studies of a batch with the same number of
complete members are tested together by :func:`analysis.stats.batched.batch_tests`. A pool whose tables the
matrices cannot mirror (a participant with a condition twice, or without a trial of every condition; a metric
list that depends on the members), a study whose members lack a condition altogether, and a study near one of the
report's exact-zero decisions (``BatchTests.fallback``), take the reference path.

Studies run in batches (one engine task each, cached by the pool's key, the size, the seed, the batch
and the analysis code, this module included), so more studies later reuse the batches already done.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from experiment.app.engine import Engine, Job, chunks, content_key
from experiment.app.pool import SUBJECT, WITHIN, Pool
from participants.counterbalance import derive_seed, make_plans

STUDIES_KIND = "studies"
COLUMNS = ["study", "scenario", "metric", "test", "a", "b", "p", "effect"]
BATCH = 25


@lru_cache(maxsize=1)
def analysis_build() -> str:
    """A hash of the analysis code and the statistics libraries (a cached batch is valid for these only)."""
    import pingouin
    import scipy
    import statsmodels

    import analysis

    digest = hashlib.sha256(f"{pingouin.__version__} {scipy.__version__} {statsmodels.__version__}".encode())
    root = Path(analysis.__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    digest.update(Path(__file__).read_bytes())  # the fast path's data handling lives here
    return digest.hexdigest()[:16]


def draw_study(pool_size: int, n: int, seed: int, index: int) -> tuple[list[int], int]:
    """The pool rows (in enrolment order) of study ``index`` of size ``n``, and its plan's seed."""
    rng = np.random.default_rng(derive_seed("study", seed, n, index))
    members = [int(i) for i in rng.choice(pool_size, size=n, replace=False)]
    return members, derive_seed("plan", seed, n, index)


def form_study(pool_trials: pd.DataFrame, pool_ratings: pd.DataFrame, people: Sequence[str], members: Sequence[int],
               scenarios: Sequence[str], conditions: Sequence[str], plan_seed: int) -> tuple[pd.DataFrame,
                                                                                              pd.DataFrame]:
    """The trials and ratings of one study: pool participant ``people[members[i]]`` is P(i+1), with the
    position of each trial in their Williams plan."""
    plans = make_plans(len(members), scenarios, conditions, "williams", plan_seed)
    names = {people[m]: f"P{i + 1:02d}" for i, m in enumerate(members)}
    position = {(f"P{p.plan_index:02d}", s, c): k for p in plans for k, (s, _, c) in enumerate(p.trials(), start=1)}
    trials = pool_trials[pool_trials[SUBJECT].isin(names)].copy()
    trials[SUBJECT] = trials[SUBJECT].map(names)
    trials["position"] = [position[(w, s, c)] for w, s, c in zip(trials[SUBJECT], trials["scenario"],
                                                                 trials[WITHIN], strict=True)]
    ratings = pool_ratings[pool_ratings[SUBJECT].isin(names)].copy()
    ratings[SUBJECT] = ratings[SUBJECT].map(names)
    return trials.sort_values([SUBJECT, "position"]).reset_index(drop=True), ratings.reset_index(drop=True)


def study_tests(trials: pd.DataFrame, ratings: pd.DataFrame, scenarios: Sequence[str], *,
                wilcoxon: bool = False) -> list[list]:
    """Rows ``[scenario, metric, test, a, b, p, effect]`` of the report's tests on this study: for each
    scenario × metric of the report, its tidy data (:func:`analysis.report.results.metric_data`) on the
    report's analysed scale, :func:`analysis.stats.power.test_rows` (NaN p for every test when the
    report could not compute them: no data, too few participants, no variance)."""
    from analysis.errors import AnalysisError
    from analysis.report.measures import ALPHA, metric_specs
    from analysis.report.results import metric_data
    from analysis.report.trial_table import condition_order
    from analysis.stats.power import analysed_design, test_rows

    q = questionnaires_of(ratings)
    levels = condition_order(trials[WITHIN].unique())
    rows: list[list] = []
    for scenario in scenarios:
        for spec in metric_specs(scenario, trials):
            data = metric_data(spec, scenario, trials, q)
            try:
                if data.empty:
                    raise AnalysisError("no data")
                design = analysed_design(data, dv=spec.name, within=WITHIN, subject=SUBJECT,
                                         transform=spec.transform, levels=condition_order(data[WITHIN]))
                tests = test_rows(design, alpha=ALPHA, wilcoxon=wilcoxon)
            except AnalysisError:
                tests = _undefined(levels, wilcoxon)
            rows += [[scenario, spec.name, *r] for r in tests]
    return rows


def questionnaires_of(ratings: pd.DataFrame):
    """The ratings table (participant, scenario, condition, rating[, preferred: 1 for the preferred condition])
    as the report's :class:`analysis.report.questionnaires.Questionnaires`."""
    from analysis.report.questionnaires import Questionnaires

    keys = [SUBJECT, "scenario", WITHIN]
    chosen = ratings[ratings["preferred"] == 1] if "preferred" in ratings else ratings.iloc[:0]
    return Questionnaires(ratings[[*keys, "rating"]].assign(simulated=True), chosen[keys].assign(simulated=True))


def _undefined(levels: Sequence[str], wilcoxon: bool) -> list[list]:
    from analysis.stats.multiple import pairs

    nan = math.nan
    tests = ("ttest", "wilcoxon") if wilcoxon else ("ttest",)
    return ([["anova", "", "", nan, nan], ["friedman", "", "", nan, nan]]
            + [[t, a, b, nan, nan] for t in tests for a, b in pairs(levels)])


@dataclass(frozen=True)
class MetricMatrix:
    """One scenario × metric of a pool on the report's analysed scale: ``values`` (pool × ``levels``),
    ``covered`` (a row for each level), ``complete`` (a value for every level), ``refused`` (a value the report
    refuses: a study with this participant has no tests of the metric), ``rank`` (the questionnaire's row order;
    None: enrolment names)."""

    scenario: str
    metric: str
    levels: tuple[str, ...]
    values: np.ndarray
    covered: np.ndarray
    complete: np.ndarray
    refused: np.ndarray
    rank: np.ndarray | None


@dataclass(frozen=True)
class PoolMatrices:
    """Every tested scenario × metric of a pool (:func:`pool_matrices`), and the conditions of its trials."""

    metrics: tuple[MetricMatrix, ...]
    levels: tuple[str, ...]


def pool_matrices(pool_trials: pd.DataFrame, pool_ratings: pd.DataFrame, people: Sequence[str],
                  scenarios: Sequence[str]) -> PoolMatrices | None:
    """The pool's :class:`MetricMatrix` of every scenario × metric the report tests, or None when a study's
    tables could differ from its members' rows of these (module docstring): then the reference path."""
    from analysis.report.measures import METRIC_SPECS, metric_specs
    from analysis.report.trial_table import condition_order

    q = questionnaires_of(pool_ratings)
    levels = tuple(condition_order(pool_trials[WITHIN].unique()))
    if (pool_trials.groupby(SUBJECT)[WITHIN].nunique() != len(levels)).any():
        return None  # a study's conditions (the names of its undefined rows) would depend on its members
    blank = pool_trials.assign(**{m.name: math.nan for m in METRIC_SPECS if m.only and m.name in pool_trials})
    out = []
    for scenario in scenarios:
        specs = metric_specs(scenario, pool_trials)
        if [m.name for m in specs] != [m.name for m in metric_specs(scenario, blank)]:
            return None
        for spec in specs:
            matrix = metric_matrix(spec, scenario, pool_trials, q, people)
            if matrix is None:
                return None
            out.append(matrix)
    return PoolMatrices(tuple(out), levels)


def metric_matrix(spec, scenario: str, pool_trials: pd.DataFrame, q, people: Sequence[str]) -> MetricMatrix | None:
    """:class:`MetricMatrix` of one scenario × metric from :func:`analysis.report.results.metric_data` of the
    whole pool (None when a participant has a condition twice)."""
    from analysis.report.results import metric_data
    from analysis.report.trial_table import condition_order
    from analysis.stats.transforms import transform_values

    data = metric_data(spec, scenario, pool_trials, q)
    if data[SUBJECT].isna().any() or data[WITHIN].isna().any():
        return None
    data = data.assign(**{SUBJECT: data[SUBJECT].map(lambda v: str(v).strip()),
                          WITHIN: data[WITHIN].map(lambda v: str(v).strip())})
    levels = tuple(condition_order(data[WITHIN]))
    if data.duplicated([SUBJECT, WITHIN]).any():
        return None
    raw = data.pivot(index=SUBJECT, columns=WITHIN, values=spec.name).reindex(index=list(people),
                                                                             columns=list(levels))
    covered = data.assign(row=1.0).pivot(index=SUBJECT, columns=WITHIN, values="row").reindex(
        index=list(people), columns=list(levels)).notna().to_numpy()
    raw = raw.to_numpy(dtype=float)
    refused = np.isinf(raw)
    if spec.transform == "arcsine":
        refused |= (raw < 0) | (raw > 1)
    elif spec.transform == "sqrt":
        refused |= raw < 0
    with np.errstate(invalid="ignore"):
        values = transform_values(raw, spec.transform)
    rank = None
    if spec.source == "questionnaire":
        first = dict(zip(data[SUBJECT].iloc[::-1], range(len(data) - 1, -1, -1), strict=True))
        rank = np.array([first.get(p, len(data)) for p in people])
    return MetricMatrix(scenario, spec.name, levels, values, covered, covered.all(axis=1) & ~np.isnan(raw).any(axis=1),
                        refused.any(axis=1), rank)


def fast_batch(matrices: PoolMatrices, studies: Sequence[tuple[int, Sequence[int]]], *,
               wilcoxon: bool = False) -> tuple[list[list], list[int]]:
    """Rows :data:`COLUMNS` of ``studies`` (index, members in enrolment order) from the pool's matrices, and the
    indices of the studies the fast path leaves to the reference (module docstring)."""
    from analysis.report.measures import ALPHA
    from analysis.stats.batched import batch_tests, row_labels

    cells: dict[tuple[int, int], tuple[list, list]] = {}
    buckets: dict[tuple[int, int], list[tuple[int, list[int]]]] = {}
    fallback: set[int] = set()
    for j, members in studies:
        by_name = [members[i] for i in sorted(range(len(members)), key=lambda i: f"P{i + 1:02d}")]
        for mi, m in enumerate(matrices.metrics):
            rows = by_name if m.rank is None else sorted(members, key=lambda r, m=m: m.rank[r])
            seen = m.covered[rows].any(axis=0)
            if seen.any() and not seen.all():  # the study has fewer conditions than the pool
                fallback.add(j)
                continue
            kept = [r for r in rows if m.complete[r]]
            if m.refused[rows].any() or len(kept) < 3:
                continue
            buckets.setdefault((mi, len(kept)), []).append((j, kept))
    for (mi, _), group in buckets.items():
        m = matrices.metrics[mi]
        res = batch_tests(m.values[np.array([kept for _, kept in group])], m.levels, alpha=ALPHA, wilcoxon=wilcoxon)
        for (j, _), p, e, unsure in zip(group, res.p.tolist(), res.effect.tolist(), res.fallback, strict=True):
            cells[(j, mi)] = (p, e)
            if unsure:
                fallback.add(j)
    rows: list[list] = []
    for j, _ in studies:
        if j in fallback:
            continue
        for mi, m in enumerate(matrices.metrics):
            p, e = cells.get((j, mi), (None, None))
            labels = row_labels(m.levels if p is not None else matrices.levels, wilcoxon)
            p = p if p is not None else [math.nan] * len(labels)
            e = e if e is not None else [math.nan] * len(labels)
            rows += [[j, m.scenario, m.metric, *label, pv, ev] for label, pv, ev in zip(labels, p, e, strict=True)]
    return rows, sorted(fallback)


def studies_batch(pool_trials: pd.DataFrame, pool_ratings: pd.DataFrame, people: Sequence[str],
                  scenarios: Sequence[str], conditions: Sequence[str], n: int, seed: int, start: int,
                  stop: int, wilcoxon: bool = False, fast: bool = True,
                  matrices: PoolMatrices | None = None) -> list[list]:
    """Studies ``start … stop-1`` of size ``n``: rows :data:`COLUMNS` (one engine task) — by :func:`fast_batch`
    where it can (``matrices``: the pool's, made here when not given), else (``fast=False``, or the studies it
    leaves) by the reference :func:`study_tests`."""
    drawn = [(j, *draw_study(len(people), n, seed, j)) for j in range(start, stop)]
    if fast and matrices is None:
        matrices = pool_matrices(pool_trials, pool_ratings, people, scenarios)
    matrices = matrices if fast else None
    rows: list[list] = []
    slow = [j for j, _, _ in drawn]
    if matrices is not None:
        rows, slow = fast_batch(matrices, [(j, members) for j, members, _ in drawn], wilcoxon=wilcoxon)
    for j, members, plan_seed in drawn:
        if j in slow:
            trials, ratings = form_study(pool_trials, pool_ratings, people, members, scenarios, conditions, plan_seed)
            rows += [[j, *r] for r in study_tests(trials, ratings, scenarios, wilcoxon=wilcoxon)]
    return sorted(rows, key=lambda r: r[0])  # stable: each study's rows stay in the report's order


def simulate_studies(engine: Engine, pool: Pool, sizes: Sequence[int], studies: int, seed: int,
                     batch: int = BATCH, wilcoxon: bool = False) -> pd.DataFrame:
    """Every study of every size (cached batches), as one table: ``n`` + :data:`COLUMNS`."""
    spec = pool.spec
    people = list(dict.fromkeys(pool.trials[SUBJECT]))
    scenarios = [s for s, _ in spec.scenarios]
    trials = pool.trials
    matrices = pool_matrices(trials, pool.ratings, people, scenarios)
    jobs, sizes_of = [], []
    for n in sizes:
        for start, stop in chunks(studies, batch):
            key = content_key(STUDIES_KIND, {"pool": spec.key, "pool_size": spec.size, "n": int(n), "seed": int(seed),
                                             "start": start, "stop": stop, "wilcoxon": wilcoxon,
                                             "analysis": analysis_build()})
            jobs.append(Job(key, studies_batch, (trials, pool.ratings, people, scenarios, list(spec.conditions),
                                                 int(n), int(seed), start, stop, wilcoxon, True, matrices),
                           f"N = {n}, studies {start}–{stop}"))
            sizes_of.append(int(n))
    out = engine.run(STUDIES_KIND, jobs, desc="simulated studies")
    frames = [pd.DataFrame(rows, columns=COLUMNS).assign(n=n) for rows, n in zip(out, sizes_of, strict=True)]
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=[*COLUMNS, "n"])
    table["p"] = pd.to_numeric(table["p"], errors="coerce")
    return table

