"""Closed (periodic) uniform cubic B-spline: the robot's path γ(x_c, s) of eq. (3).

The flat outputs (x, y) of the unicycle are γ(s) = B_s(s) x_c (eq. (3)) with N control points
x_c = (x_{c,1}, …, x_{c,N}) ∈ R^{2N}. Here the spline is *closed*: uniform knots, periodic basis, so
γ, γ', γ'' are continuous across the seam. The parameter s is time over one loop of period T (the robot
runs the loop persistently, ṡ = 1), so segment j covers s ∈ [jT/N, (j+1)T/N).

Control points are held as an (N, 2) array; the flattened vector x_c is its row-major ravel
(x_1, y_1, x_2, y_2, …), so ∂γ/∂x_c = B_s ⊗ I_2.

With the knots fixed, the basis values at fixed sample points are constant matrices: position and
derivatives at all M samples are the matrix products B0 @ X, B1 @ X, B2 @ X. :class:`SampledBasis`
precomputes them once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


def _segment(n_control: int, period: float, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and local parameter t ∈ [0, 1) of the loop parameter s (any real, wrapped)."""
    u = np.mod(np.asarray(s, dtype=float) * (n_control / period), n_control)
    seg = np.floor(u)
    t = u - seg
    seg = seg.astype(int) % n_control
    return seg, t


def _local_basis(t: np.ndarray, derivative: int) -> np.ndarray:
    """The four uniform cubic B-spline blending functions (or a derivative in t) at t: shape (..., 4)."""
    t = np.asarray(t, dtype=float)
    if derivative == 0:
        omt = 1.0 - t
        cols = (omt**3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3)
    elif derivative == 1:
        cols = (-3 * (1 - t) ** 2, 9 * t**2 - 12 * t, -9 * t**2 + 6 * t + 3, 3 * t**2)
    elif derivative == 2:
        cols = (6 * (1 - t), 18 * t - 12, -18 * t + 6, 6 * t)
    else:
        raise ValueError(f"derivative must be 0, 1 or 2, got {derivative}")
    return np.stack(cols, axis=-1) / 6.0


def basis_matrix(n_control: int, period: float, s: np.ndarray | float, derivative: int = 0) -> np.ndarray:
    """Rows of the closed-spline basis B_s^{(derivative)}(s) (eq. (3)): shape (len(s), N), or (N,) for scalar s.

    Derivatives are with respect to the loop parameter s (seconds), i.e. they include (N/T)^derivative.
    """
    scalar = np.ndim(s) == 0
    seg, t = _segment(n_control, period, np.atleast_1d(s))
    local = _local_basis(t, derivative) * (n_control / period) ** derivative
    rows = np.zeros((seg.size, n_control))
    idx = (seg[:, None] + np.arange(4)[None, :]) % n_control
    np.add.at(rows, (np.arange(seg.size)[:, None], idx), local)
    return rows[0] if scalar else rows


@njit(cache=True)
def _basis_rows(n_control: int, period: float, s: float) -> np.ndarray:
    u = (s * n_control / period) % n_control
    seg = int(u)
    if seg >= n_control:  # u rounded up to exactly N
        seg = 0
    t = u - seg
    t2, t3, omt = t * t, t * t * t, 1.0 - t
    k1 = n_control / period / 6.0
    k2 = k1 * n_control / period
    rows = np.zeros((3, n_control))
    local = (
        (omt * omt * omt / 6.0, (3 * t3 - 6 * t2 + 4) / 6.0, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6.0, t3 / 6.0),
        (-3 * omt * omt * k1, (9 * t2 - 12 * t) * k1, (-9 * t2 + 6 * t + 3) * k1, 3 * t2 * k1),
        (6 * omt * k2, (18 * t - 12) * k2, (-18 * t + 6) * k2, 6 * t * k2),
    )
    for d in range(3):
        for k in range(4):
            rows[d, (seg + k) % n_control] += local[d][k]
    return rows


def basis_rows(n_control: int, period: float, s: float) -> np.ndarray:
    """Basis rows of γ, γ', γ'' at one parameter s: shape (3, N). The scalar fast path of the control step."""
    return _basis_rows(int(n_control), float(period), float(s))


def evaluate(control_points: np.ndarray, period: float, s: np.ndarray | float, derivative: int = 0) -> np.ndarray:
    """γ^{(derivative)}(s) for control points of shape (N, 2): shape (len(s), 2) or (2,)."""
    n = control_points.shape[0]
    return basis_matrix(n, period, s, derivative) @ control_points


@dataclass(frozen=True)
class SampledBasis:
    """Basis matrices of a closed spline at M fixed, uniform samples s_k = kT/M over one loop.

    ``b0``, ``b1``, ``b2`` are (M, N); ``ds`` = T/M is the quadrature weight. Because the path is
    periodic, the rectangle rule over uniform samples is the trapezoid rule for every loop integral
    (length, centroid, Gramian); for M = 64 and a C² path its relative error is of order 1e-5.
    """

    n_control: int
    period: float
    n_samples: int
    s: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    b2: np.ndarray

    @property
    def ds(self) -> float:
        return self.period / self.n_samples

    @classmethod
    def build(cls, n_control: int, period: float, n_samples: int) -> SampledBasis:
        if n_control < 4:
            raise ValueError(f"a closed cubic B-spline needs at least 4 control points, got {n_control}")
        s = np.arange(n_samples) * (period / n_samples)
        mats = [basis_matrix(n_control, period, s, d) for d in range(3)]
        for m in mats:
            m.setflags(write=False)
        s.setflags(write=False)
        return cls(n_control, period, n_samples, s, *mats)


def fit_control_points(basis: SampledBasis, points: np.ndarray) -> np.ndarray:
    """Least-squares control points (N, 2) whose samples best match ``points`` (M, 2)."""
    sol, *_ = np.linalg.lstsq(basis.b0, points, rcond=None)
    return sol


def circle_through_pose(
    basis: SampledBasis, pose: np.ndarray, length: float, s0: float = 0.0
) -> np.ndarray:
    """Control points of a counter-clockwise circle of circumference ``length`` that passes through the
    pose (x, y, θ) at parameter s0 with tangent along θ: the initial path x_{c,0}."""
    r = length / (2 * np.pi)
    x, y, th = pose
    phi0 = th - np.pi / 2  # angle of the pose seen from the circle's centre
    centre = np.array([x, y]) - r * np.array([np.cos(phi0), np.sin(phi0)])
    phi = phi0 + 2 * np.pi * (basis.s - s0) / basis.period
    pts = centre + r * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return fit_control_points(basis, pts)
