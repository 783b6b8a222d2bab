"""Constructibility Gramian (eq. (4)) of the unicycle, its Schatten norm and the analytic gradient.

For the unicycle the linearised dynamics along a path are δẋ = −v sin θ δθ, δẏ = v cos θ δθ, δθ̇ = 0, so
the state-transition matrix has a closed form in the positions alone. Mapping the state at the end of
the horizon back to time τ (the Φ(τ, t_f) of eq. (4)):

    Φ(τ, t_f) = [[1, 0,  y_f − y_τ],
                 [0, 1, −(x_f − x_τ)],
                 [0, 0,  1]]          =  [[I, r_τ], [0, 1]],   r_τ = S (p_f − p_τ),  S = [[0, 1], [−1, 0]].

With H_τ = Cᵀ R_W⁻¹ C (only its position block is non-zero, eq. (7); R_W⁻¹ = W R⁻¹ W), eq. (4) becomes

    G = Φ(t, t_f)ᵀ P(t)⁻¹ Φ(t, t_f) + Σ_k c · Φ(τ_k, t_f)ᵀ H_k Φ(τ_k, t_f),

the integral taken with the rectangle rule over samples τ_k; c = Δτ · f_m turns the integral into the
count of measurements (R is the covariance of one reading at the measurement rate f_m), which makes
G the exact noise-free information recursion of the EKF (the paper's Riccati claim, tested).

The Schatten norm ‖G‖_μ = (Σ λ_i^μ)^{1/μ} (Problem 1), μ ≪ −1, is computed in log space —
log ‖G‖_μ = logsumexp(μ log λ) / μ — so it neither overflows nor underflows for λ from 1e-6 to 1e8 and
μ down to −100. Its gradient in G is ∂ log‖G‖_μ / ∂G = Σ_i (softmax(μ log λ)_i / λ_i) v_i v_iᵀ.

The gradient with respect to the path positions is analytic: a vector-Jacobian product through H_k
(weights and C) and through r_k. Per sample, with Ḡ = ∂ log‖G‖/∂G split into blocks (M_pp, m, m_θθ),
s_k = c H_k : Q_k, Q_k = M_pp + r mᵀ + m rᵀ + m_θθ r rᵀ, and
∂s_k/∂p_k = c Σ_i [ ∂a_i/∂δ_i (d_iᵀ Q_k d_i) d_i/δ_i + 2 a_i Q_k d_i ] − c Sᵀ 2 H_k (m + m_θθ r_k),
a_i = 4 w_i²/R_ii, d_i = p_k − F_i, δ_i = ‖d_i‖. The controller maps it to the control points through
the constant basis matrices. The kernels are compiled with numba (a 1 kHz haptic loop needs it); the
loops below are the formulas above, one line each.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _weight_and_derivative(dist: float, d1: float, d2: float) -> tuple[float, float]:
    """w(δ) and dw/dδ of :func:`experiment.control.sensor_model.distance_weight` (quintic smootherstep)."""
    if dist <= d1:
        return 1.0, 0.0
    if dist >= d2:
        return 0.0, 0.0
    tau = (dist - d1) / (d2 - d1)
    w = 1.0 - tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    dw = -30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / (d2 - d1)
    return w, dw


@njit(cache=True)
def _gramian(positions, p_start, p_end, P0_inv, markers, r_diag, d1, d2, c):
    """G of eq. (4); see :func:`constructibility_gramian`."""
    G = np.zeros((3, 3))
    for k in range(positions.shape[0]):
        x, y = positions[k, 0], positions[k, 1]
        hxx = hxy = hyy = 0.0
        for i in range(markers.shape[0]):
            dx, dy = x - markers[i, 0], y - markers[i, 1]
            w, _ = _weight_and_derivative(np.sqrt(dx * dx + dy * dy), d1, d2)
            if w == 0.0:  # beyond D2: its terms are zeros, and adding a zero changes no sum (see _gramian_vjp)
                continue
            a = 4.0 * w * w / r_diag[i]
            hxx += a * dx * dx
            hxy += a * dx * dy
            hyy += a * dy * dy
        rx, ry = p_end[1] - y, x - p_end[0]  # r = S (p_f − p_k)
        hrx, hry = hxx * rx + hxy * ry, hxy * rx + hyy * ry
        G[0, 0] += c * hxx
        G[0, 1] += c * hxy
        G[1, 1] += c * hyy
        G[0, 2] += c * hrx
        G[1, 2] += c * hry
        G[2, 2] += c * (rx * hrx + ry * hry)
    # prior term Φ(t, t_f)ᵀ P⁻¹ Φ(t, t_f), Φ = [[I, r0], [0, 1]]
    r0x, r0y = p_end[1] - p_start[1], p_start[0] - p_end[0]
    ar0x = P0_inv[0, 0] * r0x + P0_inv[0, 1] * r0y
    ar0y = P0_inv[1, 0] * r0x + P0_inv[1, 1] * r0y
    G[0, 0] += P0_inv[0, 0]
    G[0, 1] += P0_inv[0, 1]
    G[1, 1] += P0_inv[1, 1]
    G[0, 2] += ar0x + P0_inv[0, 2]
    G[1, 2] += ar0y + P0_inv[1, 2]
    G[2, 2] += r0x * ar0x + r0y * ar0y + 2.0 * (P0_inv[0, 2] * r0x + P0_inv[1, 2] * r0y) + P0_inv[2, 2]
    G[1, 0], G[2, 0], G[2, 1] = G[0, 1], G[0, 2], G[1, 2]
    return G


@njit(cache=True)
def _log_norm_and_gbar(G, mu):
    lam, vec = np.linalg.eigh(G)
    if not lam[0] > 0.0:
        return np.nan, np.zeros((3, 3))
    a = mu * np.log(lam)
    amax = a.max()
    lse = amax + np.log(np.exp(a - amax).sum())
    soft = np.exp(a - lse)
    G_bar = (vec * (soft / lam)) @ vec.T
    return lse / mu, G_bar


@njit(cache=True)
def _gramian_vjp(positions, p_start, p_end, P0_inv, markers, r_diag, d1, d2, c, G_bar):
    """Gradient of s = Σ Ḡ ∘ G w.r.t. (positions (K, 2), p_start (2,), p_end (2,))."""
    mxx, mxy, myy = G_bar[0, 0], G_bar[0, 1], G_bar[1, 1]
    mx, my, mtt = G_bar[0, 2], G_bar[1, 2], G_bar[2, 2]
    K = positions.shape[0]
    g_pos = np.zeros((K, 2))
    sgx = sgy = 0.0
    for k in range(K):
        x, y = positions[k, 0], positions[k, 1]
        rx, ry = p_end[1] - y, x - p_end[0]
        qxx = mxx + 2.0 * rx * mx + mtt * rx * rx
        qxy = mxy + rx * my + mx * ry + mtt * rx * ry
        qyy = myy + 2.0 * ry * my + mtt * ry * ry
        hxx = hxy = hyy = 0.0
        ghx = ghy = 0.0
        for i in range(markers.shape[0]):
            dx, dy = x - markers[i, 0], y - markers[i, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            w, dw = _weight_and_derivative(dist, d1, d2)
            if w == 0.0 and dw == 0.0:
                # beyond D2 every term below is ±0: a sum that starts at +0 is never −0, and x + (±0) = x,
                # so leaving them out gives the same bits and saves most of the loop far from the markers
                continue
            a = 4.0 * w * w / r_diag[i]
            da = 8.0 * w * dw / r_diag[i]
            hxx += a * dx * dx
            hxy += a * dx * dy
            hyy += a * dy * dy
            qdx, qdy = qxx * dx + qxy * dy, qxy * dx + qyy * dy  # Q d_i
            coef = da * (dx * qdx + dy * qdy) / max(dist, 1e-12)
            ghx += coef * dx + 2.0 * a * qdx
            ghy += coef * dy + 2.0 * a * qdy
        ux, uy = mx + mtt * rx, my + mtt * ry
        grx, gry = 2.0 * (hxx * ux + hxy * uy), 2.0 * (hxy * ux + hyy * uy)  # ∂s_k/∂r_k
        g_pos[k, 0] = c * (ghx + gry)  # − Sᵀ g_r = (g_r,y, −g_r,x)
        g_pos[k, 1] = c * (ghy - grx)
        sgx += grx
        sgy += gry
    r0x, r0y = p_end[1] - p_start[1], p_start[0] - p_end[0]
    A00, A01, A11, b0, b1 = P0_inv[0, 0], P0_inv[0, 1], P0_inv[1, 1], P0_inv[0, 2], P0_inv[1, 2]
    g0x = 2.0 * (A00 * mx + A01 * my) + mtt * (2.0 * (A00 * r0x + A01 * r0y) + 2.0 * b0)
    g0y = 2.0 * (A01 * mx + A11 * my) + mtt * (2.0 * (A01 * r0x + A11 * r0y) + 2.0 * b1)
    g_end = np.array([-(c * sgy + g0y), c * sgx + g0x])
    g_start = np.array([g0y, -g0x])
    return g_pos, g_start, g_end


def state_transition(p_tau: np.ndarray, p_end: np.ndarray) -> np.ndarray:
    """Φ(τ, t_f) of the linearised unicycle in closed form (module docstring): maps δq(t_f) to δq(τ)."""
    Phi = np.eye(3)
    Phi[0, 2] = p_end[1] - p_tau[1]
    Phi[1, 2] = -(p_end[0] - p_tau[0])
    return Phi


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def constructibility_gramian(
    positions: np.ndarray,
    p_start: np.ndarray,
    p_end: np.ndarray,
    P0_inv: np.ndarray,
    markers: np.ndarray,
    r_diag: np.ndarray,
    d1: float,
    d2: float,
    sample_weight: float,
) -> np.ndarray:
    """G_c(t, t_f) of eq. (4) (3 × 3) for measurement positions p_k (K, 2) over the horizon.

    p_start is the position now (where the prior P(t)⁻¹ is held), p_end = p_f the position at t_f;
    sample_weight c = Δτ · f_m (see module docstring).
    """
    return _gramian(_f64(positions), _f64(p_start), _f64(p_end), _f64(P0_inv), _f64(markers), _f64(r_diag),
                    float(d1), float(d2), float(sample_weight))


def schatten_log_norm_and_gradient(G: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
    """log ‖G‖_μ and ∂ log‖G‖_μ / ∂G (symmetric 3 × 3) for a symmetric positive-definite G."""
    log_norm, G_bar = _log_norm_and_gbar(_f64(G), float(mu))
    if not np.isfinite(log_norm):
        lam = np.linalg.eigvalsh(G)[0]
        raise ValueError(f"Schatten norm needs a positive-definite matrix; smallest eigenvalue {lam:.3g}")
    return float(log_norm), G_bar


def schatten_log_norm(G: np.ndarray, mu: float) -> float:
    """log ‖G‖_μ = logsumexp(μ log λ_i) / μ for a symmetric positive-definite matrix of any size."""
    lam = np.linalg.eigvalsh(G)
    if not lam[0] > 0:
        raise ValueError(f"Schatten norm needs a positive-definite matrix; smallest eigenvalue {lam[0]:.3g}")
    a = mu * np.log(lam)
    amax = a.max()
    return float((amax + np.log(np.exp(a - amax).sum())) / mu)


def schatten_norm(G: np.ndarray, mu: float) -> float:
    """‖G‖_μ = (Σ λ_i^μ)^{1/μ} (Problem 1), evaluated in log space."""
    return float(np.exp(schatten_log_norm(G, mu)))


def log_schatten_gramian_and_gradient(
    positions: np.ndarray,
    p_start: np.ndarray,
    p_end: np.ndarray,
    P0_inv: np.ndarray,
    markers: np.ndarray,
    r_diag: np.ndarray,
    d1: float,
    d2: float,
    sample_weight: float,
    mu: float,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """log ‖G‖_μ, G, and the analytic gradient of log ‖G‖_μ w.r.t. (positions, p_start, p_end)."""
    args = (_f64(positions), _f64(p_start), _f64(p_end), _f64(P0_inv), _f64(markers), _f64(r_diag),
            float(d1), float(d2), float(sample_weight))
    G = _gramian(*args)
    log_norm, G_bar = schatten_log_norm_and_gradient(G, mu)
    g_pos, g_start, g_end = _gramian_vjp(*args, G_bar)
    return log_norm, G, g_pos, g_start, g_end
