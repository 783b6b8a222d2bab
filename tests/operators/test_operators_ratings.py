"""Ratings from experience: the simulated participant's questionnaire answers follow from what happened
to them (failed passes, time, guidance felt as help or as a fight) through the stated model — never from
the condition's name."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from experiment.operators import (
    RATER_SPECS,
    Experience,
    ExperienceRecorder,
    Observation,
    OperatorParams,
    RaterParams,
    SimulatedOperator,
    experienced_score,
    rate_session,
    rater_seed,
    sample_rater_params,
)
from experiment.operators.experience import FORCE_FELT_N, HOLD_SPEED

BASE = Experience("power_grid", duration_s=60.0, time_limit_s=90.0, finished=True, shown_done=4, shown_total=4)
QUIET = RaterParams(noise_sd=0.0)


def test_the_condition_label_is_not_an_input():
    # the same experience under any label: the same rating, and the tie goes to the same (higher x) one
    exp = {"power_grid": {"N": BASE, "CG-H": BASE, "X": BASE}}
    ratings, _ = rate_session(exp, QUIET, 0)
    assert len(set(ratings["power_grid"].values())) == 1
    # and relabelling permutes nothing but the keys
    a, _ = rate_session({"s": {"N": BASE, "CG-V": replace(BASE, failed_passes=2)}}, QUIET, 0)
    b, _ = rate_session({"s": {"CG-V": BASE, "N": replace(BASE, failed_passes=2)}}, QUIET, 0)
    assert a["s"]["N"] == b["s"]["CG-V"] and a["s"]["CG-V"] == b["s"]["N"]


def test_score_follows_the_stated_model_exactly():
    r = RaterParams(w_progress=4.0, w_time=2.0, w_unfinished=1.0, w_fail=0.5, guidance_credit=1.0, style=0.5,
                    w_agreement=2.0)
    e = replace(BASE, duration_s=90.0, finished=False, shown_done=3, failed_passes=6, force_felt_s=45.0,
                force_along_n=1.0, force_against_n=3.5)
    expected = 4.0 * (0.75 - 1) - 2.0 * (1.0 - 0.5) - 1.0 - 0.5 * 4 + 0.5 * (1.0 + 0.5) + 0.5 * 2.0 * (1.0 - 3.5) / 5.0
    assert experienced_score(e, r) == pytest.approx(expected, abs=1e-12)
    e = replace(BASE, arrow_visible_s=30.0, arrow_heeded_s=15.0, arrow_agreement=-0.4)
    expected = 4.0 * 0 - 2.0 * (60 / 90 - 0.5) + 0.5 * (1.0 - 0.5) + 0.25 * 2.0 * -0.4
    assert experienced_score(e, r) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(("worse", "what"), [
    (dict(failed_passes=3), "failed passes"),
    (dict(duration_s=85.0), "more of the time limit used"),
    (dict(finished=False, shown_done=3), "not finished"),
    (dict(force_felt_s=60.0, force_against_n=4.0), "a force fighting the hand (for someone who credits it 0)"),
])
def test_what_frustrates_lowers_the_rating(worse, what):
    r = replace(QUIET, guidance_credit=0.0, style=0.0)
    assert experienced_score(replace(BASE, **worse), r) < experienced_score(BASE, r), what


def test_guidance_is_rated_by_the_attitude_towards_it():
    felt = replace(BASE, force_felt_s=60.0, force_along_n=1.0, force_against_n=1.0)
    seen = replace(BASE, arrow_visible_s=60.0, arrow_heeded_s=40.0, arrow_agreement=0.0)
    likes_force = replace(QUIET, guidance_credit=1.0, style=1.5)
    likes_arrow = replace(QUIET, guidance_credit=1.0, style=-1.5)
    dislikes = replace(QUIET, guidance_credit=-1.0, style=0.0)
    s = experienced_score
    assert s(felt, likes_force) > s(BASE, likes_force) > s(seen, likes_force)
    assert s(seen, likes_arrow) > s(BASE, likes_arrow) > s(felt, likes_arrow)
    assert s(felt, dislikes) < s(BASE, dislikes) and s(seen, dislikes) < s(BASE, dislikes)


def test_ratings_are_on_the_scale_and_the_preferred_is_the_top_rating():
    rng = np.random.default_rng(3)
    for i in range(50):
        rater = sample_rater_params(rater_seed(i))
        per = {c: replace(BASE, failed_passes=int(rng.integers(0, 5)), duration_s=float(rng.uniform(20, 90)))
               for c in ("N", "CG-N", "CG-V", "CG-H")}
        ratings, pref = rate_session({"power_grid": per}, rater, i)
        vals = ratings["power_grid"]
        assert all(isinstance(v, int) and 0 <= v <= 10 for v in vals.values())
        assert vals[pref["power_grid"]] == max(vals.values())


def test_attitudes_follow_their_distributions():
    draws = [sample_rater_params(rater_seed(i)) for i in range(2000)]
    for name, spec in RATER_SPECS.items():
        v = np.array([getattr(d, name) for d in draws])
        assert v.min() >= spec.lo and v.max() <= spec.hi and v.std() > 0, name
        assert spec.source, name
    credit = np.array([d.guidance_credit for d in draws])
    # the paper's "two users out of ten" judged guidance not useful: P(credit < 0) = Φ(−1/1.2) = 0.20
    assert 0.17 < np.mean(credit < 0) < 0.23
    assert sample_rater_params(rater_seed(5)) == sample_rater_params(rater_seed(5))
    assert sample_rater_params(rater_seed(5), style=0.0).baseline == sample_rater_params(rater_seed(5)).baseline
    with pytest.raises(ValueError, match="unknown rater parameter"):
        sample_rater_params(1, kindness=1.0)


def test_experience_round_trips_through_json():
    e = replace(BASE, failed_passes=2, force_felt_s=3.5, force_against_n=0.25)
    assert Experience.from_dict(json.loads(json.dumps(e.to_dict()))) == e
    assert Experience.from_dict({**e.to_dict(), "from_a_newer_version": 1}) == e


def test_recorder_counts_force_as_help_or_fight_and_holding_still_as_fight():
    rec = ExperienceRecorder("monitoring", 400.0)
    rec.see(0.0, 1.0, None)
    rec.force(2.0, 0.0, 0.3, 0.0, 1.0)  # along the intended motion
    rec.force(-1.0, 0.0, 0.3, 0.0, 1.0)  # against it
    rec.force(0.0, 1.5, HOLD_SPEED / 2, 0.0, 1.0)  # holding still: the push moves the hand off the point
    rec.force(FORCE_FELT_N / 2, 0.0, 0.3, 0.0, 1.0)  # not felt
    e = rec.summary()
    assert e.force_felt_s == 3.0
    assert e.force_along_n == pytest.approx(2.0 / 3) and e.force_against_n == pytest.approx(2.5 / 3)
    assert e.time_limit_s == 400.0 and e.duration_s == 1.0


def test_a_simulated_trial_with_an_offset_estimate_is_experienced_as_failed_passes():
    from experiment.world.scenarios import PowerGridState

    ring = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 64, endpoint=False)),
                            np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False))])
    o = SimulatedOperator(OperatorParams(noise_const=0.0, noise_sdn=0.0), "power_grid", np.random.default_rng(1))
    sc = PowerGridState()
    p, dt, t = np.array([1.0, 1.0]), 0.01, 0.0
    off = np.array([0.0, 0.5])  # the real robot is 0.5 m beside what the operator sees
    while t < 30.0:
        ob = Observation.build(t, dt, np.array([p[0], p[1], 0.0]), p, ring + p, sc.display(), time_left=30.0 - t)
        pn = p + o.act(ob).u_h * dt
        t += dt
        sc.step(t, p + off, pn + off, p, pn)
        p = pn
    e = o.experience()
    assert e.failed_passes == o.total_failed_passes >= 3
    assert not e.finished and e.shown_total == 4 and e.shown_done == int(sc.activated.sum())
    assert e.time_limit_s == pytest.approx(30.0) and e.time_used == pytest.approx(1.0)
    assert experienced_score(e, QUIET) < experienced_score(BASE, QUIET)
