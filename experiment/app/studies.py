"""Simulated studies drawn from a pool, each analysed with the report's tests (Monte-Carlo power).

Study ``j`` of size ``n``: ``n`` distinct pool participants drawn with
``numpy.random.default_rng(derive_seed("study", seed, n, j))``, enrolled in draw order as P01 … Pn under a
fresh Williams plan (:func:`participants.counterbalance.make_plans`, its relabelling seeded by
``derive_seed("plan", seed, n, j)``); their trials and ratings are the study's data (each trial gets its
position in the plan; the simulated operator has no order effects, so the data do not depend on it). On
it the report's tests run as ``navstudy report`` runs them: the same tidy data per scenario × metric of
:func:`analysis.report.measures.metric_specs` (:func:`analysis.report.results.metric_data`), the same
transform, and the report's test functions (:func:`analysis.stats.power.test_rows`: the rm-ANOVA with
the p of the correction the report chooses, Friedman, the Bonferroni-adjusted paired t-tests, and with
``wilcoxon=True`` the Wilcoxon pairs, off by default). One row per study × test: its
p-value (NaN when the report could not compute it) and its effect (partial η², Kendall's W, the mean
difference a − b on the analysed scale). A test compares these with
:func:`analysis.report.results.analyse_metric` on the same study.

Studies run in batches (one engine task each, cached by the pool's key, the size, the seed, the batch
and the analysis code), so more studies later reuse the batches already done.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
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


def studies_batch(pool_trials: pd.DataFrame, pool_ratings: pd.DataFrame, people: Sequence[str],
                  scenarios: Sequence[str], conditions: Sequence[str], n: int, seed: int, start: int,
                  stop: int, wilcoxon: bool = False) -> list[list]:
    """Studies ``start … stop-1`` of size ``n``: rows :data:`COLUMNS` (one engine task)."""
    rows: list[list] = []
    for j in range(start, stop):
        members, plan_seed = draw_study(len(people), n, seed, j)
        trials, ratings = form_study(pool_trials, pool_ratings, people, members, scenarios, conditions, plan_seed)
        rows += [[j, *r] for r in study_tests(trials, ratings, scenarios, wilcoxon=wilcoxon)]
    return rows


def simulate_studies(engine: Engine, pool: Pool, sizes: Sequence[int], studies: int, seed: int,
                     batch: int = BATCH, wilcoxon: bool = False) -> pd.DataFrame:
    """Every study of every size (cached batches), as one table: ``n`` + :data:`COLUMNS`."""
    spec = pool.spec
    people = list(dict.fromkeys(pool.trials[SUBJECT]))
    scenarios = [s for s, _ in spec.scenarios]
    trials = pool.trials
    jobs, sizes_of = [], []
    for n in sizes:
        for start, stop in chunks(studies, batch):
            key = content_key(STUDIES_KIND, {"pool": spec.key, "pool_size": spec.size, "n": int(n), "seed": int(seed),
                                             "start": start, "stop": stop, "wilcoxon": wilcoxon,
                                             "analysis": analysis_build()})
            jobs.append(Job(key, studies_batch, (trials, pool.ratings, people, scenarios, list(spec.conditions),
                                                 int(n), int(seed), start, stop, wilcoxon),
                           f"N = {n}, studies {start}–{stop}"))
            sizes_of.append(int(n))
    out = engine.run(STUDIES_KIND, jobs, desc="simulated studies")
    frames = [pd.DataFrame(rows, columns=COLUMNS).assign(n=n) for rows, n in zip(out, sizes_of, strict=True)]
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=[*COLUMNS, "n"])
    table["p"] = pd.to_numeric(table["p"], errors="coerce")
    return table

