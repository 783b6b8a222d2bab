"""A simulated study reproduces the direction of the paper's results (Cognetti et al., RA-L 2020, Sec. V).

The slow test runs 10 simulated participants × the 4 conditions in both scenarios with the shipped
protocols (``protocols/power_grid.toml``, ``protocols/infrastructure_monitoring.toml``) and checks:

* both scenarios: the trial mean of λ_min(P⁻¹) is higher in each CG condition (CG-N, CG-V, CG-H) than in
  N for at least 7 of the 10 participants (the paper: F(3,27) = 52 and 110, CG > N);
* scenario #2: the mean over participants of ``tile_difference`` (tiles visited by the estimated robot
  minus by the real one) is smaller in each CG condition than in N (the paper: significant).

It prints the per-condition means (``pytest -m slow -s tests/test_paper_direction.py``). Participant p
is ``sample_operator_params(p)`` with operator seed p + 1000 and plant seed p, the same in every
condition (a within-subject design). Two worker processes; about 2–3 minutes on a laptop.

The fast test runs one short trial of each scenario and checks the outcome's keys and basic sanity.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import pytest

from experiment.devices import SimulatedDevice
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol
from experiment.trial import run_trial

CONDITIONS = ("N", "CG-N", "CG-V", "CG-H")
SCENARIOS = ("power_grid", "infrastructure_monitoring")
PARTICIPANTS = 10
OPERATOR = {"power_grid": "power_grid", "infrastructure_monitoring": "monitoring"}
COMMON = ("completion_time_normalized", "lambda_min_info_mean", "estimation_error_mean_m")
EXTRA = {
    "power_grid": ("switches_activated", "estimated_passes_without_activation"),
    "infrastructure_monitoring": ("tiles_estimated", "tiles_real", "tile_difference"),
}


def _trial(job: tuple[str, str, int]) -> tuple[str, str, int, dict, float]:
    scenario, condition, participant = job
    protocol = load_protocol(scenario)
    device = SimulatedDevice(sample_operator_params(participant), OPERATOR[scenario], participant + 1000)
    result = run_trial(protocol, condition, participant, device)
    return scenario, condition, participant, result.outcome, result.wall_seconds


def _study() -> dict[tuple[str, str, int], dict]:
    jobs = [(s, c, p) for s in SCENARIOS for p in range(PARTICIPANTS) for c in CONDITIONS]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_trial, jobs))
    wall = sum(r[4] for r in results)
    print(f"\n{len(results)} trials, {wall:.0f} s of trial wall time (2 workers)")
    return {(s, c, p): outcome for s, c, p, outcome, _ in results}


def _mean(values) -> float:
    values = list(values)
    return sum(values) / len(values)


@pytest.mark.slow
def test_simulated_study_reproduces_the_direction_of_the_paper():
    out = _study()
    failures = []
    for scenario in SCENARIOS:
        keys = COMMON + EXTRA[scenario]
        print(f"\n{scenario}: means over {PARTICIPANTS} participants")
        print("  " + " ".join(f"{k:>28s}" for k in ("condition",) + keys))
        for c in CONDITIONS:
            row = [_mean(out[(scenario, c, p)][k] for p in range(PARTICIPANTS)) for k in keys]
            print("  " + f"{c:>28s}" + " ".join(f"{v:28.3f}" for v in row))
        for c in CONDITIONS[1:]:
            wins = sum(
                out[(scenario, c, p)]["lambda_min_info_mean"] > out[(scenario, "N", p)]["lambda_min_info_mean"]
                for p in range(PARTICIPANTS)
            )
            print(f"  λ_min(P⁻¹) mean: {c} > N for {wins}/{PARTICIPANTS} participants")
            if wins < 7:
                failures.append(f"{scenario}: λ mean {c} > N for only {wins}/{PARTICIPANTS} participants")
    scenario = "infrastructure_monitoring"
    diff_n = _mean(out[(scenario, "N", p)]["tile_difference"] for p in range(PARTICIPANTS))
    for c in CONDITIONS[1:]:
        diff_c = _mean(out[(scenario, c, p)]["tile_difference"] for p in range(PARTICIPANTS))
        if not diff_c < diff_n:
            failures.append(f"{scenario}: mean tile_difference {c} = {diff_c:.2f} is not below N's {diff_n:.2f}")
    assert not failures, "\n".join(failures)


def test_one_short_trial_of_each_scenario_is_sane():
    for scenario, limit in (("power_grid", 8.0), ("infrastructure_monitoring", 10.0)):
        protocol = load_protocol(scenario)
        protocol = protocol.with_time_limit(limit)
        device = SimulatedDevice(sample_operator_params(3), OPERATOR[scenario], 1003)
        outcome = run_trial(protocol, "CG-H", 3, device).outcome
        for key in COMMON + EXTRA[scenario] + ("duration_s", "completed", "ended_by"):
            assert key in outcome, (scenario, key)
        assert 0.0 < outcome["duration_s"] <= limit + 1e-9
        assert 0.0 < outcome["completion_time_normalized"] <= 1.0
        assert math.isfinite(outcome["lambda_min_info_mean"]) and outcome["lambda_min_info_mean"] > 0.0
        assert 0.0 <= outcome["estimation_error_mean_m"] < 5.0
        if scenario == "power_grid":
            assert 0 <= outcome["switches_activated"] <= 4
        else:
            assert 0 <= outcome["tiles_real"] <= 100 and 0 <= outcome["tiles_estimated"] <= 100
            assert outcome["tile_difference"] == outcome["tiles_estimated"] - outcome["tiles_real"]


if __name__ == "__main__":  # pragma: no cover - a convenience: python tests/test_paper_direction.py
    test_simulated_study_reproduces_the_direction_of_the_paper()
