"""``navstudy validate``: its arguments, the population's tables, tests and outputs (on canned trial results —
the trials themselves are the slow test), and the whole command once (slow)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from experiment import build_id
from experiment.app import validate_commands as v
from experiment.operators import Experience
from experiment.protocol import load_protocol


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="navstudy")
    v.register(p.add_subparsers(dest="command"))
    return p


def test_arguments_and_their_messages(capsys):
    a = _parser().parse_args(["validate"])
    assert a.seeds == [1, 2, 3] and a.participants == 10 and str(a.out) == "validation"
    a = _parser().parse_args(["validate", "--seeds", "4,7", "--participants", "3", "--out", "x"])
    assert a.seeds == [4, 7] and a.participants == 3
    for bad, msg in ((["--seeds", "1,x"], "whole numbers separated by commas"), (["--seeds", "2,2"], "each once"),
                     (["--participants", "2"], "≥ 3")):
        with pytest.raises(SystemExit):
            _parser().parse_args(["validate", *bad])
        assert msg in capsys.readouterr().err


LAMBDA = {"N": 30.0, "CG-N": 50.0, "CG-V": 44.0, "CG-H": 56.0}  # CG-V below CG-N: against the paper


def _canned(tasks: list, rng: np.random.Generator) -> list[dict]:
    """Outcomes in which N is slower and worse localised (and has more failed passes) than the CG conditions."""
    out = []
    for _who, scenario, condition, _ in tasks:
        n = condition == "N"
        pg = scenario == "power_grid"
        outcome = {"scenario": scenario, "condition": condition, "completed": True,
                   "completion_time_normalized": float(np.clip((0.8 if n else 0.6) + rng.normal(0, 0.05), 0, 1)),
                   "lambda_min_info_mean": LAMBDA[condition] + float(rng.normal(0, 2)),
                   "estimation_error_mean_m": 0.3 if n else 0.2}
        if not pg:
            est = 100
            real = int(85 if n else 97) + int(rng.integers(0, 3))
            outcome.update(tiles_estimated=est, tiles_real=real, tile_difference=est - real)
        e = Experience("power_grid" if pg else "monitoring", duration_s=outcome["completion_time_normalized"] * 90,
                       time_limit_s=90.0, finished=True, shown_done=4 if pg else 100, shown_total=4 if pg else 100,
                       failed_passes=3 if (n and pg) else 0)
        out.append({"outcome": outcome, "experience": e.to_dict()})
    return out


def test_a_population_is_tested_and_compared_with_the_paper(tmp_path):
    protocols = {name: load_protocol(name).text for name in v.SCENARIOS}
    tasks = v.population_tasks(1, 6, protocols, build_id())
    assert len(tasks) == 6 * 8 and len({t.seed for *_, t in tasks}) == 48
    assert all(t.operator_seed == t.seed ^ 0x5EED for *_, t in tasks)
    # the same person in every trial, different people differ
    by_who = {}
    for who, _, _, t in tasks:
        by_who.setdefault(who, set()).add(t.operator)
    assert all(len(s) == 1 for s in by_who.values()) and len({next(iter(s)) for s in by_who.values()}) == 6
    results = _canned(tasks, np.random.default_rng(0))
    trials, ratings = v.population_tables(1, tasks, results)
    assert len(trials) == 48 and len(ratings) == 48
    assert ratings.groupby(["participant", "scenario"])["preferred"].sum().eq(1).all()
    # failed passes frustrate: N is rated lower in #1 for most people (from their experience, not its label)
    pg = ratings[ratings["scenario"] == "power_grid"].pivot(index="participant", columns="condition", values="rating")
    assert (pg["N"] < pg["CG-N"]).sum() >= 4
    reports = v.population_results(trials, ratings)
    from analysis.report.paper import compare

    comps = compare(reports)
    verdicts = {c.test.id: c.verdict for c in comps}
    assert verdicts["1-lambda"] == "significant, another direction"  # CG-V > CG-N does not hold here
    assert verdicts["2-tiles"] == "replicated" and verdicts["1-time"] == "replicated"
    result = {"participants": 6, "seeds": [1], "build": "test",
              "populations": [{"seed": 1, "trials": trials.assign(seed=1), "ratings": ratings.assign(seed=1),
                               "reports": reports, "comparisons": comps}]}
    paths = v.write_outputs(tmp_path / "val", result)
    md = paths[0].read_text(encoding="utf-8")
    assert md.count("\n| #") == 7 and "**replicated**" in md and "F(3,27) = 8.143, p = 0.001" in md
    doc = json.loads(paths[1].read_text(encoding="utf-8"))
    assert [c["id"] for c in doc["populations"][0]["comparisons"]][:2] == ["1-time", "1-lambda"]
    assert paths[2].read_text().count("\n") == 49 and "rating" in paths[3].read_text().splitlines()[0]


@pytest.mark.slow
def test_the_command_runs_a_small_population(tmp_path, capsys):
    a = _parser().parse_args(["validate", "--seeds", "5", "--participants", "3", "--out", str(tmp_path / "v"),
                              "--cache", str(tmp_path / "cache"), "--workers", "2"])
    assert a.func(a) == 0
    md = (tmp_path / "v" / "validation.md").read_text(encoding="utf-8")
    assert md.count("\n| #") == 7 and "seed 5" in md
    assert "| #1 completion time |" in capsys.readouterr().out
