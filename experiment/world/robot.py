"""The real robot of the simulated world: the unicycle of eq. (6) driven by the commanded (v, ω) plus
actuation noise (wheel slip, odometry without a gyro).

The noise is white and held over each control step of length dt: u_real = u + n, n ~ N(0, diag(σ²)).
It can be given two ways (:class:`experiment.world.plant.PlantConfig`):

* ``actuation_noise_density`` = (q_v, q_ω) in m²/s and rad²/s — the variance per second of the random
  walk it adds to the distance driven and to the heading. Per step σ² = q / dt, so after a time t the
  heading has drifted with variance q_ω t whatever the control rate: a protocol run at 20 Hz and at
  100 Hz simulates the same robot. (The heading's spread after 10 s is √(10 q_ω).)
* ``actuation_noise_std`` = (σ_v, σ_ω) per control step (navstudy's first rule, kept so that older logs
  re-simulate exactly): the drift then grows as √dt — at 20 Hz σ_θ(10 s) = σ_ω √(10 · 0.05).

The filter is told the same noise (its Q_u = diag(σ²)), so its Q follows from the simulated world.
"""

from __future__ import annotations

import numpy as np

from experiment.control.unicycle import unicycle_step


def actuation_noise_std(density: tuple[float, float] | None, per_step_std: tuple[float, float],
                        dt: float) -> np.ndarray:
    """σ of the noise on (v, ω) held over one step of dt: √(q / dt) from a density, else the per-step σ."""
    if density is None:
        return np.asarray(per_step_std)
    return np.sqrt(np.asarray(density, dtype=float) / dt)


def heading_drift_std(density_omega: float, seconds: float) -> float:
    """The heading's spread after ``seconds`` of driving under the density q_ω (no measurements)."""
    return float(np.sqrt(density_omega * seconds))


def move(q: np.ndarray, u: np.ndarray, dt: float, noise_std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The true pose after dt under the commanded u = (v, ω) and the actuation noise (two normals drawn)."""
    u_real = u + rng.standard_normal(2) * noise_std
    return unicycle_step(q, u_real, dt)
