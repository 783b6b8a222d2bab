"""Constructibility Gramian (eq. (4)), the Riccati claim of Section III-A, Schatten norm, analytic gradient."""

from decimal import Decimal, getcontext

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from experiment.control.controller import Controller, ControllerConfig
from experiment.control.ekf import EKFState, predict, update
from experiment.control.gramian import (
    constructibility_gramian,
    log_schatten_gramian_and_gradient,
    schatten_log_norm,
    schatten_log_norm_and_gradient,
    schatten_norm,
    state_transition,
)
from experiment.control.sensor_model import SensorModel
from experiment.control.spline import SampledBasis, circle_through_pose, evaluate
from experiment.control.unicycle import unicycle_step
from experiment.world.sensor import sense

SENSOR = SensorModel.paper()
T = 20.0


def _random_closed_path(seed, n=12):
    rng = np.random.default_rng(seed)
    basis = SampledBasis.build(n, T, 64)
    X = circle_through_pose(basis, np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)]),
                            10.0)
    return X + 0.25 * rng.standard_normal(X.shape)


def test_closed_form_transition_matches_integrated_linearised_dynamics():
    X = _random_closed_path(0)
    t0, tf = 1.3, 9.7

    def linearised(t):
        d1 = evaluate(X, T, t, 1)
        # δẋ = −v sin θ δθ = −γ'_y δθ, δẏ = v cos θ δθ = γ'_x δθ
        return np.array([[0, 0, -d1[1]], [0, 0, d1[0]], [0, 0, 0]])

    sol = solve_ivp(lambda t, y: (linearised(t) @ y.reshape(3, 3)).ravel(), (t0, tf), np.eye(3).ravel(), rtol=1e-10,
                    atol=1e-12)
    forward = sol.y[:, -1].reshape(3, 3)  # Φ(t_f, τ): δq(τ) ↦ δq(t_f)
    closed = state_transition(evaluate(X, T, t0), evaluate(X, T, tf))
    np.testing.assert_allclose(closed, np.linalg.inv(forward), atol=1e-8)


def _noise_free_ekf(X, dt, steps, P0):
    """The EKF along the loop with no process noise and noise-free readings, starting on the truth (so it
    stays on it and linearises where the robot is). Returns the positions at which it read, its start and
    its final information P⁻¹."""
    q = np.array([*evaluate(X, T, 0.0), np.arctan2(*evaluate(X, T, 0.0, 1)[::-1])])
    start, state, rng = q[:2].copy(), EKFState(q.copy(), P0), np.random.default_rng(0)
    positions = []
    for k in range(steps):
        d1, d2 = evaluate(X, T, k * dt, 1), evaluate(X, T, k * dt, 2)
        u = np.array([np.hypot(*d1), (d2[1] * d1[0] - d1[1] * d2[0]) / (d1 @ d1)])
        q = unicycle_step(q, u, dt)
        state = predict(state, u, dt, np.zeros((2, 2)))
        z, w = sense(q[:2], SENSOR.markers, np.zeros(4), SENSOR.d1, SENSOR.d2, rng)  # no noise drawn in
        positions.append(state.q[:2].copy())
        state = update(state, z, w, SENSOR.markers, SENSOR.r_diag)
    return np.array(positions), start, state.info


def _whitened_mismatch(info: np.ndarray, G: np.ndarray) -> float:
    """‖L⁻¹ (G − P⁻¹) L⁻ᵀ‖₂ with P⁻¹ = L Lᵀ: the largest relative error over all directions (the Frobenius
    norm would be dominated by the largest eigenvalue and miss an error in the weakest direction)."""
    L_inv = np.linalg.inv(np.linalg.cholesky(info))
    return float(np.linalg.norm(L_inv @ (G - info) @ L_inv.T, 2))


@pytest.mark.parametrize("prior", ["kept", "dropped"])
def test_noise_free_ekf_information_is_exactly_the_discrete_gramian(prior):
    """Section III-A: without process noise (4) solves the Riccati equation. Discretely and exactly: the
    information of a noise-free EKF after K readings is Φ(t₀, t_f)ᵀ P₀⁻¹ Φ(t₀, t_f) + Σ_k Φ_kᵀ Cᵀ R_W⁻¹ C Φ_k
    over the positions it read at, one sample per reading (c = 1). It holds to rounding — and with the
    prior term left out it must not: the test can fail."""
    X = _random_closed_path(3)
    P0 = np.diag([0.4, 0.3, 0.2])
    positions, start, info = _noise_free_ekf(X, 0.05, 120, P0)
    P0_inv = np.linalg.inv(P0) if prior == "kept" else np.zeros((3, 3))
    G = constructibility_gramian(positions, start, positions[-1], P0_inv, SENSOR.markers, SENSOR.r_diag,
                                 SENSOR.d1, SENSOR.d2, 1.0)
    mismatch = _whitened_mismatch(info, G)
    if prior == "kept":
        assert mismatch <= 1e-9, mismatch
    else:
        assert mismatch > 1e-2, mismatch  # far outside the 1e-9 the identity holds to


def _reference_schatten(lams, mu):
    getcontext().prec = 80
    total = sum(Decimal(float(lam)) ** Decimal(mu) for lam in lams)
    return float(total ** (Decimal(1) / Decimal(mu)))


@pytest.mark.parametrize("mu", [-2, -10, -50, -100])
def test_schatten_norm_is_finite_and_accurate_over_a_wide_eigenvalue_range(mu):
    rng = np.random.default_rng(abs(mu))
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    for lams in ([1e-6, 1.0, 1e8], [1e8, 2e8, 3e8], [1e-6, 1e-6, 2e-6], [0.3, 5.0, 7e3]):
        G = Q @ np.diag(lams) @ Q.T
        G = 0.5 * (G + G.T)
        got = schatten_norm(G, mu)
        lam_num = np.linalg.eigvalsh(G)  # the reference on the same (numerically computed) eigenvalues
        assert np.isfinite(got)
        assert got == pytest.approx(_reference_schatten(lam_num, mu), rel=1e-12)


def test_schatten_norm_tends_to_the_smallest_eigenvalue():
    G = np.diag([2.0, 2.2, 50.0])
    gaps = [abs(schatten_norm(G, mu) - 2.0) for mu in (-2, -10, -50, -200)]
    assert all(b < a for a, b in zip(gaps, gaps[1:], strict=False))
    assert gaps[-1] < 2.0 * 1e-3
    # and it is always below λ_min (a soft minimum)
    assert schatten_norm(G, -10) < 2.0


def test_schatten_gradient_matches_central_differences():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 3))
    G = A @ A.T + np.eye(3)
    _, grad = schatten_log_norm_and_gradient(G, -10.0)
    h = 1e-6
    for i in range(3):
        for j in range(i, 3):
            E = np.zeros((3, 3))
            E[i, j] = E[j, i] = h
            fd = (schatten_log_norm(G + E, -10.0) - schatten_log_norm(G - E, -10.0)) / (2 * h)
            expected = grad[i, j] * (1 if i == j else 2)
            assert expected == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_non_positive_definite_matrix_is_refused():
    with pytest.raises(ValueError, match="positive-definite"):
        schatten_norm(np.diag([1.0, 0.0, 2.0]), -10)


@pytest.mark.parametrize("seed", range(5))
def test_analytic_gradient_wrt_control_points_matches_central_differences(seed):
    ctrl = Controller(ControllerConfig())
    X = _random_closed_path(seed)
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, T)
    A = rng.standard_normal((3, 3))
    P_inv = A @ A.T + np.diag([5.0, 5.0, 1.0])
    b_now = ctrl.rows(s)[0]
    _, grad = ctrl.log_schatten_and_gradient(X, b_now, P_inv)

    def f(Xp):
        return ctrl.log_schatten_and_gradient(Xp, b_now, P_inv)[0]

    h = 1e-6
    fd = np.zeros(X.size)
    for i in range(X.size):
        E = np.zeros(X.size)
        E[i] = h
        fd[i] = (f(X + E.reshape(X.shape)) - f(X - E.reshape(X.shape))) / (2 * h)
    rel = np.linalg.norm(grad - fd) / np.linalg.norm(fd)
    assert rel <= 1e-5, rel


def test_gramian_gradient_includes_prior_term_on_open_horizons():
    """On an open horizon (p_start ≠ p_end) the prior term depends on the path too; the gradient says so."""
    rng = np.random.default_rng(11)
    pos = rng.uniform(-2, 2, (40, 2))
    p0, pf = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    A = rng.standard_normal((3, 3))
    P_inv = A @ A.T + np.eye(3)
    args = (SENSOR.markers, SENSOR.r_diag, SENSOR.d1, SENSOR.d2, 0.3, -10.0)
    _, _, g_pos, g_start, g_end = log_schatten_gramian_and_gradient(pos, p0, pf, P_inv, *args)
    h = 1e-6
    for which, analytic in ((0, g_start), (1, g_end)):
        for a in range(2):
            e = np.zeros(2)
            e[a] = h
            pts = [p0, pf]
            plus, minus = [p.copy() for p in pts], [p.copy() for p in pts]
            plus[which] += e
            minus[which] -= e
            fd = (log_schatten_gramian_and_gradient(pos, *plus, P_inv, *args)[0]
                  - log_schatten_gramian_and_gradient(pos, *minus, P_inv, *args)[0]) / (2 * h)
            assert analytic[a] == pytest.approx(fd, rel=1e-5, abs=1e-8)
    assert np.abs(g_pos).max() > 0
