"""Noise given as densities: the simulated world does not depend on the control rate (issue 12, item 4)."""

import numpy as np
import pytest

from experiment.control.controller import Controller, ControllerConfig
from experiment.control.ekf import EKFState, update
from experiment.control.spline import circle_through_pose
from experiment.world.plant import PlantConfig
from experiment.world.robot import heading_drift_std, move
from experiment.world.sensor import sense

DENSITY = (1.25e-4, 3.125e-3)  # m²/s, rad²/s: (0.05 m/s, 0.25 rad/s) per step at 20 Hz
RUNS, SECONDS = 800, 10.0


def _heading_spread(plant: PlantConfig, seed: int) -> float:
    """Spread of the real robot's heading after SECONDS of a constant command, over RUNS robots."""
    rng = np.random.default_rng(seed)
    steps = int(round(SECONDS / plant.dt))
    u, std = np.array([0.5, 0.2]), plant.noise_std()
    final = np.empty(RUNS)
    for r in range(RUNS):
        q = np.zeros(3)
        for _ in range(steps):
            q = move(q, u, plant.dt, std, rng)
        final[r] = q[2]
    drift = np.angle(np.exp(1j * (final - u[1] * SECONDS)))
    return float(drift.std(ddof=1))


def test_a_density_gives_the_same_heading_drift_at_20_and_100_hz():
    expected = heading_drift_std(DENSITY[1], SECONDS)  # √(q_ω t) = 0.177 rad
    se = expected / np.sqrt(2 * (RUNS - 1))  # Monte-Carlo standard error of a sample std
    at20 = _heading_spread(PlantConfig(dt=0.05, actuation_noise_density=DENSITY), 1)
    at100 = _heading_spread(PlantConfig(dt=0.01, actuation_noise_density=DENSITY), 2)
    assert abs(at20 - expected) < 4 * se, (at20, expected, se)
    assert abs(at100 - expected) < 4 * se, (at100, expected, se)
    assert abs(at20 - at100) < 4 * np.sqrt(2) * se
    # the per-step σ of older protocols drifts as √dt: at 100 Hz the same σ is √5 times less drift
    old100 = _heading_spread(PlantConfig(dt=0.01, actuation_noise_std=(0.05, 0.25)), 3)
    assert old100 < 0.5 * expected


def test_at_20_hz_the_density_is_the_old_per_step_noise():
    np.testing.assert_allclose(PlantConfig(dt=0.05, actuation_noise_density=DENSITY).noise_std(), [0.05, 0.25])
    assert np.array_equal(PlantConfig(dt=0.05, actuation_noise_std=(0.05, 0.25)).noise_std(), [0.05, 0.25])
    with pytest.raises(ValueError, match="actuation_noise_density must be two variances per second"):
        PlantConfig(actuation_noise_density=(-1.0, 0.0))


def _config(rate: float, variance_rate: float | None) -> ControllerConfig:
    return ControllerConfig(measurement_rate=rate, measurement_variance_rate=variance_rate)


def test_a_stated_variance_rate_gives_the_same_information_per_second():
    """R is the variance of one reading at 20 Hz: at 100 Hz a reading has 5 R, so the Gramian (eq. (4)) and
    the filter's information after a second of readings are the same at both rates."""
    at20, at100 = Controller(_config(20.0, 20.0)), Controller(_config(100.0, 20.0))
    np.testing.assert_allclose(at100.reading_variance, 5.0 * at20.reading_variance)
    X = circle_through_pose(at20.basis, np.array([0.3, -0.2, 0.4]), 10.0)
    P_inv = np.diag([2.0, 3.0, 1.0])
    b = at20.rows(1.0)[0]
    g20, g100 = at20.log_schatten_and_gradient(X, b, P_inv), at100.log_schatten_and_gradient(X, b, P_inv)
    assert g20[0] == pytest.approx(g100[0], rel=1e-12)
    np.testing.assert_allclose(g20[1], g100[1], rtol=1e-10, atol=1e-12)
    infos = []
    for ctrl, n in ((at20, 20), (at100, 100)):  # a robot standing still, a second of noise-free readings
        sensor, state = ctrl.config.sensor, EKFState(np.array([0.5, 0.4, 0.1]), np.diag([1.0, 1.0, 0.25]))
        for _ in range(n):
            z, w = sense(state.q[:2], sensor.markers, np.zeros(4), sensor.d1, sensor.d2, np.random.default_rng(0))
            state = update(state, z, w, sensor.markers, ctrl.reading_variance)
        infos.append(state.info)
    np.testing.assert_allclose(infos[0], infos[1], rtol=1e-10)
    # without the key, R is per reading at any rate (older logs): 100 Hz then has five times the information
    assert np.array_equal(Controller(_config(100.0, None)).reading_variance, at20.config.sensor.r_diag)
