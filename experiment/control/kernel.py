"""One control step compiled (numba): the tasks, the stack, the Gramian and its gradient, the feedback, the
speed cap and the Euler sub-steps of :meth:`experiment.control.controller.Controller.step` in one call.

The Python-level calls cost more than the maths, so the step never leaves numba. Its inputs are grouped:

* ``X`` (N, 2) control points, ``usr_d`` (2,) the user's desired value, ``signals`` (8,) = q̂ (3), q̂̇ (3),
  u_h (2), ``P_inv`` (3, 3), the parameter ``s`` and the step ``dt``;
* ``basis`` (2, M, N): the constant sampled basis B0, B1 (eq. (3)); ``sensor`` (m, 3): marker x, y and the
  variance of one reading R_ii; ``prm``: :class:`StepParams`, the configuration as numbers.

The functions below are the pieces of the step, each a named stage; the task, stack and Gramian maths
live in :mod:`~experiment.control.tasks`, :mod:`~experiment.control.priority`,
:mod:`~experiment.control.gramian` and :mod:`~experiment.control.saturation`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from experiment.control.gramian import _gramian, _gramian_vjp, _log_norm_and_gbar
from experiment.control.priority import _prioritized
from experiment.control.saturation import fastest_point, stack_saturation, uniform_saturation
from experiment.control.spline import _basis_rows
from experiment.control.tasks import centroid, flatness_regularity, loop_length, point_on_path, state_coherency

Q_DOT_FROM_PATH = np.nan
"""Put in signals[3] to have q̂̇ computed from the path (the unicycle at q̂ under the flat inputs)."""


class StepParams(NamedTuple):
    """The controller's configuration as the compiled step reads it (see ControllerConfig for meanings)."""

    n_control: int
    period: float
    point_ahead: float
    ds: float
    sample_weight: float  # c = Δτ · f_m of the Gramian's sum (eq. (4))
    d1: float
    d2: float
    mu: float
    k_coherency: float
    k_regularity: float
    k_length: float
    k_user: float
    k_cg: float
    v_min: float
    v_guard: float
    length_desired: float
    beta: float
    cg_rate_max: float
    point_rate_max: float
    rank_eps: float
    sigma0: float
    lambda_max: float
    max_point_step: float
    max_substeps: int
    user_leash: float
    centroid_task: bool
    paper_feedback: bool
    stack_saturation: bool


class Rates(NamedTuple):
    """One evaluation of the stack at fixed x_c (what :func:`evaluate` returns)."""

    u: np.ndarray  # u_c after the speed cap (2N,)
    usr: np.ndarray  # the user's property now (2,)
    feedback: np.ndarray  # f_usr of eq. (5)
    log_norm: float  # log ‖G‖_μ
    grad: np.ndarray  # ∇ log ‖G‖_μ (2N,)
    values: np.ndarray  # task values: coherency (3), regularity, length, user (2)
    levels: np.ndarray  # Δu of each active level before the cap (K, 2N), highest first
    level_tasks: np.ndarray  # their task numbers (K,)
    cap_task: int  # the task the speed cap scaled (0: none; see experiment.control.saturation)
    cap_scale: float  # the factor it was scaled by


@njit(cache=True)
def flat_inputs(X, rows, v_guard):
    """u_γ = (v, ω) from the basis rows (3, N) at s_t (Section V); ω divides by max(v², v_guard²)."""
    d = rows @ X
    d1, d2 = d[1], d[2]
    v2 = d1 @ d1
    return np.sqrt(v2), (d2[1] * d1[0] - d1[1] * d2[0]) / max(v2, v_guard * v_guard)


@njit(cache=True)
def _tasks(X, rows_now, rows_ahead, basis, signals, usr_d, prm):
    """Tasks 1–4 (eqs. (8)–(10)) at x_c; also the samples of γ."""
    B0, B1 = basis[0], basis[1]
    p = B0 @ X
    dpath = B1 @ X
    v = np.sqrt(dpath[:, 0] ** 2 + dpath[:, 1] ** 2)
    q_hat, q_hat_dot, u_h = signals[0:3], signals[3:6], signals[6:8]
    t1 = state_coherency(X, rows_now[0], rows_now[1], rows_now[2], q_hat, q_hat_dot, prm.v_guard)
    t2 = flatness_regularity(B1, dpath, v, prm.ds, prm.v_min, prm.v_guard)
    t3 = loop_length(B1, dpath, v, prm.ds, prm.length_desired, prm.v_guard)
    if prm.centroid_task:
        t4 = centroid(B0, B1, p, dpath, v, prm.ds, usr_d, u_h, prm.v_guard)
    else:
        t4 = point_on_path(X, rows_ahead[0], rows_ahead[1], usr_d, u_h)
    return t1, t2, t3, t4, p


@njit(cache=True)
def _stack(t1, t2, t3, t4, prm):
    """Tasks 1–4 solved in priority order: u (⁴u), N₄, N₃, the levels and their task numbers.

    An all-zero (inactive) regularity task, a potential that is zero everywhere, is left out."""
    reg_active = False
    for x in t2.jacobian.ravel():
        if x != 0.0:
            reg_active = True
            break
    n = t1.jacobian.shape[1]
    rows = 6 + (1 if reg_active else 0)
    J_all = np.empty((rows, n))
    targets = np.empty(rows)
    sizes = np.empty(4 if reg_active else 3, dtype=np.int64)
    numbers = np.empty(sizes.size, dtype=np.int64)
    r = 0
    k = 0
    for task, gain, active, number in ((t1, prm.k_coherency, True, 1), (t2, prm.k_regularity, reg_active, 2),
                                       (t3, prm.k_length, True, 3), (t4, prm.k_user, True, 4)):
        if not active:
            continue
        m = task.value.shape[0]
        J_all[r : r + m] = task.jacobian
        targets[r : r + m] = -gain * task.value - task.drift
        sizes[k] = m
        numbers[k] = number
        r += m
        k += 1
    u, N4, N3, levels = _prioritized(J_all, targets, sizes, prm.rank_eps, prm.sigma0, prm.lambda_max)
    return u, N4, N3, levels, numbers


@njit(cache=True)
def _gradient(X, p, row_now, basis, P_inv, sensor, prm):
    """log ‖G‖_μ over the next full loop (eq. (4)) and its gradient w.r.t. x_c (2N,)."""
    markers, r_diag = sensor[:, 0:2], sensor[:, 2]
    p_now = row_now @ X
    G = _gramian(p, p_now, p_now, P_inv, markers, r_diag, prm.d1, prm.d2, prm.sample_weight)
    log_norm, G_bar = _log_norm_and_gbar(G, prm.mu)
    g_pos, g_start, g_end = _gramian_vjp(p, p_now, p_now, P_inv, markers, r_diag, prm.d1, prm.d2,
                                         prm.sample_weight, G_bar)
    grad = (basis[0].T @ g_pos + np.outer(row_now, g_start + g_end)).reshape(-1)
    return log_norm, grad


@njit(cache=True)
def _with_cg(u, levels, numbers, N4, grad, cg_task, prm):
    """⁵u = ⁴u + k₅ N₄ ∇ (eq. (11)), the CG step capped at cg_rate_max; the levels with it appended."""
    projected = N4 @ grad
    if not cg_task:
        return u, levels, numbers, projected
    du = prm.k_cg * projected  # eq. (11)
    size = np.sqrt(du @ du)
    if size > prm.cg_rate_max:
        du = du * (prm.cg_rate_max / size)
    all_levels = np.empty((levels.shape[0] + 1, u.size))
    all_levels[:-1] = levels
    all_levels[-1] = du
    all_numbers = np.append(numbers, 5)
    return u + du, all_levels, all_numbers, projected


@njit(cache=True)
def evaluate(X, usr_d, rows_now, rows_ahead, basis, signals, P_inv, sensor, prm, cg_task):
    """The stack, the CG task, the feedback (eq. (5)) and the speed cap at fixed x_c: :class:`Rates`."""
    t1, t2, t3, t4, p = _tasks(X, rows_now, rows_ahead, basis, signals, usr_d, prm)
    u4, N4, N3, levels, numbers = _stack(t1, t2, t3, t4, prm)
    log_norm, grad = _gradient(X, p, rows_now[0], basis, P_inv, sensor, prm)
    u, levels, numbers, projected = _with_cg(u4, levels, numbers, N4, grad, cg_task, prm)
    filtered = (grad if prm.paper_feedback else N3 @ grad) - projected
    feedback = prm.beta * (t4.jacobian @ filtered)  # eq. (5)
    if prm.stack_saturation:
        u, cap_task, cap_scale = stack_saturation(levels, numbers, u, prm.point_rate_max)
    else:
        u, cap_task, cap_scale = uniform_saturation(u, prm.point_rate_max)
    values = np.empty(7)
    values[0:3] = t1.value
    values[3] = t2.value[0]
    values[4] = t3.value[0]
    values[5:7] = t4.value
    return Rates(u, t4.value + usr_d, feedback, log_norm, grad, values, levels, numbers, cap_task, cap_scale)


@njit(cache=True)
def step_rows(s, prm):
    """Basis rows (3, N) at s_t and at s_t + s̃ (the point ahead)."""
    return _basis_rows(prm.n_control, prm.period, s), _basis_rows(prm.n_control, prm.period, s + prm.point_ahead)


@njit(cache=True)
def _observed_rate(X, rows_now, signals, prm):
    """signals with q̂̇ filled in from the path when signals[3] is NaN (see :data:`Q_DOT_FROM_PATH`)."""
    if not np.isnan(signals[3]):
        return signals
    v, w = flat_inputs(X, rows_now, prm.v_guard)
    out = signals.copy()
    out[3] = v * np.cos(signals[2])
    out[4] = v * np.sin(signals[2])
    out[5] = w
    return out


@njit(cache=True)
def evaluate_at(X, usr_d, signals, P_inv, s, cg_task, basis, sensor, prm):
    """:func:`evaluate` at the parameter s, q̂̇ filled in as :func:`control_step` does."""
    rows_now, rows_ahead = step_rows(s, prm)
    signals = _observed_rate(X, rows_now, signals, prm)
    return evaluate(X, usr_d, rows_now, rows_ahead, basis, signals, P_inv, sensor, prm, cg_task)


@njit(cache=True)
def control_step(X, usr_d, signals, P_inv, s, dt, cg_task, basis, sensor, params):
    """x_c ← x_c + u_c dt in Euler sub-steps (none moves a point more than max_point_step), usr_d ← usr_d +
    u_h dt (eq. (10)), then usr_d kept within user_leash of the point.

    ``params`` is :func:`param_array` of the :class:`StepParams` (an array crosses into numba for a fraction
    of what a 28-field tuple costs). Returns plain arrays (a NamedTuple costs more than the step's maths to
    hand back to Python): X, usr_d, and of the first sub-step u_c, usr, f_usr, ∇ log‖G‖_μ and the task
    values (see :class:`Rates`), then ``scalars`` = (log ‖G‖_μ, the most important task any sub-step's cap
    scaled (0: none), its smallest scale, the number of sub-steps, 1.0 if all Gramians were positive
    definite, the flat inputs v and ω of the new path at s_t, the loop length; :func:`step_scalars`).
    """
    prm = unpack_params(params)
    X, usr_d, first, cap_task, cap_scale, substeps, finite, inputs = euler_substeps(
        X, usr_d, signals, P_inv, s, dt, cg_task, basis, sensor, prm)
    scalars = step_scalars(first, cap_task, cap_scale, substeps, finite, inputs, prm, 0)
    return X, usr_d, first.u, first.usr, first.feedback, first.grad, first.values, scalars


@njit(cache=True)
def step_scalars(first, cap_task, cap_scale, substeps, finite, inputs, prm, extra):
    """The scalars of :func:`control_step` as one array, with ``extra`` more entries left for the caller."""
    out = np.empty(8 + extra)
    out[0], out[1], out[2], out[3] = first.log_norm, cap_task, cap_scale, substeps
    out[4], out[5], out[6] = 1.0 if finite else 0.0, inputs[0], inputs[1]
    out[7] = first.values[4] + prm.length_desired  # the loop length (task 3's value is L − L_d)
    return out


@njit(cache=True)
def euler_substeps(X, usr_d, signals, P_inv, s, dt, cg_task, basis, sensor, prm):
    """The sub-steps of :func:`control_step`: (X, usr_d, the first sub-step's :class:`Rates`, cap task and
    scale over the sub-steps, the number of sub-steps, all Gramians positive definite, (v, ω) at s_t)."""
    rows_now, rows_ahead = step_rows(s, prm)
    signals = _observed_rate(X, rows_now, signals, prm)
    u_h = signals[6:8]
    first = evaluate(X, usr_d, rows_now, rows_ahead, basis, signals, P_inv, sensor, prm, cg_task)
    rates = first
    finite = np.isfinite(first.log_norm)
    cap_task, cap_scale = first.cap_task, first.cap_scale
    remaining = dt
    substeps = 0
    while True:
        if substeps > 0:
            rates = evaluate(X, usr_d, rows_now, rows_ahead, basis, signals, P_inv, sensor, prm, cg_task)
            finite = finite and np.isfinite(rates.log_norm)
            cap_task, cap_scale = _worst_cap(cap_task, cap_scale, rates.cap_task, rates.cap_scale)
        u = rates.u
        fastest = fastest_point(u)
        h = remaining
        if fastest * remaining > prm.max_point_step:
            h = prm.max_point_step / fastest
        X = X + h * u.reshape(-1, 2)
        usr_d = usr_d + h * u_h
        remaining -= h
        substeps += 1
        if remaining <= 1e-12:
            break
        if substeps == prm.max_substeps:  # out of sub-steps: finish the step with the last rate
            X = X + remaining * u.reshape(-1, 2)
            usr_d = usr_d + remaining * u_h
            break
    usr_d = _leashed(usr_d, first.usr, prm.user_leash)
    inputs = flat_inputs(X, rows_now, prm.v_guard)
    return X, usr_d, first, cap_task, cap_scale, substeps, finite, inputs


def param_array(prm: StepParams) -> np.ndarray:
    """The :class:`StepParams` as one float64 array, in field order (integers and flags are exact in it)."""
    return np.array([float(x) for x in prm], dtype=np.float64)


@njit(cache=True)
def unpack_params(a):
    """:class:`StepParams` from :func:`param_array` (the same numbers, the integers and flags restored)."""
    return StepParams(
        int(a[0]), a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13], a[14], a[15],
        a[16], a[17], a[18], a[19], a[20], a[21], a[22], int(a[23]), a[24], a[25] != 0.0, a[26] != 0.0,
        a[27] != 0.0,
    )


@njit(cache=True)
def _worst_cap(task, scale, new_task, new_scale):
    """The cap report over sub-steps: the most important task scaled (the smallest number ≥ 1), its least scale."""
    if new_task == 0:
        return task, scale
    if task == 0 or new_task < task:
        return new_task, new_scale
    if new_task == task:
        return task, min(scale, new_scale)
    return task, scale


@njit(cache=True)
def _leashed(usr_d, usr, leash):
    """Anti-windup of eq. (10): usr_d within ``leash`` of the controlled point (see Controller.step)."""
    gap = usr_d - usr
    dist = np.hypot(gap[0], gap[1])
    if dist > leash:
        return usr + gap * (leash / dist)
    return usr_d
