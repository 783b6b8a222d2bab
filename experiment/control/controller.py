"""The perception-aware shared controller: the prioritized stack (Appendix, eqs. (8)–(11)) and the user
feedback (eq. (5)).

The control points move as ẋ_c = u_c (Section IV). u_c is built task by task, highest first
(:mod:`experiment.control.tasks` gives the tasks, :mod:`experiment.control.priority` the recursion and its
pseudo-inverse rule), asking ᶦȯ = −k_i ᶦo of each; then the CG task acts in the null space of the four
(eq. (11)): ⁵u = ⁴u + k₅ N₄ ∇ log‖G‖_μ. The gradient of log‖G‖_μ (= ∇‖G‖_μ / ‖G‖_μ, the direction of
eq. (11)'s) keeps the step's scale independent of how much information has been gathered so far; its
size is capped at ``cg_rate_max``.

Feedback (eq. (5)): f_usr = β J₄ (I − N₄) ∇ log‖G‖_μ maps the part of the CG gradient the autonomy may
not implement into the user's coordinates. (I − N₄) = (I − N₃) + (N₃ − N₄): the first part is what the
tasks *above* the user's (coherency, regularity, length) lock, which the user cannot change either; J₄
maps it into user space only incidentally and it can point downhill. navstudy's default,
``feedback_projection = "user"``, keeps the second part only, f_usr = β J₄ (N₃ − N₄) ∇: the directions
filtered out *because of the user's task* — exactly the gradient components the user can implement by
moving the controlled point, so a small step along f_usr provably increases ‖G‖_μ (to first order the
gain is β⁻¹ fᵀ (J₄N₃)^{†ᵀ}... = ‖V₄ᵀ∇‖² > 0). ``"paper"`` gives eq. (5) literally.

Note that J₄ N₄ = 0 (N₄ removes the row space of J₄ N₃), so the literal eq. (5) is β J₄ ∇: what it shows
the user does not depend on the projector at all (tested to 1e-9).

The user's desired value integrates the operator's rate command, usr_d ← usr_d + u_h dt (eq. (10)), and is
then kept within ``user_leash`` of the controlled point (anti-windup; :meth:`Controller.step`).

A control point never moves faster than ``point_rate_max``: with ``saturation = "stack"`` the speed is
taken from the lowest priority first (the CG ascent, then the user's task, …) so every task above the
one scaled keeps its rate exactly; ``"uniform"`` (the first rule, kept for older logs) slows all of u_c.
Each step reports which task the cap scaled (:mod:`experiment.control.saturation`). The whole step runs
in one compiled call (:mod:`experiment.control.kernel`); the methods below expose its pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from experiment.control import kernel
from experiment.control.conditions import Condition
from experiment.control.ekf import EKF_UPDATES
from experiment.control.gramian import log_schatten_gramian_and_gradient
from experiment.control.priority import prioritized_solution
from experiment.control.saturation import SATURATION_RULES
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


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the shared controller: every number the control step uses, with its default.

    The protocol file sets them (keys named as the fields). A field added after logs were made has the
    default that reproduces those logs (``user_leash``, ``saturation``, ``v_guard``,
    ``measurement_variance_rate``, ``ekf_update``); the shipped protocols set the corrected values.
    """

    sensor: SensorModel = field(default_factory=SensorModel.paper)  # markers, R per reading, D1, D2 (eq. (7))
    n_control: int = 12  # N, control points of the closed spline (eq. (3))
    period: float = 20.0  # T, s per loop
    n_samples: int = 64  # M, quadrature samples per loop
    length_desired: float = 10.0  # L_d, m
    user_task: str = "point"  # "point" (scenario #1) or "centroid" (scenario #2)
    point_ahead: float = 2.0  # s̃, loop-parameter offset of the controlled point, s
    mu: float = -10.0  # Schatten exponent μ ≪ −1 (Problem 1)
    k_coherency: float = 5.0  # k₁, 1/s (eq. (8))
    k_regularity: float = 1.0  # k₂, 1/s (eq. (9))
    k_length: float = 2.0  # k₃, 1/s
    k_user: float = 2.0  # k₄, 1/s (eq. (10))
    k_cg: float = 2.0  # k₅, gain of the CG ascent (eq. (11))
    cg_rate_max: float = 1.0  # m/s, cap on ‖⁵u − ⁴u‖
    point_rate_max: float = 2.0  # m/s, cap on the speed of any control point (see saturation)
    # "uniform": the whole u_c is slowed (every task gives way; older logs); "stack": lowest priority first
    saturation: str = "uniform"
    user_leash: float = math.inf  # m, largest ‖usr_d − usr‖ (anti-windup of eq. (10); inf: eq. (10) as written)
    max_point_step: float = 0.08  # m, largest control-point move of one Euler sub-step
    max_substeps: int = 8  # Euler sub-steps per control step at most (the last one finishes the step)
    v_min: float = 0.15  # m/s, flatness-regularity threshold (eq. (9))
    # m/s, divisions by v use max(v, v_guard) near the flatness singularity v = 0 (0: none, as older logs)
    v_guard: float = 0.0
    beta: float = 1.0  # feedback gain of eq. (5)
    feedback_projection: str = "user"  # "user": β J₄ (N₃ − N₄) ∇; "paper": β J₄ (I − N₄) ∇ (see module doc)
    measurement_rate: float = 20.0  # f_m, Hz: sensor readings per second
    # Hz: sensor.r_diag is the variance of one reading at this rate; at f_m a reading has r_diag · f_m / it,
    # so the information per second does not depend on f_m. None: r_diag per reading at any rate (older logs)
    measurement_variance_rate: float | None = None
    # the EKF's measurement update: "first_order" (older logs) or "second_order" (exact moments of the
    # squared distances, consistent while converging from a large start error; experiment.control.ekf)
    ekf_update: str = "first_order"
    rank_eps: float = 1e-9  # singular values above it are removed by the projectors (priority)
    sigma0: float = 1e-3  # damping starts below this singular value (priority)
    lambda_max: float = 1e-2  # largest damping λ of the pseudo-inverse (priority)

    def __post_init__(self) -> None:
        _check_config(self)

    def reading_variances(self) -> np.ndarray:
        """R_ii of one reading at the measurement rate f_m (see ``measurement_variance_rate``)."""
        if self.measurement_variance_rate is None:
            return self.sensor.r_diag
        return self.sensor.r_diag * (self.measurement_rate / self.measurement_variance_rate)


def _check_config(c: ControllerConfig) -> None:
    """ValueError naming the field, the value and what was expected."""
    choices = {"user_task": ("point", "centroid"), "feedback_projection": ("user", "paper"),
               "saturation": SATURATION_RULES, "ekf_update": EKF_UPDATES}
    for name, options in choices.items():
        if getattr(c, name) not in options:
            expected = " or ".join(repr(o) for o in options)
            raise ValueError(f"{name} must be {expected}, got {getattr(c, name)!r}")
    if c.mu >= -1:
        raise ValueError(f"mu must be ≪ −1 (e.g. −10), got {c.mu}")
    if not c.user_leash > 0:
        raise ValueError(f"user_leash must be > 0 m (a large value gives eq. (10) literally), got {c.user_leash}")
    if c.n_control < 6:
        raise ValueError(f"n_control must be at least 6 for the four tasks to leave room, got {c.n_control}")
    if not (isinstance(c.max_substeps, int) and c.max_substeps >= 1):
        raise ValueError(f"max_substeps must be an integer ≥ 1, got {c.max_substeps!r}")
    positive = ("max_point_step", "point_rate_max", "cg_rate_max", "sigma0", "measurement_rate")
    non_negative = ("v_guard", "rank_eps", "lambda_max")
    for name in positive:
        if not getattr(c, name) > 0:
            raise ValueError(f"{name} must be > 0, got {getattr(c, name)}")
    for name in non_negative:
        if not getattr(c, name) >= 0:
            raise ValueError(f"{name} must be ≥ 0, got {getattr(c, name)}")
    rate = c.measurement_variance_rate
    if rate is not None and not rate > 0:
        raise ValueError(f"measurement_variance_rate must be > 0 Hz (or left out), got {rate}")


@dataclass(frozen=True)
class ControllerState:
    """Control points (N, 2), loop parameter s_t, the user's desired value usr_d (2,)."""

    control_points: np.ndarray
    s: float
    usr_desired: np.ndarray


class ControlOutput(NamedTuple):
    """What one control step computed (for the robot, the operator's display and the log). A NamedTuple (not
    a dataclass): one is made every control step, and a NamedTuple costs a tenth of a frozen dataclass."""

    u_c: np.ndarray  # (2N,) the first sub-step's rate, after the speed cap
    usr: np.ndarray  # current value of the user-controlled property (2,)
    feedback: np.ndarray  # f_usr of eq. (5) (2,)
    log_schatten: float  # log ‖G‖_μ
    gradient: np.ndarray  # ∇_{x_c} log ‖G‖_μ (2N,)
    values: np.ndarray  # the task values (7,): coherency (3), regularity, length, user (2); see task_values
    loop_length: float
    cap_task: int = 0  # the most important task the speed cap scaled in the step (0: none; 1–4: a task
    #                    of Problem 1 gave way; 5: only the CG ascent)
    cap_scale: float = 1.0  # the factor that task's rate was scaled by (smallest over the sub-steps)
    substeps: int = 1  # Euler sub-steps taken

    @property
    def task_values(self) -> tuple[np.ndarray, ...]:
        """The values of tasks 1–4 (eqs. (8)–(10)): coherency (3,), regularity (1,), length (1,), user (2,)."""
        v = self.values
        return v[0:3], v[3:4], v[4:5], v[5:7]


def _step_params(c: ControllerConfig, basis: SampledBasis) -> kernel.StepParams:
    return kernel.StepParams(
        n_control=int(c.n_control), period=float(c.period), point_ahead=float(c.point_ahead), ds=float(basis.ds),
        sample_weight=float(basis.ds * c.measurement_rate), d1=float(c.sensor.d1), d2=float(c.sensor.d2),
        mu=float(c.mu), k_coherency=float(c.k_coherency), k_regularity=float(c.k_regularity),
        k_length=float(c.k_length), k_user=float(c.k_user), k_cg=float(c.k_cg), v_min=float(c.v_min),
        v_guard=float(c.v_guard), length_desired=float(c.length_desired), beta=float(c.beta),
        cg_rate_max=float(c.cg_rate_max), point_rate_max=float(c.point_rate_max), rank_eps=float(c.rank_eps),
        sigma0=float(c.sigma0), lambda_max=float(c.lambda_max), max_point_step=float(c.max_point_step),
        max_substeps=int(c.max_substeps), user_leash=float(c.user_leash), centroid_task=c.user_task == "centroid",
        paper_feedback=c.feedback_projection == "paper", stack_saturation=c.saturation == "stack",
    )


class Controller:
    """The controller with its constant basis matrices precomputed; :meth:`step` is a pure function."""

    def __init__(self, config: ControllerConfig):
        self.config = config
        self.basis = SampledBasis.build(config.n_control, config.period, config.n_samples)
        self._sample_weight = self.basis.ds * config.measurement_rate
        self._r_diag = np.ascontiguousarray(config.reading_variances(), dtype=np.float64)
        self._r_diag.setflags(write=False)
        self._params = _step_params(config, self.basis)
        self._param_array = kernel.param_array(self._params)
        self._basis_pair = np.ascontiguousarray(np.stack([self.basis.b0, self.basis.b1]))
        markers = np.asarray(config.sensor.markers, dtype=np.float64)
        self._sensor = np.ascontiguousarray(np.column_stack([markers, self._r_diag]))
        self._inputs_memo: tuple[np.ndarray, float, np.ndarray] | None = None  # (X, s, (v, ω)): see flat_inputs

    @property
    def reading_variance(self) -> np.ndarray:
        """R_ii of one reading at the measurement rate (what the sensor has and the filter assumes)."""
        return self._r_diag

    # --- geometry -------------------------------------------------------------------------------
    def rows(self, s: float) -> np.ndarray:
        """Basis rows (3, N) of γ, γ', γ'' at loop parameter s."""
        return basis_rows(self.config.n_control, self.config.period, s)

    def flat_inputs(self, state: ControllerState, rows: np.ndarray | None = None) -> np.ndarray:
        """u_γ = (v, ω) at s_t: what the robot is commanded (flatness, Section V); ``rows`` = rows(s_t)."""
        memo = self._inputs_memo  # the step computed them for the path it returned, at that s
        if rows is None and memo is not None and memo[0] is state.control_points and memo[1] == state.s:
            return memo[2]
        rows = self.rows(state.s) if rows is None else rows
        v, w = kernel.flat_inputs(np.ascontiguousarray(state.control_points, dtype=np.float64), rows,
                                  self.config.v_guard)
        return np.array([v, w])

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
        """log ‖G‖_μ over the next full loop from s_t (eq. (4)) and its analytic gradient w.r.t. x_c (2N,).

        b_now is the basis row at s_t; the horizon starts and ends at γ(s_t) (one full loop), with the
        prior P(t)⁻¹ held there. The position gradient maps to x_c through the constant B0 (eq. (3)).
        """
        c, B = self.config, self.basis
        if p_samples is None:
            p_samples = B.b0 @ X
        p_now = b_now @ X
        log_norm, _, g_pos, g_start, g_end = log_schatten_gramian_and_gradient(
            p_samples, p_now, p_now, P_inv, c.sensor.markers, self._r_diag, c.sensor.d1, c.sensor.d2,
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
        q_hat, q_hat_dot, u_h = (np.asarray(a, dtype=float) for a in (q_hat, q_hat_dot, u_h))
        tasks = [
            state_coherency(X, r0, r1, r2, q_hat, q_hat_dot, c.v_guard),
            flatness_regularity(B.b1, d1, v, B.ds, c.v_min, c.v_guard),
            loop_length(B.b1, d1, v, B.ds, c.length_desired, c.v_guard),
        ]
        usr_d = np.asarray(state.usr_desired, dtype=float)
        if c.user_task == "point":
            a0, a1, _ = self.rows(state.s + c.point_ahead)
            tasks.append(point_on_path(X, a0, a1, usr_d, u_h))
        else:
            tasks.append(centroid(B.b0, B.b1, p, d1, v, B.ds, usr_d, u_h, c.v_guard))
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

    # --- the step -------------------------------------------------------------------------------
    def _signals(self, q_hat, u_h, q_hat_dot) -> np.ndarray:
        out = np.empty(8)
        out[0:3] = q_hat
        out[3:6] = kernel.Q_DOT_FROM_PATH if q_hat_dot is None else q_hat_dot
        out[6:8] = u_h
        return out

    def rates(
        self, state: ControllerState, q_hat: np.ndarray, P_inv: np.ndarray, u_h: np.ndarray, condition: Condition,
        q_hat_dot: np.ndarray | None = None,
    ) -> kernel.Rates:
        """One evaluation of the stack at the current x_c (no Euler step): u_c after the speed cap, the
        levels before it (Δu per task, highest first), the task the cap scaled; see :class:`kernel.Rates`."""
        return kernel.evaluate_at(
            np.ascontiguousarray(state.control_points, dtype=np.float64),
            np.asarray(state.usr_desired, dtype=np.float64), self._signals(q_hat, u_h, q_hat_dot),
            np.ascontiguousarray(P_inv, dtype=np.float64), float(state.s), condition.cg_task,
            self._basis_pair, self._sensor, self._params,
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
        """One control step: u_c from the stack, x_c ← x_c + u_c dt, usr_d ← usr_d + u_h dt (eq. (10)),
        usr_d kept within ``user_leash`` of the point (:func:`experiment.control.kernel.control_step`).

        ``state.s`` must already be the current parameter s_t; the caller advances it with time.
        q_hat_dot defaults to the unicycle's q̇ at q̂ under the current flat inputs (the EKF's prediction);
        P_inv (the information matrix P⁻¹, which the information-form EKF has at hand) to inv(P).
        """
        if P_inv is None:
            P_inv = np.linalg.inv(P)
        X, usr_d, u_c, usr, feedback, grad, values, scalars = kernel.control_step(
            np.ascontiguousarray(state.control_points, dtype=np.float64),
            np.asarray(state.usr_desired, dtype=np.float64), self._signals(q_hat, u_h, q_hat_dot),
            np.ascontiguousarray(P_inv, dtype=np.float64), float(state.s), float(dt), condition.cg_task,
            self._basis_pair, self._sensor, self._param_array,
        )
        return self.outputs(float(state.s), X, usr_d, u_c, usr, feedback, grad, values, scalars.tolist())

    def outputs(self, s: float, X: np.ndarray, usr_d: np.ndarray, u_c: np.ndarray, usr: np.ndarray,
                feedback: np.ndarray, grad: np.ndarray, values: np.ndarray, scalars: list[float],
                ) -> tuple[ControllerState, ControlOutput]:
        """The new state (at the parameter s it was stepped at) and the :class:`ControlOutput` from what
        :func:`kernel.control_step` returned (``scalars`` as a list: the first eight of its ``scalars``)."""
        log_norm, cap_task, cap_scale, substeps, finite, v, w, loop_length = scalars[:8]
        if not finite:
            raise ValueError("the Constructibility Gramian is not positive definite (is P positive definite?)")
        new_state = ControllerState(X, s, usr_d)
        self._inputs_memo = (X, s, np.array([v, w]))
        out = ControlOutput(u_c, usr, feedback, log_norm, grad, values, loop_length, int(cap_task), cap_scale,
                            int(substeps))
        return new_state, out
