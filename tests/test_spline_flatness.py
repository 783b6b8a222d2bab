"""Closed B-spline (eq. (3)) and the unicycle flat map (Section V)."""

import numpy as np
import pytest

from experiment.control.flatness import angular_rate, heading, speed
from experiment.control.spline import SampledBasis, basis_matrix, basis_rows, circle_through_pose, evaluate

N, T = 10, 20.0


@pytest.fixture
def control_points():
    rng = np.random.default_rng(7)
    angles = np.linspace(0, 2 * np.pi, N, endpoint=False)
    radius = 1.5 + 0.3 * rng.standard_normal(N)
    return np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)


def test_derivatives_match_central_differences(control_points):
    s = np.linspace(0, T, 97, endpoint=False) + 0.013
    h = 1e-5
    for d in (1, 2):
        analytic = evaluate(control_points, T, s, d)
        numeric = (evaluate(control_points, T, s + h, d - 1) - evaluate(control_points, T, s - h, d - 1)) / (2 * h)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6)


def test_curve_and_two_derivatives_are_continuous_across_the_seam(control_points):
    eps = 1e-9
    for d in range(3):
        before = evaluate(control_points, T, T - eps, d)
        after = evaluate(control_points, T, eps, d)
        np.testing.assert_allclose(before, after, atol=1e-6)
        # and across every inner knot
        for j in range(1, N):
            knot = j * T / N
            np.testing.assert_allclose(
                evaluate(control_points, T, knot - eps, d), evaluate(control_points, T, knot + eps, d), atol=1e-6
            )


def test_basis_is_a_partition_of_unity_and_rows_agree():
    s = np.linspace(-3, 2 * T, 50)
    np.testing.assert_allclose(basis_matrix(N, T, s).sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(basis_matrix(N, T, s, 1).sum(axis=1), 0.0, atol=1e-12)
    for si in s:
        np.testing.assert_allclose(basis_rows(N, T, si), [basis_matrix(N, T, si, d) for d in range(3)], atol=1e-12)


def test_length_and_centroid_against_dense_quadrature(control_points):
    basis = SampledBasis.build(N, T, 64)
    d1 = basis.b1 @ control_points
    v = np.linalg.norm(d1, axis=1)
    length = basis.ds * v.sum()
    cen = (v @ (basis.b0 @ control_points)) / v.sum()
    # reference: arc length of a densely sampled polyline (independent of the basis derivative)
    dense = evaluate(control_points, T, np.linspace(0, T, 200_001))
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    ref_length = seg.sum()
    mid = 0.5 * (dense[1:] + dense[:-1])
    ref_centroid = (seg @ mid) / seg.sum()
    # 64 samples of a C² curve: the periodic rectangle rule is accurate to a few 1e-6 here
    assert length == pytest.approx(ref_length, rel=1e-5)
    np.testing.assert_allclose(cen, ref_centroid, atol=1e-5)


def test_circle_run_at_speed_v_turns_at_v_over_r():
    # a cubic B-spline only approximates a circle: with 32 control points its curvature is within 0.4 %
    basis = SampledBasis.build(32, T, 64)
    length = 10.0
    X = circle_through_pose(basis, np.array([0.3, -0.2, 0.4]), length)
    s = np.linspace(0, T, 50, endpoint=False)
    d1, d2 = evaluate(X, T, s, 1), evaluate(X, T, s, 2)
    v, w = speed(d1), angular_rate(d1, d2)
    r = length / (2 * np.pi)
    np.testing.assert_allclose(v, length / T, rtol=2e-3)
    np.testing.assert_allclose(w, v / r, rtol=5e-3)
    # and the circle starts at the pose with the pose's heading
    np.testing.assert_allclose(evaluate(X, T, 0.0), [0.3, -0.2], atol=5e-3)
    assert heading(evaluate(X, T, 0.0, 1)) == pytest.approx(0.4, abs=5e-3)


def test_too_few_control_points_is_refused():
    with pytest.raises(ValueError, match="at least 4 control points"):
        SampledBasis.build(3, T, 16)
