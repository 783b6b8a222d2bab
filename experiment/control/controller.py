"""The perception-aware shared controller: the prioritized stack (Appendix, eqs. 8–11) and the user
feedback (eq. 5).

The control points move as ẋ_c = u_c (Section IV). u_c is built task by task, highest first
(:mod:`experiment.control.tasks` gives the tasks, :mod:`experiment.control.priority` the recursion and its
pseudo-inverse rule), asking ᶦȯ = −k_i ᶦo of each; then the CG task acts in the null space of the four
(eq. 11): ⁵u = ⁴u + k₅ N₄ ∇ log‖G‖_μ. The gradient of log‖G‖_μ (= ∇‖G‖_μ / ‖G‖_μ, the direction of
eq. 11's) keeps the step's scale independent of how much information has been gathered so far; its
size is capped at ``cg_rate_max``.

Feedback (eq. 5): f_usr = β J₄ (I − N₄) ∇ log‖G‖_μ maps the part of the CG gradient the autonomy may
not implement into the user's coordinates. (I − N₄) = (I − N₃) + (N₃ − N₄): the first part is what the
tasks *above* the user's (coherency, regularity, length) lock, which the user cannot change either; J₄
maps it into user space only incidentally and it can point downhill. navstudy's default,
``feedback_projection = "user"``, keeps the second part only, f_usr = β J₄ (N₃ − N₄) ∇: the directions
filtered out *because of the user's task* — exactly the gradient components the user can implement by
moving the controlled point, so a small step along f_usr provably increases ‖G‖_μ (to first order the
gain is β⁻¹ fᵀ (J₄N₃)^{†ᵀ}... = ‖V₄ᵀ∇‖² > 0). ``"paper"`` gives eq. (5) literally.

The user's desired value integrates the operator's rate command, usr_d ← usr_d + u_h dt (eq. 10), and is
then kept within ``user_leash`` of the controlled point (anti-windup; :meth:`Controller.step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from experiment.control.conditions import Condition
from experiment.control.gramian import (
    _gramian,
    _gramian_vjp,
    _log_norm_and_gbar,
    log_schatten_gramian_and_gradient,
)
from experiment.control.priority import _prioritized, prioritized_solution
from experiment.control.sensor_model import SensorModel
from experiment.control.spline import SampledBasis, basis_rows
from experiment.control.tasks import (
    TaskTerms,
    centroid,
    flatness_regularity,
    loop_length,
    point_on_path,
    state_coherency,
)


@njit(cache=True)
def _control_kernel(
    X, r_now, r_ahead, B0, B1, ds, q_hat, q_hat_dot, usr_d, u_h, P_inv, markers, r_diag, d1, d2, sample_weight,
    mu, gains, v_min, length_desired, centroid_task, cg_task, paper_feedback, beta, cg_rate_max, point_rate_max,
    rank_eps, sigma0, lambda_max,
):
    """One step of :meth:`Controller.step`, compiled: the same task functions, stack and Gramian kernels
    the methods use, called without leaving numba (the Python-level calls cost more than the maths)."""
    p = B0 @ X
    dpath = B1 @ X
    v = np.sqrt(dpath[:, 0] ** 2 + dpath[:, 1] ** 2)
    t1 = state_coherency(X, r_now[0], r_now[1], r_now[2], q_hat, q_hat_dot)
    t2 = flatness_regularity(B1, dpath, v, ds, v_min)
    t3 = loop_length(B1, dpath, v, ds, length_desired)
    if centroid_task:
        t4 = centroid(B0, B1, p, dpath, v, ds, usr_d, u_h)
    else:
        t4 = point_on_path(X, r_ahead[0], r_ahead[1], usr_d, u_h)
    reg_active = np.any(t2.jacobian != 0.0)
    n = X.size
    rows = 6 + (1 if reg_active else 0)
    J_all = np.empty((rows, n))
    targets = np.empty(rows)
    sizes = np.empty(4 if reg_active else 3, dtype=np.int64)
    r = 0
    k = 0
    for task, gain, active in ((t1, gains[0], True), (t2, gains[1], reg_active), (t3, gains[2], True),
                               (t4, gains[3], True)):
        if not active:
            continue
        m = task.value.shape[0]
        J_all[r : r + m] = task.jacobian
        targets[r : r + m] = -gain * task.value - task.drift
        sizes[k] = m
        r += m
        k += 1
    u, N4, N3 = _prioritized(J_all, targets, sizes, rank_eps, sigma0, lambda_max)
    p_now = r_now[0] @ X
    G = _gramian(p, p_now, p_now, P_inv, markers, r_diag, d1, d2, sample_weight)
    log_norm, G_bar = _log_norm_and_gbar(G, mu)
    g_pos, g_start, g_end = _gramian_vjp(p, p_now, p_now, P_inv, markers, r_diag, d1, d2, sample_weight, G_bar)
    grad = (B0.T @ g_pos + np.outer(r_now[0], g_start + g_end)).reshape(-1)
    projected = N4 @ grad
    if cg_task:
        du = gains[4] * projected  # eq. (11)
        size = np.sqrt(du @ du)
        if size > cg_rate_max:
            du = du * (cg_rate_max / size)
        u = u + du
    filtered = (grad if paper_feedback else N3 @ grad) - projected
    feedback = beta * (t4.jacobian @ filtered)  # eq. (5)
    # Explicit Euler on ẋ_c = u_c is only accurate while a step moves the path little: a burst (an EKF
    # jump, a flatness potential switching on) is slowed down uniformly, which keeps the direction of u_c,
    # hence the order of priorities, and spreads the correction over a few steps.
    speeds = np.sqrt(u[0::2] ** 2 + u[1::2] ** 2)
    fastest = speeds.max()
    if fastest > point_rate_max:
        u = u * (point_rate_max / fastest)
    values = np.empty(7)
    values[0:3] = t1.value
    values[3] = t2.value[0]
    values[4] = t3.value[0]
    values[5:7] = t4.value
    return u, t4.value + usr_d, feedback, log_norm, grad, values


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the shared controller (protocol values; defaults documented in protocols/)."""

    sensor: SensorModel = field(default_factory=SensorModel.paper)
    n_control: int = 12
    period: float = 20.0  # T, s per loop
    n_samples: int = 64  # M, quadrature samples per loop
    length_desired: float = 10.0  # L_d, m
    user_task: str = "point"  # "point" (scenario #1) or "centroid" (scenario #2)
    point_ahead: float = 2.0  # s̃, loop-parameter offset of the controlled point, s
    mu: float = -10.0
    k_coherency: float = 5.0
    k_regularity: float = 1.0
    k_length: float = 2.0
    k_user: float = 2.0
    k_cg: float = 2.0
    cg_rate_max: float = 1.0  # m/s, cap on ‖⁵u − ⁴u‖
    point_rate_max: float = 2.0  # m/s, cap on the speed of any control point (see Controller.step)
    user_leash: float = math.inf  # m, largest ‖usr_d − usr‖ (anti-windup of eq. 10; inf: eq. 10 as written)
    max_point_step: float = 0.08  # m, largest control-point move of one Euler sub-step
    max_substeps: int = 8
    v_min: float = 0.15  # m/s, flatness-regularity threshold
    beta: float = 1.0  # feedback gain of eq. (5)
    feedback_projection: str = "user"  # "user": β J₄ (N₃ − N₄) ∇; "paper": β J₄ (I − N₄) ∇ (see module doc)
    measurement_rate: float = 20.0  # f_m, Hz
    rank_eps: float = 1e-9
    sigma0: float = 1e-3
    lambda_max: float = 1e-2

    def __post_init__(self) -> None:
        if self.user_task not in ("point", "centroid"):
            raise ValueError(f"user_task must be 'point' or 'centroid', got {self.user_task!r}")
        if self.mu >= -1:
            raise ValueError(f"mu must be ≪ −1 (e.g. −10), got {self.mu}")
        if self.feedback_projection not in ("user", "paper"):
            raise ValueError(f"feedback_projection must be 'user' or 'paper', got {self.feedback_projection!r}")
        if not self.user_leash > 0:
            raise ValueError(f"user_leash must be > 0 m (a large value gives eq. 10 literally), got {self.user_leash}")
        if self.n_control < 6:
            raise ValueError(f"n_control must be at least 6 for the four tasks to leave room, got {self.n_control}")


@dataclass(frozen=True)
class ControllerState:
    """Control points (N, 2), loop parameter s_t, the user's desired value usr_d (2,)."""

    control_points: np.ndarray
    s: float
    usr_desired: np.ndarray


@dataclass(frozen=True)
class ControlOutput:
    """What one control step computed (for the robot, the operator's display and the log)."""

    u_c: np.ndarray  # (2N,)
    usr: np.ndarray  # current value of the user-controlled property (2,)
    feedback: np.ndarray  # f_usr of eq. (5) (2,)
    log_schatten: float  # log ‖G‖_μ
    gradient: np.ndarray  # ∇_{x_c} log ‖G‖_μ (2N,)
    task_values: tuple[np.ndarray, ...]
    loop_length: float


class Controller:
    """The controller with its constant basis matrices precomputed; :meth:`step` is a pure function."""

    def __init__(self, config: ControllerConfig):
        self.config = config
        self.basis = SampledBasis.build(config.n_control, config.period, config.n_samples)
        self._sample_weight = self.basis.ds * config.measurement_rate
        self._gains = np.array([config.k_coherency, config.k_regularity, config.k_length, config.k_user, config.k_cg])

    # --- geometry -------------------------------------------------------------------------------
    def rows(self, s: float) -> np.ndarray:
        """Basis rows (3, N) of γ, γ', γ'' at loop parameter s."""
        return basis_rows(self.config.n_control, self.config.period, s)

    def flat_inputs(self, state: ControllerState, rows: np.ndarray | None = None) -> np.ndarray:
        """u_γ = (v, ω) at s_t: what the robot is commanded (flatness, Section V); ``rows`` = rows(s_t)."""
        _, d1, d2 = (self.rows(state.s) if rows is None else rows) @ state.control_points
        v2 = d1 @ d1
        return np.array([np.sqrt(v2), (d2[1] * d1[0] - d1[1] * d2[0]) / v2])

    def user_value(self, state: ControllerState) -> np.ndarray:
        """The current value of the user-controlled property (point s̃ ahead, or centroid)."""
        c, X = self.config, state.control_points
        if c.user_task == "point":
            return self.rows(state.s + c.point_ahead)[0] @ X
        B = self.basis
        p, v = B.b0 @ X, np.linalg.norm(B.b1 @ X, axis=1)
        return (v @ p) / v.sum()

    def path_samples(self, state: ControllerState) -> np.ndarray:
        """γ at the M fixed samples of the loop (M, 2)."""
        return self.basis.b0 @ state.control_points

    # --- the Gramian ----------------------------------------------------------------------------
    def log_schatten_and_gradient(
        self, X: np.ndarray, b_now: np.ndarray, P_inv: np.ndarray, p_samples: np.ndarray | None = None
    ) -> tuple[float, np.ndarray]:
        """log ‖G‖_μ over the next full loop from s_t (eq. 4) and its analytic gradient w.r.t. x_c (2N,).

        b_now is the basis row at s_t; the horizon starts and ends at γ(s_t) (one full loop), with the
        prior P(t)⁻¹ held there. The position gradient maps to x_c through the constant B0 (eq. 3).
        """
        c, B = self.config, self.basis
        if p_samples is None:
            p_samples = B.b0 @ X
        p_now = b_now @ X
        log_norm, _, g_pos, g_start, g_end = log_schatten_gramian_and_gradient(
            p_samples, p_now, p_now, P_inv, c.sensor.markers, c.sensor.r_diag, c.sensor.d1, c.sensor.d2,
            self._sample_weight, c.mu,
        )
        grad = B.b0.T @ g_pos + np.outer(b_now, g_start + g_end)
        return log_norm, grad.reshape(-1)

    # --- the stack ------------------------------------------------------------------------------
    def task_terms(
        self, state: ControllerState, q_hat: np.ndarray, q_hat_dot: np.ndarray, u_h: np.ndarray
    ) -> tuple[list[TaskTerms], dict]:
        """Tasks 1–4 at the current state; also returns the sampled geometry for reuse."""
        c, B = self.config, self.basis
        X = state.control_points
        p = B.b0 @ X
        d1 = B.b1 @ X
        v = np.sqrt(d1[:, 0] * d1[:, 0] + d1[:, 1] * d1[:, 1])
        r0, r1, r2 = self.rows(state.s)
        tasks = [
            state_coherency(X, r0, r1, r2, q_hat, q_hat_dot),
            flatness_regularity(B.b1, d1, v, B.ds, c.v_min),
            loop_length(B.b1, d1, v, B.ds, c.length_desired),
        ]
        if c.user_task == "point":
            a0, a1, _ = self.rows(state.s + c.point_ahead)
            tasks.append(point_on_path(X, a0, a1, state.usr_desired, u_h))
        else:
            tasks.append(centroid(B.b0, B.b1, p, d1, v, B.ds, state.usr_desired, u_h))
        return tasks, {"p": p, "d1": d1, "v": v, "b_now": r0}

    def stack(self, tasks: list[TaskTerms], gains: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u (2N,) of the given tasks (ᶦȯ = −k_i ᶦo), the projector after the last task and the one before
        it; an all-zero (inactive) task, such as a flatness potential that is zero everywhere, is skipped."""
        c = self.config
        active = [(t, k) for t, k in zip(tasks, gains, strict=True) if t.jacobian.any()]
        return prioritized_solution(
            [t.jacobian for t, _ in active],
            [-k * t.value - t.drift for t, k in active],
            rank_eps=c.rank_eps, sigma0=c.sigma0, lambda_max=c.lambda_max,
        )

    def step(
        self,
        state: ControllerState,
        q_hat: np.ndarray,
        P: np.ndarray,
        u_h: np.ndarray,
        dt: float,
        condition: Condition,
        q_hat_dot: np.ndarray | None = None,
        P_inv: np.ndarray | None = None,
    ) -> tuple[ControllerState, ControlOutput]:
        """One control step: u_c from the stack, x_c ← x_c + u_c dt, usr_d ← usr_d + u_h dt (eq. 10),
        usr_d kept within ``user_leash`` of the point.

        ``state.s`` must already be the current parameter s_t; the caller advances it with time.
        q_hat_dot defaults to the unicycle's q̇ at q̂ under the current flat inputs (the EKF's prediction);
        P_inv (the information matrix P⁻¹, which the information-form EKF has at hand) to inv(P).
        """
        c = self.config
        rows_now, rows_ahead = self.rows(state.s), self.rows(state.s + c.point_ahead)
        if q_hat_dot is None:
            v, w = self.flat_inputs(state, rows_now)
            q_hat_dot = np.array([v * np.cos(q_hat[2]), v * np.sin(q_hat[2]), w])
        if P_inv is None:
            P_inv = np.linalg.inv(P)
        B = self.basis
        sensor = c.sensor
        q_hat = np.asarray(q_hat, dtype=float)
        q_hat_dot = np.asarray(q_hat_dot, dtype=float)
        u_h = np.asarray(u_h, dtype=float)
        X = state.control_points
        usr_d = np.asarray(state.usr_desired, dtype=float)
        remaining = dt
        first = None
        for _ in range(c.max_substeps):
            u, usr, feedback, log_norm, grad, values = _control_kernel(
                X, rows_now, rows_ahead, B.b0, B.b1, B.ds, q_hat, q_hat_dot, usr_d, u_h, P_inv, sensor.markers,
                sensor.r_diag, sensor.d1, sensor.d2, self._sample_weight, c.mu, self._gains, c.v_min,
                c.length_desired, c.user_task == "centroid", condition.cg_task, c.feedback_projection == "paper",
                c.beta, c.cg_rate_max, c.point_rate_max, c.rank_eps, c.sigma0, c.lambda_max,
            )
            if not np.isfinite(log_norm):
                raise ValueError("the Constructibility Gramian is not positive definite (is P positive definite?)")
            if first is None:
                first = (u, usr, feedback, log_norm, grad, values)
            # Explicit Euler on ẋ_c = u_c, in sub-steps that move no control point by more than
            # max_point_step (a burst — an EKF jump — would otherwise leave a second-order error in the
            # length and the other tasks); almost every step is a single Euler step.
            fastest = float(np.sqrt((u[0::2] ** 2 + u[1::2] ** 2).max()))
            h = remaining
            if fastest * remaining > c.max_point_step:
                h = c.max_point_step / fastest
            X = X + h * u.reshape(-1, 2)
            usr_d = usr_d + h * u_h
            remaining -= h
            if remaining <= 1e-12:
                break
        else:  # out of sub-steps: finish the step with the last rate
            X = X + remaining * u.reshape(-1, 2)
            usr_d = usr_d + remaining * u_h
        u, usr, feedback, log_norm, grad, values = first
        # Anti-windup of eq. (10): where the path cannot follow (the length task, an arena edge), usr_d
        # would run on under a held command, metres ahead of the point, and a reversal would take seconds
        # to unwind. Kept within user_leash of the point; at k_user·leash ≥ point_rate_max the pull is
        # already at its cap there, so the leash costs no speed, only the wind-up.
        gap = usr_d - usr
        dist = float(np.hypot(gap[0], gap[1]))
        if dist > c.user_leash:
            usr_d = usr + gap * (c.user_leash / dist)
        new_state = replace(state, control_points=X, usr_desired=usr_d)
        out = ControlOutput(
            u_c=u,
            usr=usr,
            feedback=feedback,
            log_schatten=float(log_norm),
            gradient=grad,
            task_values=(values[0:3], values[3:4], values[4:5], values[5:7]),
            loop_length=float(values[4] + c.length_desired),
        )
        return new_state, out
