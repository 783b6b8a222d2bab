"""The speed cap respects the stack ("stack" rule): speed is taken from the lowest priority first, and the
rates of every task above the one scaled are unchanged — on the scenarios' own simulated operators, and
on random levels."""

from dataclasses import replace

import numpy as np
import pytest

import experiment.trial as trial
from experiment.control.controller import Controller, ControllerState
from experiment.control.ekf import information
from experiment.control.saturation import fastest_point, largest_feasible_scale, stack_saturation, uniform_saturation
from experiment.devices import SimulatedDevice
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol
from experiment.world.plant import advance

OPERATOR = {"power_grid": "power_grid", "infrastructure_monitoring": "monitoring"}


class _Recording(Controller):
    """The protocol's controller with the "stack" rule; keeps the inputs of every step."""

    def __init__(self, config):
        super().__init__(replace(config, saturation="stack"))
        self.calls = []


def _recorded_trial(monkeypatch, scenario: str, condition: str, seconds: float) -> _Recording:
    """A trial whose every control step's inputs (the state stepped from, q̂, P⁻¹, u_h) are kept."""
    made = []
    monkeypatch.setattr(trial, "Controller", lambda config: made.append(_Recording(config)) or made[-1])

    def recording_advance(controller, plant, state, u_h, condition, rng):
        X, usr_d = state.ctrl.control_points, state.ctrl.usr_desired
        advance(controller, plant, state, u_h, condition, rng)
        controller.calls.append((ControllerState(X, state.ctrl.s, usr_d), state.ekf.q.copy(), information(state.ekf),
                                 np.array(u_h), condition))
        return state

    monkeypatch.setattr(trial, "advance", recording_advance)
    protocol = load_protocol(scenario).with_time_limit(seconds)
    trial.run_trial(protocol, condition, 2, SimulatedDevice(sample_operator_params(2), OPERATOR[scenario], 1002))
    return made[0]


@pytest.mark.parametrize(("scenario", "condition", "seconds"), [
    ("power_grid", "N", 40.0), ("power_grid", "CG-H", 40.0), ("infrastructure_monitoring", "CG-H", 120.0)])
def test_with_the_caps_active_the_tasks_above_the_scaled_one_keep_their_rates(monkeypatch, scenario, condition,
                                                                              seconds):
    ctrl = _recorded_trial(monkeypatch, scenario, condition, seconds)
    scaled = {k: 0 for k in range(1, 6)}
    uniform_change = 0.0  # what the "uniform" rule would have done to the coherency task's rate
    for state, q_hat, P_inv, u_h, cond in ctrl.calls:
        rates = ctrl.rates(state, q_hat, P_inv, u_h, cond)
        if rates.cap_task == 0:
            continue
        scaled[rates.cap_task] += 1
        assert fastest_point(rates.u) <= ctrl.config.point_rate_max * (1 + 1e-12)
        free = rates.levels.sum(axis=0)
        tasks, _ = ctrl.task_terms(state, q_hat, np.zeros(3), u_h)
        J1 = tasks[0].jacobian
        uniform = uniform_saturation(free, ctrl.config.point_rate_max)[0]
        uniform_change = max(uniform_change, float(np.abs(J1 @ uniform - J1 @ free).max()))
        for number in rates.level_tasks:
            if number >= rates.cap_task:
                continue
            J = tasks[number - 1].jacobian
            want = J @ free
            np.testing.assert_allclose(J @ rates.u, want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()),
                                       err_msg=f"task {number} changed when the cap scaled task {rates.cap_task}")
    # the caps were active, and below the coherency task (the test checked something)
    assert sum(scaled.values()) >= 10 and sum(scaled[k] for k in (3, 4, 5)) >= 5, scaled
    assert uniform_change > 1e-2  # slowing the whole u_c would have changed the coherency task's rate


def _random_levels(rng, k=4, n=24):
    return rng.normal(0, 1, (k, n)) * np.array([0.3, 0.5, 1.0, 1.5])[:k, None]


@pytest.mark.parametrize("seed", range(20))
def test_the_stack_rule_meets_the_cap_with_the_least_taken_from_the_lowest_levels(seed):
    rng = np.random.default_rng(seed)
    levels = _random_levels(rng)
    u = levels.sum(axis=0)
    cap = float(rng.uniform(0.2, 1.0)) * fastest_point(u)
    numbers = np.array([1, 3, 4, 5])
    out, task, alpha = stack_saturation(levels, numbers, u, cap)
    assert fastest_point(out) <= cap * (1 + 1e-12)
    k = int(np.flatnonzero(numbers == task)[0])
    base = levels[:k].sum(axis=0)
    np.testing.assert_allclose(out, base + alpha * levels[k], atol=1e-12)  # everything below k is dropped
    assert fastest_point(base) <= cap  # the levels above the scaled one are kept whole …
    if k + 1 < len(levels):  # … and only because the next lower level alone could not be kept
        assert fastest_point(base + levels[k]) > cap
    if alpha < 1:  # α is the largest scale that meets the cap
        assert fastest_point(base + min(alpha + 1e-9, 1.0) * levels[k]) > cap * (1 - 1e-12)


def test_the_largest_feasible_scale_is_the_boundary_and_uniform_keeps_the_direction():
    rng = np.random.default_rng(1)
    base, step = rng.normal(0, 0.2, 24), rng.normal(0, 1, 24)
    cap = 1.0
    alpha = largest_feasible_scale(base, step, cap)
    assert 0 < alpha < 1 and fastest_point(base + alpha * step) == pytest.approx(cap, rel=1e-12)
    assert largest_feasible_scale(base, 0.01 * step, cap) == 1.0
    u = rng.normal(0, 2, 24)
    out, task, scale = uniform_saturation(u, 0.5)
    assert task == 1 and fastest_point(out) == pytest.approx(0.5) and np.allclose(out / scale, u)
    same, task, scale = uniform_saturation(0.01 * u, 0.5)
    assert task == 0 and scale == 1.0 and np.array_equal(same, 0.01 * u)
