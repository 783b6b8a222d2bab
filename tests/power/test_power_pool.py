"""The pool's metrics-only trials, studies formed from it with a Williams plan, and the report's tests on
them."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from powerkit import short_pool, thread_engine

from analysis.report.measures import metric_specs
from analysis.report.results import analyse_metric, metric_data
from experiment.app.demo import person_seed
from experiment.app.engine import Job, content_key
from experiment.app.pool import build_pool, metrics_trial, pool_ratings, pool_tasks
from experiment.app.studies import draw_study, form_study, questionnaires_of, simulate_studies, study_tests
from experiment.devices import SimulatedDevice
from experiment.log.metrics import compute_metrics
from experiment.log.reader import read_log
from experiment.operators.experience import Experience
from experiment.operators.ratings import rate_session, rater_seed, sample_rater_params
from experiment.protocol import parse_protocol
from experiment.trial import run_trial
from participants.counterbalance import derive_seed, make_plans


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pool")
    return short_pool(tmp, 5), tmp / "cache"


def test_a_metrics_only_trial_has_the_metrics_the_report_recomputes_from_the_file(tmp_path: Path, pool):
    spec = pool[0].spec
    who, scenario, condition, task = pool_tasks(spec)[5]
    outcome = metrics_trial(task)
    protocol = parse_protocol(task.protocol_text)
    kind = "power_grid" if protocol.scenario == "power_grid" else "monitoring"
    device = SimulatedDevice(task.operator, kind, task.operator_seed)
    path = run_trial(protocol, condition, task.seed, device, out=tmp_path / "t.mcap", fsync=False).path
    recomputed = compute_metrics(read_log(path)).values
    for name in ("completion_time_normalized", "lambda_min_info_mean", "tiles_real", "tile_difference",
                 "switches_activated"):
        if name in outcome:
            assert recomputed[name] == pytest.approx(outcome[name], rel=1e-6, abs=1e-9), name
    row = pool[0].trials.query("participant == @who and scenario == @scenario and condition == @condition")
    assert row["lambda_min_info_mean"].item() == outcome["lambda_min_info_mean"]  # the pool holds that outcome


def test_a_study_takes_distinct_participants_in_a_fresh_williams_plan(pool):
    p = pool[0]
    people = list(dict.fromkeys(p.trials["participant"]))
    members, plan_seed = draw_study(len(people), 4, 11, 0)
    assert len(set(members)) == 4 and draw_study(len(people), 4, 11, 0) == (members, plan_seed)
    assert draw_study(len(people), 4, 11, 1) != (members, plan_seed)
    scenarios, conditions = [s for s, _ in p.spec.scenarios], list(p.spec.conditions)
    trials, ratings = form_study(p.trials, p.ratings, people, members, scenarios, conditions, plan_seed)
    assert sorted(set(trials["participant"])) == ["P01", "P02", "P03", "P04"] and len(trials) == 32
    plans = make_plans(4, scenarios, conditions, "williams", plan_seed)
    for plan in plans:
        mine = trials[trials["participant"] == f"P{plan.plan_index:02d}"].sort_values("position")
        assert list(zip(mine["scenario"], mine["condition"], strict=True)) == [(s, c) for s, _, c in plan.trials()]
    # P01 is the first drawn pool participant, with that participant's own trials and ratings
    first = p.trials[p.trials["participant"] == people[members[0]]].set_index(["scenario", "condition"])
    again = trials[trials["participant"] == "P01"].set_index(["scenario", "condition"])
    assert again.loc[first.index, "lambda_min_info_mean"].tolist() == first["lambda_min_info_mean"].tolist()
    assert len(ratings) == 4 * 8


def _p(x):
    return math.nan if x is None else x


def test_study_tests_give_the_reports_p_values(pool):
    p = pool[0]
    people = list(dict.fromkeys(p.trials["participant"]))
    scenarios = [s for s, _ in p.spec.scenarios]
    members, plan_seed = draw_study(len(people), 5, 3, 0)
    trials, ratings = form_study(p.trials, p.ratings, people, members, scenarios, list(p.spec.conditions), plan_seed)
    rows = pd.DataFrame(study_tests(trials, ratings, scenarios, wilcoxon=True),
                        columns=["scenario", "metric", "test", "a", "b", "p", "effect"])
    lean = pd.DataFrame(study_tests(trials, ratings, scenarios), columns=rows.columns)
    assert set(lean["test"]) == {"anova", "friedman", "ttest"}
    q = questionnaires_of(ratings)
    computed = 0
    for s in scenarios:
        for spec in metric_specs(s, trials):
            mine = rows[(rows.scenario == s) & (rows.metric == spec.name)]
            assert list(mine["test"]) == ["anova", "friedman"] + ["ttest"] * 6 + ["wilcoxon"] * 6
            rep = analyse_metric(spec, metric_data(spec, s, trials, q))  # what `navstudy report` prints
            if "error" in rep:
                assert mine["p"].isna().all()
                continue
            computed += 1
            expected = [rep["anova"]["reported"]["p"], rep["friedman"]["p"]]
            expected += [_p(r["p_bonf"]) for r in rep["posthoc"]] + [_p(r["p_bonf"]) for r in rep["wilcoxon"]]
            assert mine["p"].tolist() == pytest.approx([_p(x) for x in expected], rel=1e-12, nan_ok=True)
            assert mine.loc[mine.test == "anova", "effect"].item() == pytest.approx(rep["anova"]["np2"], rel=1e-12)
    assert computed >= 3


def test_simulated_studies_are_cached_in_batches(pool):
    p, cache = pool
    with thread_engine(cache) as engine:
        table = simulate_studies(engine, p, [3, 5], 2, seed=1, batch=1)
        assert engine.stats.computed["studies"] == 4  # sizes 3 and 5 × studies 0 and 1
    assert sorted(set(table["n"])) == [3, 5] and set(table["study"]) == {0, 1}
    with thread_engine(cache) as engine:
        more = simulate_studies(engine, p, [3, 5], 3, seed=1, batch=1)
        assert (engine.stats.cached["studies"], engine.stats.computed["studies"]) == (4, 2)  # 0 and 1 kept
    kept = more[more.study < 2].reset_index(drop=True)
    assert kept.equals(table.reset_index(drop=True))
    bigger = replace(p.spec, size=6)
    assert bigger.key == p.spec.key  # the population, not its size, names the pool


def _table(ratings: pd.DataFrame, who: str, column: str = "rating") -> dict:
    mine = ratings[ratings["participant"] == who]
    return {s: dict(zip(part["condition"], part[column].astype(int), strict=True))
            for s, part in mine.groupby("scenario")}


def test_the_pools_experiences_are_what_the_simulated_device_lived_through(pool):
    p = pool[0]
    who, scenario, condition, task = pool_tasks(p.spec)[13]
    protocol = parse_protocol(task.protocol_text)
    device = SimulatedDevice(task.operator, protocol.kind.kind, task.operator_seed)
    run_trial(protocol, condition, task.seed, device, out=None)
    assert p.experiences[who][scenario][condition] == device.experience()
    assert {len(per) for s in p.experiences.values() for per in s.values()} == {4}


def test_the_pools_ratings_are_rate_session_of_each_participants_experiences(pool):
    """As navstudy demo's answer_from_experience: attitudes from rater_seed(person_seed), the noise seeded by
    derive_seed("ratings", seed, pseudonym), the questionnaire's scale."""
    p = pool[0]
    assert list(p.experiences) == [f"SIM{i:04d}" for i in range(1, 6)]
    for who, lived in p.experiences.items():
        rater = sample_rater_params(rater_seed(person_seed(p.spec.seed, who)))
        rng = np.random.default_rng(derive_seed("ratings", p.spec.seed, who))
        ratings, preferred = rate_session(lived, rater, rng, p.spec.rating_scale)
        assert _table(p.ratings, who) == ratings
        assert {s: [c for c, v in per.items() if v] for s, per in _table(p.ratings, who, "preferred").items()} == {
            s: [c] for s, c in preferred.items()}
    assert p.ratings["rating"].nunique() > 2  # not a constant


def test_a_conditions_label_alone_cannot_move_the_ratings(pool):
    p = pool[0]
    # new names in the same sorted order (the noise is drawn in that order): the same ratings
    rename = dict(zip(sorted(p.spec.conditions), ("c1", "c2", "c3", "c4"), strict=True))
    relabelled = {who: {s: {rename[c]: e for c, e in per.items()} for s, per in lived.items()}
                  for who, lived in p.experiences.items()}
    again = pool_ratings(p.spec, relabelled)
    assert again["rating"].tolist() == p.ratings["rating"].tolist()
    assert set(again["condition"]) == {"c1", "c2", "c3", "c4"}
    # what was lived moves them: every condition lived as N was, then the same with the task done quickly
    flat = {who: {s: {c: per["N"] for c in per} for s, per in lived.items()} for who, lived in p.experiences.items()}
    same = pool_ratings(p.spec, flat)
    best = {who: {s: {c: replace(e, shown_done=e.shown_total, finished=True, duration_s=0.1 * e.time_limit_s)
                      for c, e in per.items()} for s, per in lived.items()} for who, lived in flat.items()}
    assert pool_ratings(p.spec, best)["rating"].mean() > same["rating"].mean()


def test_an_old_pool_is_not_reused_with_the_experience_model(pool, tmp_path: Path):
    p = pool[0]
    spec = replace(p.spec, size=1)
    old_key = content_key("pool", {  # the key of the pool rated by the old, performance-based model
        "scenarios": [list(s) for s in spec.scenarios], "conditions": list(spec.conditions), "seed": int(spec.seed),
        "operator_overrides": [], "rating_scale": list(spec.rating_scale), "build": spec.build})
    assert spec.key != old_key
    with thread_engine(tmp_path / "cache") as engine:  # a cache holding the metrics-only trials only
        engine.run("trial", [Job(t.key(), metrics_trial, (t,)) for *_, t in pool_tasks(spec)])
        fresh = build_pool(engine, spec)
    assert (fresh.computed, fresh.cached) == (8, 0)  # their results lack the experience: run again
    assert isinstance(fresh.experiences["SIM0001"]["power_grid"]["N"], Experience)
