"""Recursive task-priority solution with null-space projectors (Appendix, eqs. (8)–(10); Siciliano &
Slotine 1991).

For tasks k = 1 … K with Jacobians J_k and desired task velocities ė_k (= −k_k ᵏo − drift_k):

    ᵏu = ᵏ⁻¹u + (J_k N_{k−1})^# (ė_k − J_k ᵏ⁻¹u),      N_k = N_{k−1} − V_k V_kᵀ,      N_0 = I,

with the SVD J_k N_{k−1} = U Σ V_kᵀ. Pseudo-inverse rule:
* the projector removes exactly the right singular vectors with σ > rank_eps, so J_i N_k = 0 for all
  i ≤ k: whatever a lower task (or the CG gradient projected by N_K) adds, the time derivatives of the
  higher tasks do not change (tested to 1e-9);
* the task velocity uses selectively damped inverse singular values σ/(σ² + λ²), with
  λ² = λ_max² (1 − (σ/σ₀)²) for σ < σ₀ and 0 otherwise: exact away from a singularity, bounded near it.
  (rank_eps, σ₀ = sigma0 and λ_max = lambda_max are fields of
  :class:`experiment.control.controller.ControllerConfig`, defaults 1e-9, 1e-3, 1e-2.)

Each level's increment ᵏu − ᵏ⁻¹u lies in the range of N_{k−1}, so scaling it (or any lower one) leaves the
rates of the tasks above it unchanged: :mod:`experiment.control.saturation` bounds the speed that way.
Compiled with numba: the stack runs in every step of a 1 kHz loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _prioritized(J_all, targets, sizes, rank_eps, sigma0, lambda_max):
    """u, N_K, N_{K−1} and the increments ᵏu − ᵏ⁻¹u of every level (K, n), highest priority first.

    The updates of u, of the increments and of N are written as loops over the entries (the same products
    and sums as the array expressions, without a temporary array per singular vector)."""
    n = J_all.shape[1]
    levels = sizes.shape[0]
    u = np.zeros(n)
    N = np.eye(n)
    N_prev = N
    increments = np.zeros((levels, n))
    row = 0
    for k in range(levels):
        if k == levels - 1:
            N_prev = N.copy()
        m = sizes[k]
        J = J_all[row : row + m]
        err = targets[row : row + m] - J @ u
        A = J @ N
        U, sig, Vt = np.linalg.svd(A, full_matrices=False)
        for i in range(sig.shape[0]):
            s = sig[i]
            lam2 = lambda_max * lambda_max * (1.0 - (s / sigma0) ** 2) if s < sigma0 else 0.0
            gain = s / (s * s + lam2) if s > 0.0 else 0.0
            coef = gain * (U[:, i] @ err)
            for j in range(n):
                step = coef * Vt[i, j]
                u[j] += step
                increments[k, j] += step
            if s > rank_eps:
                for a in range(n):
                    for b in range(n):
                        N[a, b] -= Vt[i, a] * Vt[i, b]
        row += m
    return u, N, N_prev, increments


def prioritized_solution(
    jacobians: list[np.ndarray],
    desired_rates: list[np.ndarray],
    *,
    rank_eps: float = 1e-9,
    sigma0: float = 1e-3,
    lambda_max: float = 1e-2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u (n,) of the recursive stack (highest priority first), the final projector N_K and N_{K−1}."""
    J_all = np.ascontiguousarray(np.concatenate(jacobians, axis=0), dtype=np.float64)
    targets = np.ascontiguousarray(np.concatenate(desired_rates), dtype=np.float64)
    sizes = np.array([j.shape[0] for j in jacobians], dtype=np.int64)
    u, N, N_prev, _ = _prioritized(J_all, targets, sizes, float(rank_eps), float(sigma0), float(lambda_max))
    return u, N, N_prev
