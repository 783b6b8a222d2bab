"""Sensor (eq. (7), weights W) and the EKF: exact zero-weight handling, SPD covariance, consistency (NEES)."""

import numpy as np
import pytest
from scipy.stats import chi2

from experiment.control.ekf import EKFState, lambda_min_information, nees, predict, update
from experiment.control.sensor_model import (
    SensorModel,
    distance_weight,
    distance_weight_derivative,
    measurement_jacobian,
    squared_distances,
)
from experiment.control.spline import SampledBasis, circle_through_pose, evaluate
from experiment.control.unicycle import unicycle_step, wrap_angle
from experiment.world.sensor import sense

SENSOR = SensorModel.paper()


def test_weight_is_one_below_d1_zero_above_d2_monotone_and_smooth():
    d = np.linspace(0, 4, 4001)
    w = distance_weight(d, 1.5, 2.5)
    assert np.all(w[d <= 1.5] == 1.0) and np.all(w[d >= 2.5] == 0.0)
    assert np.all(np.diff(w) <= 0)
    # derivative matches finite differences and is continuous (zero) at both thresholds
    h = 1e-6
    inner = d[(d > 1.51) & (d < 2.49)]
    fd = (distance_weight(inner + h, 1.5, 2.5) - distance_weight(inner - h, 1.5, 2.5)) / (2 * h)
    np.testing.assert_allclose(distance_weight_derivative(inner, 1.5, 2.5), fd, atol=1e-6)
    assert distance_weight_derivative(np.array([1.5, 2.5]), 1.5, 2.5) == pytest.approx([0, 0])


def test_measurement_jacobian_matches_finite_differences():
    p = np.array([0.3, -0.7])
    h = 1e-6
    fd = np.stack([(squared_distances(p + h * e, SENSOR.markers) - squared_distances(p - h * e, SENSOR.markers))
                   / (2 * h) for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(measurement_jacobian(p, SENSOR.markers)[:, :2], fd, atol=1e-6)


def test_marker_beyond_d2_contributes_exactly_nothing():
    rng = np.random.default_rng(1)
    state = EKFState(np.array([0.2, 0.1, 0.3]), np.diag([0.5, 0.4, 0.2]))
    z = squared_distances(state.q[:2], SENSOR.markers) + rng.standard_normal(4)
    w = np.array([1.0, 0.7, 0.0, 0.0])
    full = update(state, z, w, SENSOR.markers, SENSOR.r_diag)
    # the same update with the two zero-weight readings replaced by garbage (even inf) is identical
    z_bad = z.copy()
    z_bad[2:] = [np.nan, 1e300]
    other = update(state, z_bad, w, SENSOR.markers, SENSOR.r_diag)
    np.testing.assert_array_equal(full.P, other.P)
    np.testing.assert_array_equal(full.q, other.q)
    # and no reading at all leaves the state untouched
    same = update(state, z, np.zeros(4), SENSOR.markers, SENSOR.r_diag)
    assert same is state


def test_sensor_gives_no_reading_beyond_d2():
    rng = np.random.default_rng(0)
    z, w = sense(np.array([0.0, 2.0]), SENSOR.markers, SENSOR.r_diag, SENSOR.d1, SENSOR.d2, rng)
    # distance to (0, -2) is 4 m > D2: no reading; to (0, 2) it is 0
    assert np.isnan(z[2]) and w[2] == 0.0 and w[0] == 1.0


def _fixed_loop(length=10.0, centre=(0.0, 0.0)):
    basis = SampledBasis.build(12, 20.0, 64)
    X = circle_through_pose(basis, np.array([centre[0] + length / (2 * np.pi), centre[1], np.pi / 2]), length)
    return X


def _flat_inputs(X, s):
    d1, d2 = evaluate(X, 20.0, s, 1), evaluate(X, 20.0, s, 2)
    v2 = d1 @ d1
    return np.array([np.sqrt(v2), (d2[1] * d1[0] - d1[1] * d2[0]) / v2])


def test_covariance_stays_symmetric_positive_definite_over_400_s():
    # a loop that leaves every marker's range for part of the time (P grows there), 400 s at 20 Hz
    X = _fixed_loop(length=14.0, centre=(1.0, 0.5))
    rng = np.random.default_rng(3)
    dt, noise = 0.05, np.array([0.02, 0.02])
    q = np.array([1.0 + 14 / (2 * np.pi), 0.5, np.pi / 2])
    state = EKFState(q + [0.3, -0.2, 0.1], np.diag([0.5, 0.5, 0.2]))
    for k in range(8000):
        u = _flat_inputs(X, k * dt)
        q = unicycle_step(q, u + rng.standard_normal(2) * noise, dt)
        state = predict(state, u, dt, np.diag(noise**2))
        z, w = sense(q[:2], SENSOR.markers, SENSOR.r_diag, SENSOR.d1, SENSOR.d2, rng)
        state = update(state, z, w, SENSOR.markers, SENSOR.r_diag)
        assert np.array_equal(state.P, state.P.T)
        assert np.linalg.eigvalsh(state.P)[0] > 0
    assert lambda_min_information(state.P) > 0


def test_average_nees_lies_in_its_95_percent_chi2_band():
    """50 Monte-Carlo runs with process noise: the run-averaged NEES at checkpoints is in the χ² band.

    The prior is small enough for the EKF's linearisation to hold (σ ≈ 0.1 m, 0.07 rad): with the
    scenario's 1.5 m initial error a squared-distance EKF is biased for the first seconds, as any EKF is.
    """
    runs, dt, steps = 50, 0.05, 400
    X = _fixed_loop()
    noise = np.array([0.03, 0.03])
    P0 = np.diag([0.01, 0.01, 0.005])
    checkpoints = np.arange(40, steps + 1, 40)
    values = np.zeros((runs, checkpoints.size))
    for r in range(runs):
        rng = np.random.default_rng(100 + r)
        q = np.array([10 / (2 * np.pi), 0.0, np.pi / 2])
        q_hat = q + rng.multivariate_normal(np.zeros(3), P0)
        q_hat[2] = wrap_angle(q_hat[2])
        state = EKFState(q_hat, P0.copy())
        j = 0
        for k in range(1, steps + 1):
            u = _flat_inputs(X, (k - 1) * dt)
            q = unicycle_step(q, u + rng.standard_normal(2) * noise, dt)
            state = predict(state, u, dt, np.diag(noise**2))
            z, w = sense(q[:2], SENSOR.markers, SENSOR.r_diag, SENSOR.d1, SENSOR.d2, rng)
            state = update(state, z, w, SENSOR.markers, SENSOR.r_diag)
            if k == checkpoints[j]:
                values[r, j] = nees(q, state)
                j = min(j + 1, checkpoints.size - 1)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * runs) / runs
    anees = values.mean(axis=0)
    inside = (anees > lo) & (anees < hi)
    # each checkpoint is a 95 % test: allow one miss in ten, and the overall mean must be consistent
    assert inside.sum() >= checkpoints.size - 1, (anees, lo, hi)
    lo_all, hi_all = chi2.ppf([0.025, 0.975], 3 * values.size) / values.size
    assert lo_all < values.mean() < hi_all * 1.05, values.mean()
