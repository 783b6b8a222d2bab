"""The model of the range sensor of Section V: squared distances to four markers (eq. (7)), distance weights W(d).

z_i = ‖p − F_i‖² + ν_i, with markers F_i = (0, d), (d, 0), (0, −d), (−d, 0). The measurement covariance
is weighted as R_W⁻¹ = Wᵀ R⁻¹ W, W = diag(w_i) (Section V). The weight used here is

    w(δ) = 1                                for δ ≤ D1
    w(δ) = 1 − (6τ⁵ − 15τ⁴ + 10τ³),  τ = (δ − D1)/(D2 − D1)   for D1 < δ < D2
    w(δ) = 0                                for δ ≥ D2

(quintic "smootherstep": monotone, C² at both thresholds). A marker with w = 0 contributes exactly
nothing: the filter and the Gramian use R_W⁻¹ = w² R⁻¹ directly, never R/w².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    """Markers (m, 2), per-reading noise variances R_ii (m,), weight thresholds D1 < D2 (m)."""

    markers: np.ndarray
    r_diag: np.ndarray
    d1: float = 1.5
    d2: float = 2.5

    @classmethod
    def paper(cls, d: float = 2.0, r: float = 1.0, d1: float = 1.5, d2: float = 2.5) -> SensorModel:
        """Section V: four markers at distance d = 2 m, R = I, D1 = 1.5 m, D2 = 2.5 m."""
        return cls(marker_positions(d), np.full(4, r), d1, d2)


def marker_positions(d: float) -> np.ndarray:
    """The four markers of eq. (7), shape (4, 2)."""
    return np.array([[0.0, d], [d, 0.0], [0.0, -d], [-d, 0.0]])


def squared_distances(p: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """h(q) of eq. (7) for a position (2,) or positions (M, 2): shape (4,) or (M, 4)."""
    diff = np.asarray(p)[..., None, :] - markers
    return np.einsum("...ij,...ij->...i", diff, diff)


def measurement_jacobian(p: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """C = ∂h/∂q (4, 3): rows 2 (p − F_i)ᵀ, zero in θ."""
    C = np.zeros((markers.shape[0], 3))
    C[:, :2] = 2.0 * (p - markers)
    return C


def distance_weight(dist: np.ndarray, d1: float, d2: float) -> np.ndarray:
    """w(δ) (see module docstring), elementwise."""
    tau = np.clip((np.asarray(dist) - d1) / (d2 - d1), 0.0, 1.0)
    return 1.0 - tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def distance_weight_derivative(dist: np.ndarray, d1: float, d2: float) -> np.ndarray:
    """dw/dδ, elementwise (zero outside (D1, D2))."""
    tau = np.clip((np.asarray(dist) - d1) / (d2 - d1), 0.0, 1.0)
    return -30.0 * tau**2 * (1.0 - tau) ** 2 / (d2 - d1)
