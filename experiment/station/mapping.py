"""Browser input → the rate command u_h (m/s): the haptic device's own mapping, on a virtual handle.

The haptic device maps the handle's displacement to u_h with
:func:`experiment.devices.mapping.handle_to_rate` (the ``[device]`` protocol keys: a dead band, a gain,
a top rate; u_h of eq. (10), usr_d' = u_h). A browser has no handle, so each input gives a *deflection*
d in the unit disc, which places a virtual handle at p = d · reach in the world frame, where
reach = dead_band_m + max_rate_m_s / gain_per_s is the displacement at which the device reaches its top
rate (≈ 8.7 cm with the defaults). Then u_h = handle_to_rate(p): zero inside the dead band, rising
continuously to max_rate_m_s at |d| = 1 — the same curve the participant would feel on the handle.

How each input gives d (``static/input.js``):

* keyboard — arrows or WASD: d = the unit vector of the keys held (right − left, up − down), so a
  diagonal is as fast as a straight line (the top rate); no key, d = 0;
* mouse — press on the scene and drag: d = drag vector / 120 px (screen up = +y), clipped to the unit
  disc; released, d = 0;
* gamepad (the browser's Gamepad API) — the left stick (axes 0, 1; stick up = +y), with a radial dead
  zone of 0.15 rescaled so that d grows from 0 at the dead zone to 1 at full tilt; the d-pad acts as
  the arrow keys.

Several inputs at once add up, clipped to the unit disc. Screen up is world +y; screen right is +x.
"""

from __future__ import annotations

import math

import numpy as np

from experiment.devices.mapping import DeviceConfig, handle_to_rate


def reach(cfg: DeviceConfig) -> float:
    """The virtual handle's displacement (m) at full deflection: where the rate reaches its top."""
    return cfg.dead_band_m + cfg.max_rate_m_s / cfg.gain_per_s


def world_frame(cfg: DeviceConfig) -> DeviceConfig:
    """``cfg`` for a virtual handle placed in world coordinates (axes +x, +y; centre at the origin)."""
    return cfg.model_copy(update={"axes": ("+x", "+y"), "centre_m": (0.0, 0.0, 0.0)})


def deflection_to_rate(dx: float, dy: float, cfg: DeviceConfig) -> np.ndarray:
    """u_h (m/s) for a deflection (dx, dy) (module docstring); non-finite parts count as 0, the deflection
    is clipped to the unit disc. ``cfg`` must be in the world frame (:func:`world_frame`)."""
    dx = dx if math.isfinite(dx) else 0.0
    dy = dy if math.isfinite(dy) else 0.0
    m = math.hypot(dx, dy)
    if m > 1.0:
        dx, dy = dx / m, dy / m
    r = reach(cfg)
    return handle_to_rate((dx * r, dy * r, 0.0), cfg)
