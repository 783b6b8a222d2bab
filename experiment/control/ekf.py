"""Extended Kalman filter for the unicycle with weighted squared-distance measurements (Sections II, V).

Predict with the commanded inputs through the exact discrete unicycle map (:func:`robot.unicycle_step`),
P⁻ = F P Fᵀ + G Q_u Gᵀ. Update in information form,

    P⁺ = (P⁻⁻¹ + Cᵀ R_W⁻¹ C)⁻¹,   q⁺ = q⁻ + P⁺ Cᵀ R_W⁻¹ (z − h(q⁻)),   R_W⁻¹ = W R⁻¹ W,

so a marker with weight zero contributes exactly nothing (its rows are dropped, never inverted). This is
the same information recursion whose noise-free limit is the Constructibility Gramian (eq. (4)). The
update is compiled with numba (it runs every control step); the 3 × 3 algebra is written out.

The second-order update (``ControllerConfig.ekf_update = "second_order"``): a squared distance is
quadratic in the position, z_i = ‖p̂ − F_i‖² + 2 (p̂ − F_i)ᵀ δ + δᵀδ + ν_i with δ = p − p̂, so for a Gaussian
prior its mean and covariance are known exactly: E[δᵀδ] = tr P_xy, and δᵀδ, common to all markers, adds
2 tr(P_xy²) 𝟙𝟙ᵀ to the innovation covariance (the third moments vanish). The first-order update drops
both — harmless once the estimate is good, overconfident while it converges from the paper's 1.5 m start
error (the covariance collapses to centimetres with the error still near a metre). The second-order
update uses the exact moments: ẑ_i = h_i(q̂) + tr P_xy, S = C P Cᵀ + R_W + 2 tr(P_xy²) 𝟙𝟙ᵀ, K = P Cᵀ S⁻¹,
over the readings with w_i > 0 only (R_W,ii = R_ii / w_i², the others are dropped, never inverted).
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
def first_order_update(q, P, z, weights, markers, r_diag):
    """The information-form update of the module docstring: (q⁺, P⁺, P⁺⁻¹, readings used); unchanged when none."""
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


@njit(cache=True)
def second_order_update(q, P, z, weights, markers, r_diag):
    """The second-order update of the module docstring (covariance form over the readings in use)."""
    idx = np.flatnonzero((weights > 0.0) & np.isfinite(z))
    used = idx.size
    if used == 0:
        return q.copy(), P.copy(), np.linalg.inv(P), 0
    tr1 = P[0, 0] + P[1, 1]
    tr2 = P[0, 0] * P[0, 0] + 2.0 * P[0, 1] * P[0, 1] + P[1, 1] * P[1, 1]
    C = np.zeros((used, 3))
    innovation = np.empty(used)
    S = np.full((used, used), 2.0 * tr2)
    for a in range(used):
        i = idx[a]
        dx, dy = q[0] - markers[i, 0], q[1] - markers[i, 1]
        C[a, 0], C[a, 1] = 2.0 * dx, 2.0 * dy
        innovation[a] = z[i] - (dx * dx + dy * dy) - tr1
        S[a, a] += r_diag[i] / (weights[i] * weights[i])
    PCt = P @ C.T
    S += C @ PCt
    K = PCt @ np.linalg.inv(S)
    q_new = q + K @ innovation
    q_new[2] = np.pi - np.mod(np.pi - q_new[2], 2.0 * np.pi)
    P_new = P - K @ S @ K.T
    P_new = 0.5 * (P_new + P_new.T)
    info = np.linalg.inv(P_new)
    return q_new, P_new, 0.5 * (info + info.T), used


EKF_UPDATES = ("first_order", "second_order")


def update(
    state: EKFState, z: np.ndarray, weights: np.ndarray, markers: np.ndarray, r_diag: np.ndarray,
    second_order: bool = False,
) -> EKFState:
    """Measurement update with readings z (NaN where absent) and weights w (0 where absent); first-order
    (information form) or second-order (exact moments of the squared distances; module docstring)."""
    kernel = second_order_update if second_order else first_order_update
    q, P, info, used = kernel(state.q, state.P, np.asarray(z, dtype=float), np.asarray(weights, dtype=float),
                              markers, r_diag)
    if used == 0:
        return state
    return EKFState(q, P, info)


def information(state: EKFState) -> np.ndarray:
    """P⁻¹ (kept from the last update, computed otherwise)."""
    return state.info if state.info is not None else np.linalg.inv(state.P)


@njit(cache=True)
def compiled_inverse(P):
    """P⁻¹ in compiled code, the same number bit for bit as :func:`numpy.linalg.inv` (which :func:`information`
    uses): both solve P X = I by LAPACK's ``gesv``, whereas numba's own ``inv`` (``getrf`` + ``getri``)
    differs in the last bit (tested)."""
    return np.linalg.solve(P, np.eye(P.shape[0]))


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
def quality_numbers(q_true, q_hat, P):
    """The five numbers of :class:`EstimateQuality`, in its order."""
    e = q_true - q_hat
    e[2] = np.pi - np.mod(np.pi - e[2], 2.0 * np.pi)
    value = e @ np.linalg.solve(P, e)
    a, b, d = P[0, 0], P[0, 1], P[1, 1]
    largest_xy = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) * (a - d) + b * b)
    return value, np.hypot(e[0], e[1]), abs(e[2]), 1.0 / _largest_eigenvalue(P), 1.0 / largest_xy


def estimate_quality(q_true: np.ndarray, state: EKFState) -> EstimateQuality:
    """:class:`EstimateQuality` of ``state`` against the true pose."""
    q = np.ascontiguousarray(q_true, dtype=np.float64)
    return EstimateQuality(*(float(x) for x in quality_numbers(q, state.q, np.ascontiguousarray(state.P))))
