"""The real range sensor of the simulated world: a noisy reading of eq. (7) at the true position.

Built on :mod:`experiment.control.sensor_model` (the markers and the weight w(δ) of Section V); the noise of
marker i has variance R_ii / w_i², so a marker beyond D2 gives no reading at all.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def sense_kernel(p_true, markers, r_diag, d1, d2, noise):
    """The reading (z, w) of :func:`sense` given its standard normals ``noise`` (one per marker)."""
    m = markers.shape[0]
    z = np.full(m, np.nan)
    w = np.zeros(m)
    for i in range(m):
        dx, dy = p_true[0] - markers[i, 0], p_true[1] - markers[i, 1]
        d2_sq = dx * dx + dy * dy
        dist = np.sqrt(d2_sq)
        tau = min(max((dist - d1) / (d2 - d1), 0.0), 1.0)
        w[i] = 1.0 - tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        if w[i] > 0.0:
            z[i] = d2_sq + noise[i] * np.sqrt(r_diag[i]) / w[i]
    return z, w


def sense(
    p_true: np.ndarray,
    markers: np.ndarray,
    r_diag: np.ndarray,
    d1: float,
    d2: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One reading of the sensor at the true position: (z, w).

    The noise of marker i has variance R_ii / w_i² (it grows with the distance, Section V); beyond D2
    (w = 0) no reading exists and z_i is NaN. The sensor reports its weights with the reading (a real
    range sensor reports its signal quality), so the filter weights each reading consistently. One
    standard normal is drawn per marker every reading, used or not, so the random stream does not depend
    on where the robot is.
    """
    noise = rng.standard_normal(markers.shape[0])
    return sense_kernel(np.asarray(p_true, dtype=float)[:2].copy(), markers, r_diag, float(d1), float(d2), noise)
