"""The prioritized tasks of Problem 1 (Section III-B) and their Jacobians (Appendix, eqs. (8)–(11)).

Every task i gives its value ᶦo, its Jacobian J_i = ∂ᶦo/∂x_c (rows × 2N) and its *drift*: the part of
ᶦȯ that does not come from u_c = ẋ_c, so that ᶦȯ = J_i u_c + drift_i. The stack then asks for
ᶦȯ = −k_i ᶦo. Control points are (N, 2) arrays; x_c is their row-major ravel (x₁, y₁, x₂, y₂, …).

1. state coherency (eq. (8)): ¹o = q_γ(x_c, s_t) − q̂, drift = J_s ṡ − q̂̇ with J_s = (γ', ω) and ṡ = 1.
2. flatness regularity (eq. (9)): ²o = U = Σ_k Δs 𝒰(v_k) with the repulsive potential
   𝒰(v) = ½ (1/v − 1/v_min)² for v < v_min, 0 otherwise (C¹ at v_min, → ∞ as v → 0).
3. length: ³o = L(x_c) − L_d, L the length of one loop (the horizon is the next full loop, so
   L(s_t, s_f) = L_d − L_t reduces to the loop length L_d on a persistent path).
4. user task (eq. (10)), with the operator commanding the rate usr_d' = u_h:
   point on the path ⁴o = γ(s_t + s̃) − usr_d (drift γ'(s_t + s̃) − u_h), s̃ a loop-parameter offset; or
   centroid ⁴o = ∫γ v ds / ∫v ds − usr_d (the arc-length centroid; the paper's printed fraction is garbled).

Near the flatness singularity v → 0 every division by v (or v²) uses max(v, v_guard) instead
(``ControllerConfig.v_guard``): the regularity task keeps v above v_min, but a burst can still bring a
sample close to 0 (one `infrastructure_monitoring` trial reached v < 1 mm/s), and an unbounded Jacobian
there swamps the stack. Above v_guard the guard changes nothing, bit for bit; v_guard = 0 (the default,
as the logs made before it) divides by v itself.

The functions are compiled with numba (they run in every step of a 1 kHz loop); they are plain array
code and are tested against finite differences.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class TaskTerms(NamedTuple):
    """One task: value (m,), Jacobian (m, 2N), drift (m,)."""

    value: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray


@njit(cache=True)
def _wrap(a: float) -> float:
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@njit(cache=True)
def xy_jacobian(b: np.ndarray) -> np.ndarray:
    """∂γ/∂x_c = b ⊗ I₂ for a basis row b (N,): shape (2, 2N)."""
    J = np.zeros((2, 2 * b.size))
    J[0, 0::2] = b
    J[1, 1::2] = b
    return J


@njit(cache=True)
def state_coherency(
    X: np.ndarray, b0: np.ndarray, b1: np.ndarray, b2: np.ndarray, q_hat: np.ndarray, q_hat_dot: np.ndarray,
    v_guard: float,
) -> TaskTerms:
    """Task 1 (eq. (8)) at the basis rows b0, b1, b2 of the current parameter s_t."""
    p, d1, d2 = b0 @ X, b1 @ X, b2 @ X
    v2 = max(d1[0] * d1[0] + d1[1] * d1[1], v_guard * v_guard)
    theta = np.arctan2(d1[1], d1[0])
    omega = (d2[1] * d1[0] - d1[1] * d2[0]) / v2
    value = np.array([p[0] - q_hat[0], p[1] - q_hat[1], _wrap(theta - q_hat[2])])
    J = np.zeros((3, 2 * b0.size))
    J[0, 0::2] = b0
    J[1, 1::2] = b0
    J[2, 0::2] = (-d1[1] / v2) * b1  # ∂θ/∂γ' = (−γ'_y, γ'_x)/v², then γ' = b1 x_c
    J[2, 1::2] = (d1[0] / v2) * b1
    drift = np.array([d1[0] - q_hat_dot[0], d1[1] - q_hat_dot[1], omega - q_hat_dot[2]])
    return TaskTerms(value, J, drift)


@njit(cache=True)
def regularity_potential(v: np.ndarray, v_min: float, v_guard: float) -> tuple[np.ndarray, np.ndarray]:
    """𝒰(v) and d𝒰/dv, elementwise (1/v taken as 1/max(v, v_guard, 1e-9): finite at v = 0)."""
    pot = np.zeros_like(v)
    dpot = np.zeros_like(v)
    for k in range(v.size):
        if v[k] < v_min:
            inv = 1.0 / max(v[k], v_guard, 1e-9)
            gap = inv - 1.0 / v_min
            pot[k] = 0.5 * gap * gap
            dpot[k] = -gap * inv * inv
    return pot, dpot


@njit(cache=True)
def flatness_regularity(
    B1: np.ndarray, d1: np.ndarray, v: np.ndarray, ds: float, v_min: float, v_guard: float
) -> TaskTerms:
    """Task 2 (eq. (9)): U = Σ Δs 𝒰(v_k); J₂ = Σ Δs 𝒰'(v_k) (γ'_k/v_k)ᵀ B1_k (all zero when inactive: then
    the product is not formed — it would be zeros too, up to their signs)."""
    pot, dpot = regularity_potential(v, v_min, v_guard)
    value = np.array([ds * pot.sum()])
    inactive = True
    for k in range(v.size):
        if dpot[k] != 0.0 or not (np.isfinite(v[k]) and max(v[k], v_guard) > 0.0):  # else NaN in the product
            inactive = False
            break
    if inactive:
        return TaskTerms(value, np.zeros((1, 2 * B1.shape[1])), np.zeros(1))
    g = B1.T @ (d1 * (ds * dpot / np.maximum(v, v_guard))[:, None])
    return TaskTerms(value, g.reshape(1, -1), np.zeros(1))


@njit(cache=True)
def loop_length(
    B1: np.ndarray, d1: np.ndarray, v: np.ndarray, ds: float, length_desired: float, v_guard: float
) -> TaskTerms:
    """Task 3: ³o = Σ Δs v_k − L_d; J₃ = Σ Δs (γ'_k/v_k)ᵀ B1_k."""
    g = B1.T @ (d1 * (ds / np.maximum(v, v_guard))[:, None])
    return TaskTerms(np.array([ds * v.sum() - length_desired]), g.reshape(1, -1), np.zeros(1))


@njit(cache=True)
def point_on_path(
    X: np.ndarray, b0: np.ndarray, b1: np.ndarray, usr_desired: np.ndarray, u_h: np.ndarray
) -> TaskTerms:
    """Task 4, point on the path: γ(s_t + s̃) − usr_d with b0, b1 the basis rows at s_t + s̃."""
    return TaskTerms(b0 @ X - usr_desired, xy_jacobian(b0), b1 @ X - u_h)


@njit(cache=True)
def centroid(
    B0: np.ndarray, B1: np.ndarray, p: np.ndarray, d1: np.ndarray, v: np.ndarray, ds: float,
    usr_desired: np.ndarray, u_h: np.ndarray, v_guard: float,
) -> TaskTerms:
    """Task 4, centroid: c = Σ γ_k v_k / Σ v_k − usr_d.

    ∂c_a/∂x_c = (1/S) Σ_k Δs [v_k ∂γ_{k,a} + (γ_{k,a} − c_a) ∂v_k],  S = Σ Δs v_k,
    with ∂γ_{k,a}/∂x_{j,b} = B0_kj δ_ab and ∂v_k/∂x_{j,b} = B1_kj γ'_{k,b}/v_k.
    """
    S = ds * v.sum()
    c = (ds * (v @ p)) / S
    n = B0.shape[1]
    J = np.empty((2, 2 * n))
    u_dir = d1 / np.maximum(v, v_guard)[:, None]
    wv = B0.T @ ((ds / S) * v)
    for a in range(2):
        g = B1.T @ (u_dir * ((ds / S) * (p[:, a] - c[a]))[:, None])
        g[:, a] += wv
        J[a] = g.reshape(-1)
    return TaskTerms(c - usr_desired, J, -u_h)
