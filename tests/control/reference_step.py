"""An independent reference of one whole control step, in plain numpy (no numba, no navstudy code).

It is written from the paper (eqs. (3)–(11), the Appendix) and the documented choices of navstudy, not from
the compiled kernel, and computes every derivative a different way:

* the spline (eq. (3)) with :class:`scipy.interpolate.BSpline` on periodic knots;
* every task Jacobian and the gradient of log‖G‖_μ by complex-step differentiation (f(x + i h)/h, exact
  to rounding) of the task values and of log‖G‖_μ = (1/μ) log tr(G^μ) (μ an integer), G summed as
  Φᵀ Cᵀ R_W⁻¹ C Φ matrices over the samples (eq. (4));
* the stack with the Appendix's projectors N_k = N_{k−1} − (J_k N_{k−1})^† (J_k N_{k−1}) (numpy's
  pseudo-inverse) and the damped inverse singular values of :mod:`experiment.control.priority`'s rule;
* the speed cap of the "stack" rule by bisection (the kernel solves a quadratic).

:func:`control_step` returns what ``Controller.step`` returns, as a dict.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

H = 1e-30  # complex step


def basis(cfg, s, derivative: int = 0) -> np.ndarray:
    """Rows (len(s), N) of the closed uniform cubic B-spline's basis (or a derivative in s) at s."""
    n, period = cfg.n_control, cfg.period
    knots = np.arange(-3, n + 4, dtype=float)
    u = np.mod(np.atleast_1d(np.asarray(s, dtype=float)) * n / period, n)
    rows = np.zeros((u.size, n))
    for j in range(n + 3):
        coef = np.zeros(n + 3)
        coef[j] = 1.0
        spline = BSpline(knots, coef, 3)
        if derivative:
            spline = spline.derivative(derivative)
        rows[:, j % n] += spline(u) * (n / period) ** derivative
    return rows


def complex_step_jacobian(f, x: np.ndarray) -> np.ndarray:
    """∂f/∂x (m, x.size) of a complex-analytic f by complex steps, one per coordinate (batched)."""
    steps = x.reshape(1, -1).astype(complex) + 1j * H * np.eye(x.size)
    values = f(steps.reshape((x.size, *x.shape)))
    return np.imag(values).reshape(x.size, -1).T / H


class Geometry:
    """The configuration's basis matrices, computed once."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.ds = cfg.period / cfg.n_samples
        samples = np.arange(cfg.n_samples) * self.ds
        self.B0, self.B1 = basis(cfg, samples, 0), basis(cfg, samples, 1)

        self._rows: dict[float, list[np.ndarray]] = {}

    def rows(self, s: float) -> list[np.ndarray]:
        """Basis rows of γ, γ', γ'' at s."""
        if s not in self._rows:
            self._rows[s] = [basis(self.cfg, s, d)[0] for d in range(3)]
        return self._rows[s]


# --- tasks (values, complex-analytic in X; X has shape (..., N, 2)) ------------------------------------
def heading_value(X, b1, theta_hat):
    """θ(γ'(s)) − θ̂ wrapped; the heading of a complex γ' is θ_real + atan(cross/dot) against its real part."""
    d = np.einsum("n,...nc->...c", b1, X)
    ref = np.real(d)
    theta0 = np.arctan2(ref[..., 1], ref[..., 0])
    cross = ref[..., 0] * d[..., 1] - ref[..., 1] * d[..., 0]
    rel = np.arctan(cross / (ref[..., 0] * d[..., 0] + ref[..., 1] * d[..., 1]))
    return np.angle(np.exp(1j * (theta0 - theta_hat))) + rel


def coherency_value(X, rows, q_hat):
    p = np.einsum("n,...nc->...c", rows[0], X)
    return np.concatenate([p - q_hat[:2], heading_value(X, rows[1], q_hat[2])[..., None]], axis=-1)


def speeds(geo, X):
    d = np.einsum("kn,...nc->...kc", geo.B1, X)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def regularity_value(geo, X):
    v, v_min = speeds(geo, X), geo.cfg.v_min
    inside = np.real(v) < v_min
    pot = np.where(inside, 0.5 * (1.0 / np.where(inside, v, 1.0) - 1.0 / v_min) ** 2, 0.0)
    return geo.ds * pot.sum(axis=-1, keepdims=True)


def length_value(geo, X):
    return geo.ds * speeds(geo, X).sum(axis=-1, keepdims=True) - geo.cfg.length_desired


def user_value(geo, X, s, usr_d):
    cfg = geo.cfg
    if cfg.user_task == "point":
        return np.einsum("n,...nc->...c", geo.rows(s + cfg.point_ahead)[0], X) - usr_d
    p, v = np.einsum("kn,...nc->...kc", geo.B0, X), speeds(geo, X)
    return np.einsum("...k,...kc->...c", v, p) / v.sum(axis=-1)[..., None] - usr_d


def flat_inputs(geo, X, s):
    """(v, ω) of the path at s (Section V: v = ‖ζ̇‖, ω = (ζ̈₂ ζ̇₁ − ζ̇₂ ζ̈₁)/(ζ̇₁² + ζ̇₂²))."""
    _, b1, b2 = geo.rows(s)
    d1, d2 = b1 @ X, b2 @ X
    return np.array([np.hypot(*d1), (d2[1] * d1[0] - d1[1] * d2[0]) / (d1 @ d1)])


def tasks(geo, X, s, q_hat, q_hat_dot, usr_d, u_h):
    """[(value, Jacobian, drift)] of tasks 1–4 (ᶦȯ = J u_c + drift)."""
    cfg, rows = geo.cfg, geo.rows(s)
    v, w = flat_inputs(geo, X, s)
    fns = [lambda Y: coherency_value(Y, rows, q_hat), lambda Y: regularity_value(geo, Y),
           lambda Y: length_value(geo, Y), lambda Y: user_value(geo, Y, s, usr_d)]
    drifts = [np.array([*(rows[1] @ X), w]) - q_hat_dot, np.zeros(1), np.zeros(1),
              (geo.rows(s + cfg.point_ahead)[1] @ X - u_h) if cfg.user_task == "point" else -u_h]
    out = []
    for f, drift in zip(fns, drifts, strict=True):
        out.append((np.real(f(X.astype(complex))), complex_step_jacobian(f, X), drift))
    return out


# --- the Gramian (eq. (4)) and log‖G‖_μ -------------------------------------------------------------
def smootherstep_weight(dist, d1, d2):
    tau = (dist - d1) / (d2 - d1)
    w = 1.0 - tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    return np.where(np.real(dist) <= d1, 1.0, np.where(np.real(dist) >= d2, 0.0, w))


def gramian(geo, X, s, P_inv, r_diag):
    """G = Φ(t, t_f)ᵀ P⁻¹ Φ(t, t_f) + Σ_k c Φ_kᵀ Cᵀ R_W⁻¹ C Φ_k over the next full loop; Φ(t, t_f) = I."""
    cfg, sensor = geo.cfg, geo.cfg.sensor
    p = np.einsum("kn,...nc->...kc", geo.B0, X)  # (..., M, 2)
    p_f = np.einsum("n,...nc->...c", geo.rows(s)[0], X)[..., None, :]
    diff = p[..., :, None, :] - sensor.markers  # (..., M, m, 2)
    dist = np.sqrt((diff**2).sum(axis=-1))
    C = np.concatenate([2.0 * diff, np.zeros((*diff.shape[:-1], 1))], axis=-1)  # ∂h/∂q, (..., M, m, 3)
    R_W_inv = smootherstep_weight(dist, sensor.d1, sensor.d2) ** 2 / r_diag
    Phi = np.broadcast_to(np.eye(3), (*p.shape[:-1], 3, 3)).astype(p.dtype)
    Phi[..., 0, 2] = p_f[..., 1] - p[..., 1]
    Phi[..., 1, 2] = -(p_f[..., 0] - p[..., 0])
    CPhi = np.einsum("...kmi,...kij->...kmj", C, Phi)
    info = np.einsum("...kmi,...km,...kmj->...ij", CPhi, R_W_inv, CPhi)
    return P_inv + geo.ds * cfg.measurement_rate * info


def log_schatten(G, mu):
    """log‖G‖_μ = (1/μ) log tr(G^μ) for an integer μ < 0 (complex-analytic in G)."""
    power = np.linalg.matrix_power(np.linalg.inv(G), int(-mu))
    return np.log(np.trace(power, axis1=-2, axis2=-1)) / mu


def log_norm_and_gradient(geo, X, s, P_inv, r_diag):
    mu = geo.cfg.mu
    assert float(mu).is_integer(), "the reference needs an integer μ"

    def f(Y):
        return log_schatten(gramian(geo, Y, s, P_inv, r_diag), mu)

    return float(np.real(f(X.astype(complex)))), complex_step_jacobian(f, X)[0]


# --- the stack (Appendix) ---------------------------------------------------------------------------
def damped_inverse(A, cfg):
    """Σ σ/(σ² + λ²) v uᵀ with λ² = λ_max² (1 − (σ/σ₀)²) below σ₀ (the priority module's rule)."""
    U, sig, Vt = np.linalg.svd(A, full_matrices=False)
    lam2 = np.where(sig < cfg.sigma0, cfg.lambda_max**2 * (1.0 - (sig / cfg.sigma0) ** 2), 0.0)
    gain = np.where(sig > 0, sig / (sig**2 + lam2), 0.0)
    return (Vt.T * gain) @ U.T


def projector_step(N, A, cfg):
    """N_k = N_{k−1} − (J N_{k−1})^† (J N_{k−1}), singular values ≤ rank_eps treated as zero."""
    sig = np.linalg.svd(A, compute_uv=False)
    rcond = cfg.rank_eps / sig.max() if sig.max() > 0 else 1.0
    return N - np.linalg.pinv(A, rcond=rcond) @ A


def stack(task_list, gains, cfg):
    """Levels Δu_k (highest first), their task numbers, N₃ and N₄ (the projectors after tasks 1–3, 1–4)."""
    n = task_list[0][1].shape[1]
    u, N = np.zeros(n), np.eye(n)
    levels, numbers, after = [], [], {}
    for number, ((value, J, drift), k) in enumerate(zip(task_list, gains, strict=True), start=1):
        if np.any(J != 0):
            A = J @ N
            du = damped_inverse(A, cfg) @ (-k * value - drift - J @ u)
            u = u + du
            levels.append(du)
            numbers.append(number)
            N = projector_step(N, A, cfg)
        after[number] = N
    return levels, numbers, after[3], after[4]


def fastest(u):
    return float(np.max(np.hypot(u[0::2], u[1::2])))


def bisect_scale(base, step, cap):
    """Largest α ∈ [0, 1] with fastest(base + α step) ≤ cap (a convex function of α), by bisection."""
    if fastest(base + step) <= cap:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fastest(base + mid * step) <= cap else (lo, mid)
    return lo


def saturate(levels, numbers, cfg):
    """(u_c, task scaled or 0, scale) under ``cfg.saturation``."""
    cap, u = cfg.point_rate_max, np.sum(levels, axis=0)
    if fastest(u) <= cap:
        return u, 0, 1.0
    if cfg.saturation == "uniform":
        return u * (cap / fastest(u)), 1, cap / fastest(u)
    for k in range(len(levels) - 1, -1, -1):
        base = np.sum(levels[:k], axis=0) if k else np.zeros_like(u)
        if fastest(base) <= cap:
            alpha = bisect_scale(base, levels[k], cap)
            return base + alpha * levels[k], numbers[k], alpha
    raise AssertionError("unreachable")


# --- one evaluation and the whole step ---------------------------------------------------------------
def evaluate(geo, X, s, q_hat, q_hat_dot, usr_d, u_h, P_inv, cg_task):
    """The stack, the CG ascent (eq. (11)), the feedback (eq. (5)) and the speed cap at fixed x_c."""
    cfg = geo.cfg
    r_diag = cfg.reading_variances()
    task_list = tasks(geo, X, s, q_hat, q_hat_dot, usr_d, u_h)
    levels, numbers, N3, N4 = stack(task_list, [cfg.k_coherency, cfg.k_regularity, cfg.k_length, cfg.k_user], cfg)
    log_norm, grad = log_norm_and_gradient(geo, X, s, P_inv, r_diag)
    if cg_task:
        du = cfg.k_cg * N4 @ grad
        if np.linalg.norm(du) > cfg.cg_rate_max:
            du = du * (cfg.cg_rate_max / np.linalg.norm(du))
        levels, numbers = [*levels, du], [*numbers, 5]
    J4 = task_list[3][1]
    filtered = (np.eye(grad.size) - N4) @ grad if cfg.feedback_projection == "paper" else (N3 - N4) @ grad
    u, cap_task, cap_scale = saturate(levels, numbers, cfg)
    return {"u": u, "usr": task_list[3][0] + usr_d, "feedback": cfg.beta * J4 @ filtered, "log_norm": log_norm,
            "grad": grad, "values": np.concatenate([t[0] for t in task_list]), "cap_task": cap_task,
            "cap_scale": cap_scale, "levels": levels, "numbers": numbers, "tasks": task_list, "N3": N3, "N4": N4}


def control_step(cfg, X, s, usr_d, q_hat, P_inv, u_h, dt, cg_task, q_hat_dot=None):
    """Controller.step: Euler sub-steps of at most max_point_step per point, then the leash of eq. (10)."""
    geo = Geometry(cfg)
    X, usr_d, u_h = np.array(X, dtype=float), np.array(usr_d, dtype=float), np.asarray(u_h, dtype=float)
    if q_hat_dot is None:
        v, w = flat_inputs(geo, X, s)
        q_hat_dot = np.array([v * np.cos(q_hat[2]), v * np.sin(q_hat[2]), w])
    first, remaining, substeps, worst = None, dt, 0, (0, 1.0)
    while True:
        out = evaluate(geo, X, s, q_hat, q_hat_dot, usr_d, u_h, P_inv, cg_task)
        first = first or out
        if out["cap_task"] and (worst[0] == 0 or out["cap_task"] <= worst[0]):
            same = out["cap_task"] == worst[0]
            worst = (out["cap_task"], min(out["cap_scale"], worst[1]) if same else out["cap_scale"])
        h = min(remaining, cfg.max_point_step / max(fastest(out["u"]), 1e-300))
        X, usr_d, remaining, substeps = X + h * out["u"].reshape(-1, 2), usr_d + h * u_h, remaining - h, substeps + 1
        if remaining <= 1e-12:
            break
        if substeps == cfg.max_substeps:
            X, usr_d = X + remaining * out["u"].reshape(-1, 2), usr_d + remaining * u_h
            break
    gap = usr_d - first["usr"]
    if np.hypot(*gap) > cfg.user_leash:
        usr_d = first["usr"] + gap * (cfg.user_leash / np.hypot(*gap))
    return {**first, "X": X, "usr_d": usr_d, "cap_task": worst[0], "cap_scale": worst[1], "substeps": substeps,
            "inputs": flat_inputs(geo, X, s)}
