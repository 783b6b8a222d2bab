"""Extended Kalman filter for the unicycle with weighted squared-distance measurements (Sections II, V).

Predict with the commanded inputs through the exact discrete unicycle map (:func:`robot.unicycle_step`),
P⁻ = F P Fᵀ + G Q_u Gᵀ. Update in information form,

    P⁺ = (P⁻⁻¹ + Cᵀ R_W⁻¹ C)⁻¹,   q⁺ = q⁻ + P⁺ Cᵀ R_W⁻¹ (z − h(q⁻)),   R_W⁻¹ = W R⁻¹ W,

so a marker with weight zero contributes exactly nothing (its rows are dropped, never inverted). This is
the same information recursion whose noise-free limit is the Constructibility Gramian (eq. 4). The
update is compiled with numba (it runs every control step); the 3 × 3 algebra is written out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from experiment.control.unicycle import predict_kernel, wrap_angle


@dataclass(frozen=True)
class EKFState:
    """Estimate q̂ = (x, y, θ), its covariance P (3 × 3) and, after an update, the information P⁻¹."""

    q: np.ndarray
    P: np.ndarray
    info: np.ndarray | None = None


def predict(state: EKFState, u: np.ndarray, dt: float, input_cov: np.ndarray) -> EKFState:
    """Time update with commanded inputs u = (v, ω) held over dt; input_cov = Cov(actuation noise on u)."""
    q_next, P = predict_kernel(state.q, state.P, np.asarray(u, dtype=float), float(dt), input_cov)
    return EKFState(q_next, P)


@njit(cache=True)
def _update(q, P, z, weights, markers, r_diag):
    info = np.linalg.inv(P)
    rhs = np.zeros(3)
    used = 0
    for i in range(markers.shape[0]):
        w = weights[i]
        if not (w > 0.0) or not np.isfinite(z[i]):
            continue
        used += 1
        a = w * w / r_diag[i]  # R_W⁻¹ for this reading
        cx, cy = 2.0 * (q[0] - markers[i, 0]), 2.0 * (q[1] - markers[i, 1])
        h = (q[0] - markers[i, 0]) ** 2 + (q[1] - markers[i, 1]) ** 2
        info[0, 0] += a * cx * cx
        info[0, 1] += a * cx * cy
        info[1, 0] += a * cx * cy
        info[1, 1] += a * cy * cy
        rhs[0] += a * cx * (z[i] - h)
        rhs[1] += a * cy * (z[i] - h)
    if used == 0:
        return q.copy(), P.copy(), info, 0
    P_new = np.linalg.inv(info)
    P_new = 0.5 * (P_new + P_new.T)
    dq = P_new @ rhs
    q_new = q + dq
    q_new[2] = np.pi - np.mod(np.pi - q_new[2], 2.0 * np.pi)
    return q_new, P_new, 0.5 * (info + info.T), used


def update(
    state: EKFState, z: np.ndarray, weights: np.ndarray, markers: np.ndarray, r_diag: np.ndarray
) -> EKFState:
    """Measurement update with readings z (NaN where absent) and weights w (0 where absent)."""
    q, P, info, used = _update(state.q, state.P, np.asarray(z, dtype=float), np.asarray(weights, dtype=float),
                               markers, r_diag)
    if used == 0:
        return state
    return EKFState(q, P, info)


def information(state: EKFState) -> np.ndarray:
    """P⁻¹ (kept from the last update, computed otherwise)."""
    return state.info if state.info is not None else np.linalg.inv(state.P)


@njit(cache=True)
def _largest_eigenvalue(P: np.ndarray) -> float:
    return np.linalg.eigvalsh(P)[-1]


def lambda_min_information(P: np.ndarray) -> float:
    """λ_min(P⁻¹) = 1 / λ_max(P): the paper's measure of estimation quality (Section V-A)."""
    return 1.0 / float(_largest_eigenvalue(np.ascontiguousarray(P, dtype=np.float64)))


def nees(q_true: np.ndarray, state: EKFState) -> float:
    """Normalised estimation error squared eᵀ P⁻¹ e (heading error wrapped)."""
    e = q_true - state.q
    e[2] = wrap_angle(e[2])
    return float(e @ np.linalg.solve(state.P, e))


class EstimateQuality(NamedTuple):
    """How good the estimate is at one instant — for the log and the metrics, never for control (it needs
    the true pose). λ_min(P⁻¹) is the paper's measure (Section V-A); it mixes m⁻² and rad⁻², so the weakest
    direction is partly heading: ``lambda_min_position_info`` = 1/λ_max(P_xy) is the information about
    the position alone (heading marginalised out), and NEES / the true errors say whether P can be trusted.
    """

    nees: float  # eᵀ P⁻¹ e, e = q − q̂ (heading wrapped); χ²(3) with mean 3 for a consistent filter
    position_error: float  # ‖p − p̂‖, m
    heading_error: float  # |θ − θ̂| wrapped, rad
    lambda_min_info: float  # λ_min(P⁻¹) = 1/λ_max(P), the paper's measure
    lambda_min_position_info: float  # 1/λ_max(P_xy), m⁻²


@njit(cache=True)
def _quality(q_true, q_hat, P):
    e = q_true - q_hat
    e[2] = np.pi - np.mod(np.pi - e[2], 2.0 * np.pi)
    value = e @ np.linalg.solve(P, e)
    a, b, d = P[0, 0], P[0, 1], P[1, 1]
    largest_xy = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) * (a - d) + b * b)
    return value, np.hypot(e[0], e[1]), abs(e[2]), 1.0 / _largest_eigenvalue(P), 1.0 / largest_xy


def estimate_quality(q_true: np.ndarray, state: EKFState) -> EstimateQuality:
    """:class:`EstimateQuality` of ``state`` against the true pose."""
    q = np.ascontiguousarray(q_true, dtype=np.float64)
    return EstimateQuality(*(float(x) for x in _quality(q, state.q, np.ascontiguousarray(state.P))))
