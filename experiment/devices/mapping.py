"""Handle → command and force → handle: the mapping of a live device, as protocol data (``[device]``).

The participant moves the handle; its displacement from ``centre_m`` (device frame), seen through
``axes``, drives the rate of the controlled point, u_h of eq. (10) (usr_d' = u_h):

    d   = A · (p − centre)                 A: 2 × 3, rows picked from the device axes by ``axes``
    u_h = 0                                 if |d| ≤ dead_band_m
    u_h = gain · (|d| − dead_band_m) · d/|d|, then at most max_rate_m_s long

so the rate rises continuously from zero at the edge of the dead band. The force of CG-H — f_usr of
eq. (5) times ``[feedback] force_gain``, saturated at ``[feedback] force_max`` (world frame, N) — goes back
through the same axes, f_device = Aᵀ · f, and is clamped to the device's safe limit
(``force_limit_n``, at most the driver's own limit) by the device thread, which also ramps it in over
``ramp_in_s`` at the start of a trial and out over ``ramp_out_s`` at its end.

Defaults are the paper's device, the Force Dimension Omega.6 (workspace ∅ 160 × 110 mm, i.e. about
±0.08 m; 12 N continuous), with the frame the SDK uses: x towards the participant, y to their right,
z up. The screen's world x is to the right and world y away from the participant (up the screen), so
``axes = ["+y", "-x"]``: pushing the handle away moves the point up the screen. ``gain_per_s = 6`` maps
the ±0.08 m half-workspace to ≈ 0.5 m/s (``max_rate_m_s``), the simulated operators' device constants
(:class:`experiment.operators.model.OperatorParams` ``rate_gain``, ``max_rate``).

The watchdog: the device thread zeroes the force when the control loop has not asked for a command for
``stall_timeout_ms`` (a stall) or the device has sent nothing for ``silence_timeout_ms``; both must stay
below 90 ms so that the force is zero within 100 ms of the stall (one device-thread tick later).
"""

from __future__ import annotations

import math

import numpy as np

# The [device] section's model is protocol data (experiment.protocol), re-exported here beside its mapping.
from experiment.protocol import AXES, OMEGA6_SAFE_FORCE_N, DeviceConfig

__all__ = ["AXES", "OMEGA6_SAFE_FORCE_N", "DeviceConfig", "axis_matrix", "handle_to_rate", "force_to_device",
           "clamp_force", "ramp", "outside_workspace", "device_config"]


def axis_matrix(axes: tuple[str, str]) -> np.ndarray:
    """A (2 × 3): world (x, y) = A · device (x, y, z), from ``axes`` such as ("+y", "-x")."""
    a = np.zeros((2, 3))
    for row, spec in enumerate(axes):
        a[row, "xyz".index(spec[1])] = 1.0 if spec[0] == "+" else -1.0
    return a


def handle_to_rate(position, cfg: DeviceConfig) -> np.ndarray:
    """u_h (m/s, world frame) of eq. (10) for a handle at ``position`` (m, device frame); module docstring."""
    d = axis_matrix(cfg.axes) @ (np.asarray(position, dtype=float) - np.asarray(cfg.centre_m))
    r = float(np.hypot(d[0], d[1]))
    if r <= cfg.dead_band_m:
        return np.zeros(2)
    speed = min(cfg.gain_per_s * (r - cfg.dead_band_m), cfg.max_rate_m_s)
    return d * (speed / r)


def force_to_device(force, cfg: DeviceConfig) -> tuple[float, float, float]:
    """The world-frame force (fx, fy) in N as a device-frame force (Aᵀ · f); not yet clamped or ramped."""
    f = axis_matrix(cfg.axes).T @ np.asarray(force, dtype=float).reshape(2)
    return float(f[0]), float(f[1]), float(f[2])


def clamp_force(force: tuple[float, float, float], limit: float) -> tuple[float, float, float]:
    """``force`` scaled down to at most ``limit`` N long; a non-finite force becomes zero."""
    fx, fy, fz = force
    size = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(size):
        return 0.0, 0.0, 0.0
    if size <= limit:
        return fx, fy, fz
    s = limit / size
    return fx * s, fy * s, fz * s


def ramp(x: float) -> float:
    """Smooth 0 → 1 over x in [0, 1] (raised cosine: no jump in force or in its rate at either end)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * x)


def outside_workspace(position: tuple[float, float, float], half: tuple[float, float, float]) -> bool:
    """True when ``position`` (device frame) is beyond the device's half-extents ``half`` on some axis."""
    return any(abs(p) > h for p, h in zip(position, half, strict=True))


def device_config(protocol) -> DeviceConfig:
    """The protocol's ``[device]`` section (its ``device`` field), or the defaults when it has none."""
    section = getattr(protocol, "device", None)
    if section is None:
        return DeviceConfig()
    if isinstance(section, DeviceConfig):
        return section
    data = section.model_dump() if hasattr(section, "model_dump") else dict(section)
    return DeviceConfig.model_validate(data)
