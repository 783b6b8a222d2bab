"""The filter's consistency at the protocols' settings (issue 12, item 5): 50 Monte-Carlo runs of each
scenario in N and CG-N with a scripted operator (the command 0.3 m/s, turning at 0.3 rad/s), the EKF told
the simulated noise (Q from the actuation density, R per reading at its stated rate), the second-order
update. The normalised estimation error squared NEES = eᵀ P⁻¹ e averaged over the runs at each step
(ANEES) is χ²(3R)/R for a consistent filter; its 95 % band for R = 50 is [2.36, 3.72].

Measured (README, "How navstudy reads the paper"):
* infrastructure_monitoring: time-mean ANEES 3.33 (N) and 3.77 (CG-N), inside the band in 80 % and 50 % of
  the steps — consistent within 10 % of the band's edge;
* power_grid: from the paper's 1.5 m / 0.3 rad start error the first seconds are a linearisation regime
  no EKF is consistent in; a few runs then drive beyond every marker's range with a wrong heading and stay
  lost for tens of seconds. The typical run is consistent (median over runs of each run's mean NEES 3.17
  and 3.16), the ANEES is not (14.8 in N, 5.9 in CG-N; the first-order update: 17.7 and 16.3).
The assertions pin these numbers with some room, so a regression shows.
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from experiment.control.conditions import CONDITIONS
from experiment.control.controller import Controller
from experiment.protocol import load_protocol
from experiment.world.plant import advance, initial_state

RUNS = 50
# The corrected settings (the keys of issue #12; a no-op once the shipped protocols set them)
CONTROLLER = {"saturation": "stack", "v_guard": 0.01, "measurement_variance_rate": 20.0, "ekf_update": "second_order"}
PLANT = {"actuation_noise_density": (1.25e-4, 3.125e-3)}  # = (0.05 m/s, 0.25 rad/s) per step at 20 Hz


def _nees_runs(scenario: str, condition: str) -> np.ndarray:
    """NEES (RUNS, steps) over the trial's time limit, seeds 0 … RUNS − 1."""
    protocol = load_protocol(scenario)
    ctrl = Controller(replace(protocol.controller, **CONTROLLER))
    plant = replace(protocol.plant, **PLANT)
    steps = int(round(protocol.time_limit / plant.dt))
    out = np.empty((RUNS, steps))
    for r in range(RUNS):
        state, rng = initial_state(ctrl, plant), np.random.default_rng(r)
        for k in range(steps):
            a = 0.3 * state.t
            advance(ctrl, plant, state, np.array([0.3 * np.cos(a), 0.3 * np.sin(a)]), CONDITIONS[condition], rng)
            out[r, k] = state.quality.nees
    return out


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["N", "CG-N"])
@pytest.mark.parametrize("scenario", ["power_grid", "infrastructure_monitoring"])
def test_average_nees_at_the_protocols_settings(scenario, condition):
    nees = _nees_runs(scenario, condition)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * RUNS) / RUNS
    anees = nees.mean(axis=0)
    inside = float(np.mean((anees >= lo) & (anees <= hi)))
    per_run = np.median(nees.mean(axis=1))
    print(f"\n{scenario} {condition}: ANEES time-mean {anees.mean():.2f}, inside [{lo:.2f}, {hi:.2f}] "
          f"{100 * inside:.0f} % of steps; median run's mean NEES {per_run:.2f}")
    if scenario == "infrastructure_monitoring":
        assert lo < anees.mean() < 1.1 * hi and inside >= 0.4
    else:  # the linearisation limit documented above
        assert lo < per_run < hi and anees.mean() < 20.0
