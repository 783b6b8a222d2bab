"""Bounding the speed of the control points without breaking the priority order of the stack.

The rate u_c = Σ_k Δu_k is a sum of the stack's levels, highest priority first: Δu_k = ᵏu − ᵏ⁻¹u for the
tasks 1–4 (:mod:`experiment.control.priority`) and Δu_5 = k₅ N₄ ∇ log‖G‖_μ, the CG ascent (eq. (11)). Each
Δu_k lies in the null space of the tasks above it, so scaling Δu_k — or any lower level — leaves the rates
J_i u_c of every task i < k exactly as the stack set them.

When a control point would move faster than ``point_rate_max`` (Explicit Euler on ẋ_c = u_c is only
accurate while a step moves the path little), two rules are available (``ControllerConfig.saturation``):

* ``"stack"`` — speed is taken from the lowest priority first: Δu_5 is scaled by the largest α ∈ [0, 1]
  that meets the cap; only if the cap is not met even with Δu_5 = 0 is Δu_5 dropped and Δu_4 (the user's
  task) scaled, and so on up to the coherency task, which alone is scaled when nothing below it is left.
  The scaled level is reported: 5 means only the CG ascent gave way; 1–4 that a task of Problem 1 had to.
* ``"uniform"`` — navstudy's first rule (kept so that older logs re-simulate exactly): the whole u_c is
  scaled by cap / fastest, which keeps its direction but slows every task, the coherency task included
  (reported as level 1).

For one level the largest feasible α solves, per control point j with base b_j (what is kept of the
levels above) and step d_j (the level being scaled), ‖b_j + α d_j‖² = cap²: a convex quadratic in α that
is ≤ 0 at α = 0, so the feasible set is [0, α_j] with α_j its larger root; α = min(1, min_j α_j).
"""

from __future__ import annotations

import numpy as np
from numba import njit

SATURATION_RULES = ("uniform", "stack")


@njit(cache=True)
def fastest_point(u: np.ndarray) -> float:
    """The largest speed ‖(u_{2j}, u_{2j+1})‖ of any control point."""
    speeds = np.sqrt(u[0::2] ** 2 + u[1::2] ** 2)
    return speeds.max()


@njit(cache=True)
def largest_feasible_scale(base: np.ndarray, step: np.ndarray, cap: float) -> float:
    """Largest α ∈ [0, 1] with ‖base_j + α step_j‖ ≤ cap for every point j (every ‖base_j‖ ≤ cap)."""
    cap2 = cap * cap
    alpha = 1.0
    for j in range(base.size // 2):
        bx, by, dx, dy = base[2 * j], base[2 * j + 1], step[2 * j], step[2 * j + 1]
        bb, bd, dd = bx * bx + by * by, bx * dx + by * dy, dx * dx + dy * dy
        if bb + 2.0 * bd + dd <= cap2:  # α = 1 is feasible for this point
            continue
        slack = max(cap2 - bb, 0.0)
        root = np.sqrt(bd * bd + dd * slack)
        # the larger root of dd α² + 2 bd α − slack, in the form without cancellation
        a_j = slack / (bd + root) if bd > 0.0 else (root - bd) / dd
        alpha = min(alpha, a_j)
    return max(alpha, 0.0)


@njit(cache=True)
def stack_saturation(levels: np.ndarray, tasks: np.ndarray, u: np.ndarray, cap: float):
    """The "stack" rule: (u_c, task scaled or 0, its scale α) for the levels (K, 2N), highest first.

    ``tasks`` (K,) gives the task number (1–5) of each level; ``u`` is their sum as the stack computed
    it, returned unchanged when no point exceeds the cap.
    """
    if fastest_point(u) <= cap:
        return u, 0, 1.0
    below = np.zeros(u.size)
    partial = np.zeros((levels.shape[0], u.size))
    for k in range(levels.shape[0]):
        below = below + levels[k]
        partial[k] = below
    for k in range(levels.shape[0] - 1, -1, -1):
        base = partial[k - 1] if k > 0 else np.zeros(u.size)
        if fastest_point(base) <= cap:
            alpha = largest_feasible_scale(base, levels[k], cap)
            return base + alpha * levels[k], tasks[k], alpha
    return np.zeros(u.size), tasks[0], 0.0  # not reached: the empty sum meets any cap ≥ 0


@njit(cache=True)
def uniform_saturation(u: np.ndarray, cap: float):
    """The "uniform" rule: (u_c · cap / fastest, 1, cap / fastest) when a point exceeds the cap."""
    fastest = fastest_point(u)
    if fastest > cap:
        return u * (cap / fastest), 1, cap / fastest
    return u, 0, 1.0
