"""Unicycle kinematics (eq. (6)): q̇ = (v cos θ, v sin θ, ω), q = (x, y, θ), u = (v, ω)."""

from __future__ import annotations

import numpy as np
from numba import njit


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)


@njit(cache=True)
def arc_step(q: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Compiled :func:`unicycle_step` (float64 arrays)."""
    x, y, th = q[0], q[1], q[2]
    v, w = u[0], u[1]
    dth = w * dt
    if abs(dth) < 1e-9:
        # second-order expansion of the arc avoids 0/0
        c = v * dt * (1.0 - dth * dth / 6.0)
        s = v * dt * dth / 2.0
    else:
        c = v / w * np.sin(dth)
        s = v / w * (1.0 - np.cos(dth))
    ct, st = np.cos(th), np.sin(th)
    out = np.empty(3)
    out[0] = x + c * ct - s * st
    out[1] = y + c * st + s * ct
    out[2] = np.pi - np.mod(np.pi - (th + dth), 2.0 * np.pi)
    return out


def unicycle_step(q: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of eq. (6) over dt with (v, ω) held constant (an arc, or a line when ω ≈ 0)."""
    return arc_step(np.asarray(q, dtype=np.float64), np.asarray(u, dtype=np.float64), float(dt))


@njit(cache=True)
def _jacobians(q, q_next, u, dt):
    """F = ∂q⁺/∂q (exact: ∂x⁺/∂θ = −(y⁺ − y), ∂y⁺/∂θ = x⁺ − x, the closed form of the continuous Φ) and
    G = ∂q⁺/∂u to first order (cos θ dt, sin θ dt; 0, dt), enough for the noise covariance."""
    F = np.eye(3)
    F[0, 2] = -(q_next[1] - q[1])
    F[1, 2] = q_next[0] - q[0]
    th = q[2] + 0.5 * u[1] * dt  # midpoint heading
    G = np.zeros((3, 2))
    G[0, 0] = np.cos(th) * dt
    G[1, 0] = np.sin(th) * dt
    G[2, 1] = dt
    return F, G


@njit(cache=True)
def predict_kernel(q, P, u, dt, input_cov):
    """q⁺ and P⁺ = F P Fᵀ + G Q_u Gᵀ (used by :func:`experiment.control.ekf.predict`)."""
    q_next = arc_step(q, u, dt)
    F, G = _jacobians(q, q_next, u, dt)
    P_next = F @ P @ F.T + G @ input_cov @ G.T
    return q_next, 0.5 * (P_next + P_next.T)
