"""The fast path of the simulated studies (analysis.stats.batched on per-pool matrices) against the reference path
(form_study + study_tests, the report's own functions): same rows, p and effect to 1e-10 relative, NaN in the
same places — on a real small pool, on synthetic pools with ties, refused and missing values, and on edge-case
designs (constant data or columns, zero differences, zero residual, N = 3, k = 2 and 3)."""

import math

import numpy as np
import pandas as pd
import pytest
from powerkit import short_pool

from analysis.errors import AnalysisError
from analysis.stats import power
from analysis.stats.batched import batch_tests, row_labels
from analysis.stats.tables import prepare, to_long
from experiment.app.studies import draw_study, fast_batch, pool_matrices, studies_batch

SCENARIOS = ["power_grid", "infrastructure_monitoring"]
CONDITIONS = ["N", "CG-N", "CG-V", "CG-H"]
REL = 1e-10


def _close(x: float, y: float) -> bool:
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    return x == y or abs(x - y) <= REL * max(abs(x), abs(y))


def _assert_same_rows(fast: list[list], slow: list[list]) -> None:
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert a[:6] == b[:6]
        assert _close(a[6], b[6]), (a, b)
        assert _close(a[7], b[7]), (a, b)


def _both(trials, ratings, n, seed, studies, wilcoxon=False):
    people = list(dict.fromkeys(trials["participant"]))
    args = (trials, ratings, people, SCENARIOS, CONDITIONS, n, seed, 0, studies, wilcoxon)
    return studies_batch(*args), studies_batch(*args, fast=False)


def _fast_share(trials, ratings, n, seed, studies) -> float:
    """The share of the studies the fast path computes itself (not left to the reference)."""
    people = list(dict.fromkeys(trials["participant"]))
    matrices = pool_matrices(trials, ratings, people, SCENARIOS)
    drawn = [(j, draw_study(len(people), n, seed, j)[0]) for j in range(studies)]
    return 1 - len(fast_batch(matrices, drawn)[1]) / studies


# -- a real pool ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_pool(tmp_path_factory):
    return short_pool(tmp_path_factory.mktemp("fastpool"), 6)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_the_fast_path_gives_the_reference_rows_on_a_real_pool(real_pool, n):
    assert [s for s, _ in real_pool.spec.scenarios] == SCENARIOS and list(real_pool.spec.conditions) == CONDITIONS
    fast, slow = _both(real_pool.trials, real_pool.ratings, n, seed=3, studies=4)
    _assert_same_rows(fast, slow)
    assert sum(math.isfinite(r[6]) for r in fast) > len(fast) // 3  # tests computed, not only NaN
    assert _fast_share(real_pool.trials, real_pool.ratings, n, 3, 4) == 1.0


def test_the_fast_wilcoxon_pairs_are_the_reference_ones(real_pool):
    fast, slow = _both(real_pool.trials, real_pool.ratings, 5, seed=8, studies=2, wilcoxon=True)
    assert {r[3] for r in fast} == {"anova", "friedman", "ttest", "wilcoxon"}
    _assert_same_rows(fast, slow)


# -- synthetic pools -----------------------------------------------------------------------------------------


def synthetic_pool(size: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Trials and ratings of ``size`` people: completion times often exactly 1 (the time limit: ties), integer
    tile differences and ratings (ties, zero differences), a condition effect on λ."""
    rng = np.random.default_rng(seed)
    trials, ratings = [], []
    for i in range(size):
        who = f"SIM{i + 1:04d}"
        skill = rng.normal()
        for s in SCENARIOS:
            for c, cond in enumerate(CONDITIONS):
                t = float(min(1.0, rng.uniform(0.4, 1.3)))
                row = {"participant": who, "scenario": s, "condition": cond, "completion_time_normalized": t,
                       "lambda_min_info_mean": 30 + 5 * c + 4 * skill + rng.normal(0, 3),
                       "tile_difference": float(rng.integers(-2, 3)) if s != "power_grid" else math.nan,
                       "simulated": True}
                trials.append(row)
                ratings.append({"participant": who, "scenario": s, "condition": cond,
                                "rating": int(rng.integers(6, 11)), "preferred": int(c == 3)})
    return pd.DataFrame(trials), pd.DataFrame(ratings)


@pytest.mark.parametrize("n", [3, 5, 8])
def test_the_fast_path_gives_the_reference_rows_on_a_synthetic_pool(n):
    trials, ratings = synthetic_pool(9, seed=n)
    fast, slow = _both(trials, ratings, n, seed=1, studies=3)
    _assert_same_rows(fast, slow)


def test_refused_and_missing_values_make_the_same_nan_and_drop_the_same_people():
    trials, ratings = synthetic_pool(7, seed=2)
    pg = trials["scenario"] == "power_grid"
    trials.loc[pg & (trials.participant == "SIM0001") & (trials.condition == "N"), "completion_time_normalized"] = 1.2
    trials.loc[(trials.participant == "SIM0002") & (trials.condition == "CG-V"), "lambda_min_info_mean"] = math.nan
    trials.loc[~pg & (trials.participant == "SIM0003"), "lambda_min_info_mean"] = math.inf
    ratings.loc[(ratings.participant == "SIM0004") & (ratings.condition == "CG-H"), "rating"] = -1
    ratings = ratings[~((ratings.participant == "SIM0005") & (ratings.condition == "N"))]  # a rating left out
    people = list(dict.fromkeys(trials["participant"]))
    assert pool_matrices(trials, ratings, people, SCENARIOS) is not None  # still a pool the matrices mirror
    for n in (3, 5):
        fast, slow = _both(trials, ratings, n, seed=4, studies=4)
        _assert_same_rows(fast, slow)


def test_a_study_whose_members_lack_a_condition_takes_the_reference_path():
    trials, ratings = synthetic_pool(6, seed=5)
    ratings = ratings[(ratings.condition != "N") | (ratings.participant == "SIM0001")]  # only SIM0001 rated N
    fast, slow = _both(trials, ratings, 4, seed=6, studies=2)
    _assert_same_rows(fast, slow)
    assert {(r[3], r[4]) for r in slow if r[2] == "perceived_effectiveness"} >= {("ttest", "CG-N")}


def test_a_pool_the_matrices_cannot_mirror_takes_the_reference_path():
    trials, ratings = synthetic_pool(6, seed=3)
    trials = pd.concat([trials, trials.iloc[[0]]], ignore_index=True)  # SIM0001 has a trial twice
    people = list(dict.fromkeys(trials["participant"]))
    assert pool_matrices(trials, ratings, people, SCENARIOS) is None
    fast, slow = _both(trials, ratings, 4, seed=2, studies=2)
    _assert_same_rows(fast, slow)


# -- designs at the edges of the report's decisions -----------------------------------------------------------


def _design(y: np.ndarray, levels: list[str]):
    wide = pd.DataFrame(y, columns=levels, index=[f"P{i + 1:02d}" for i in range(len(y))])
    return prepare(to_long(wide, dv="y", within="condition", subject="participant"), dv="y", within="condition",
                   subject="participant", levels=levels)


def _reference(y: np.ndarray, levels: list[str], wilcoxon: bool) -> list[float]:
    try:
        rows = power.test_rows(_design(y, levels), wilcoxon=wilcoxon)
    except AnalysisError:
        return [math.nan] * (2 * len(row_labels(levels, wilcoxon)))
    return [r[3] for r in rows] + [r[4] for r in rows]


def _edge_designs(rng) -> list[np.ndarray]:
    ratings = np.sqrt(rng.integers(0, 11, size=(12, 4)).astype(float))
    shift = rng.normal(size=(5, 1)) + np.array([0.0, 1.0, 2.0, 0.5])  # zero residual: no ANOVA at all
    same_pair = rng.normal(size=(6, 4))
    same_pair[:, 2] = same_pair[:, 1]  # a pair with zero differences: no t-test, no Wilcoxon
    constant_column = rng.normal(size=(7, 4))
    constant_column[:, 0] = 0.25
    limited = np.where(rng.uniform(size=(8, 4)) < 0.6, np.pi / 2, np.arcsin(np.sqrt(rng.uniform(size=(8, 4)))))
    equal_rows = np.repeat(rng.normal(size=(4, 1)), 4, axis=1)  # every subject the same at every level
    return [rng.normal(size=(3, 4)), rng.normal(size=(4, 4)), ratings, ratings[:3], shift, same_pair,
            constant_column, limited, np.zeros((5, 4)), np.full((6, 4), 3.0), equal_rows,
            rng.integers(0, 3, size=(9, 4)).astype(float)]


@pytest.mark.parametrize("wilcoxon", [False, True])
def test_batch_tests_equal_the_reports_tests_at_the_edges(wilcoxon):
    rng = np.random.default_rng(11)
    levels = CONDITIONS
    for y in _edge_designs(rng):
        res = batch_tests(np.stack([y, y[::-1]]), levels, wilcoxon=wilcoxon)  # two studies in one batch
        for i, study in enumerate((y, y[::-1])):
            assert not res.fallback[i]
            mine = res.p[i].tolist() + res.effect[i].tolist()
            ref = _reference(study, levels, wilcoxon)
            assert all(_close(a, b) for a, b in zip(mine, ref, strict=True)), (study, mine, ref)


@pytest.mark.parametrize("k", [2, 3])
def test_batch_tests_equal_the_reports_tests_with_two_and_three_levels(k):
    rng = np.random.default_rng(k)
    levels = CONDITIONS[:k]
    ys = np.stack([rng.normal(size=(5, k)) + np.arange(k) * 0.3 for _ in range(4)])
    ys[1] = np.sqrt(rng.integers(0, 5, size=(5, k)))
    res = batch_tests(ys, levels, wilcoxon=True)
    for i, y in enumerate(ys):
        mine = res.p[i].tolist() + res.effect[i].tolist()
        assert all(_close(a, b) for a, b in zip(mine, _reference(y, levels, True), strict=True))


def test_all_equal_values_the_report_may_test_on_a_rounding_residue_are_left_to_it():
    # 15 × 4 copies of √3: their mean is not exactly √3, so the report's SS_total is not 0 and it tests noise
    y = np.full((15, 4), math.sqrt(3.0))
    res = batch_tests(y[None], CONDITIONS)
    assert res.fallback.tolist() == [True]
    exact = batch_tests(np.full((1, 15, 4), 3.0), CONDITIONS)  # an exact mean: undefined, as in the report
    assert not exact.fallback[0] and np.isnan(exact.p).all()
