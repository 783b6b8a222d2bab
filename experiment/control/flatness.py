"""The unicycle's flat map (Section V): state and inputs from the flat outputs ζ = γ(s) = (x, y).

θ = atan2(ζ̇₂, ζ̇₁),  v = ‖ζ̇‖,  ω = (ζ̈₂ ζ̇₁ − ζ̇₂ ζ̈₁) / (ζ̇₁² + ζ̇₂²).
The map is singular at v = 0 (the flatness regularity task keeps v away from it).
"""

from __future__ import annotations

import numpy as np


def heading(d1: np.ndarray) -> np.ndarray:
    """θ from γ' (…, 2)."""
    return np.arctan2(d1[..., 1], d1[..., 0])


def speed(d1: np.ndarray) -> np.ndarray:
    """v = ‖γ'‖ from γ' (…, 2)."""
    return np.hypot(d1[..., 0], d1[..., 1])


def angular_rate(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """ω = (γ''_y γ'_x − γ'_y γ''_x) / ‖γ'‖² from γ', γ'' (…, 2)."""
    return (d2[..., 1] * d1[..., 0] - d1[..., 1] * d2[..., 0]) / (d1[..., 0] ** 2 + d1[..., 1] ** 2)
