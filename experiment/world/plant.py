"""A closed-loop run of the controller with no task logic around it: the robot, the sensor, the EKF and
the controller, with a given operator command stream. It is the core of every trial and of
``navstudy bench``; the trial loop (:mod:`experiment.trial`) adds scenarios, operators and recording.

Order of one step of length dt (simulated time t → t + dt):
1. the robot is commanded the flat inputs u_γ(x_c, s_t) (Section V); the real robot moves with
   actuation noise (:mod:`experiment.world.robot`), the EKF predicts with the commanded inputs and the
   same noise covariance;
2. the sensor reads at the true pose when a measurement is due (rate f_m), the EKF updates with the same
   per-reading variance the sensor has;
3. s_t advances by dt (ṡ = 1), the controller computes u_c from q̂, P and the operator's u_h, and the
   control points move: x_c ← x_c + u_c dt;
4. the estimate's quality against the truth (:class:`experiment.control.ekf.EstimateQuality`: NEES, the
   true errors, λ_min(P⁻¹) and its position-only counterpart) is kept in the loop state for the log.

The numbers of a step are computed in one compiled call (:func:`_world_step`: the robot, the EKF, the
controller's :func:`~experiment.control.kernel.control_step`, the quality), the same compiled pieces the
Python-level functions (:func:`~experiment.world.robot.move`, :func:`~experiment.control.ekf.predict`,
:func:`~experiment.world.sensor.sense`, :func:`~experiment.control.ekf.update`, :meth:`Controller.step`) call
one by one, with the same random draws in the same order: a step gives the same numbers bit for bit either
way (tested), in a fraction of the time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from experiment.control.conditions import Condition
from experiment.control.controller import Controller, ControllerConfig, ControllerState, ControlOutput
from experiment.control.ekf import (
    EKFState,
    EstimateQuality,
    compiled_inverse,
    first_order_update,
    quality_numbers,
    second_order_update,
)
from experiment.control.kernel import euler_substeps, step_scalars, unpack_params
from experiment.control.spline import circle_through_pose
from experiment.control.unicycle import arc_step, predict_kernel
from experiment.world.robot import actuation_noise_std
from experiment.world.sensor import sense_kernel


@dataclass(frozen=True)
class PlantConfig:
    """The simulated world: rates, noise, initial conditions (protocol values; keys named as the fields).

    The sensor's noise is the controller's sensor model (``ControllerConfig.sensor``, its variance per
    reading at ``measurement_variance_rate``): the filter is told the truth about it.
    """

    dt: float = 0.05  # control period, s
    measurement_every: int = 1  # one sensor reading every this many control steps
    # (m/s, rad/s) per control step on (v, ω) of the real robot: used when no density is given (older logs)
    actuation_noise_std: tuple[float, float] = (0.02, 0.02)
    # (m²/s, rad²/s): variance per second of the actuation noise on (v, ω) (experiment.world.robot); when
    # given, the simulated world does not depend on the control rate and actuation_noise_std is unused
    actuation_noise_density: tuple[float, float] | None = None
    q0_true: tuple[float, float, float] = (1.0, 1.0, 0.0)
    q0_estimate: tuple[float, float, float] = (-0.4, 0.5, -0.3)
    P0_diag: tuple[float, float, float] = (1.0, 1.0, 0.25)
    input_noise_model: tuple[float, float] | None = None  # the EKF's Q_u std per step; None = the true one

    def __post_init__(self) -> None:
        density = self.actuation_noise_density
        if density is not None and not (len(density) == 2 and all(q >= 0 for q in density)):
            raise ValueError(f"actuation_noise_density must be two variances per second ≥ 0, got {density!r}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0 s, got {self.dt}")

    def noise_std(self) -> np.ndarray:
        """σ of the actuation noise on (v, ω) over one control step."""
        return actuation_noise_std(self.actuation_noise_density, self.actuation_noise_std, self.dt)

    @cached_property
    def step_constants(self) -> np.ndarray:
        """(dt, σ_v, σ_ω, Q_u,vv, Q_u,ωω): what :func:`_world_step` reads, computed once per configuration.
        Q_u = diag(σ²) of the filter's model (``input_noise_model``, else the true noise)."""
        noise_std = self.noise_std()
        model_std = noise_std if self.input_noise_model is None else np.asarray(self.input_noise_model)
        cov = model_std * model_std
        return np.array([self.dt, noise_std[0], noise_std[1], cov[0], cov[1]], dtype=np.float64)


@dataclass
class LoopState:
    """Everything that changes during a run (mutable on purpose: it is the loop's working state)."""

    t: float
    q_true: np.ndarray
    ekf: EKFState
    ctrl: ControllerState
    step_index: int = 0
    last_output: ControlOutput | None = None
    last_inputs: np.ndarray = field(default_factory=lambda: np.zeros(2))
    quality: EstimateQuality | None = None  # of the estimate after the last step


def initial_state(controller: Controller, plant: PlantConfig) -> LoopState:
    """The robot at its true start, the estimate at its own, a circular loop of length L_d through the
    estimated pose, and the user's desired value at the current value of the controlled property."""
    q_hat = np.array(plant.q0_estimate, dtype=float)
    X = circle_through_pose(controller.basis, q_hat, controller.config.length_desired)
    ctrl = ControllerState(X, 0.0, np.zeros(2))
    ctrl = ControllerState(X, 0.0, controller.user_value(ctrl))
    ekf = EKFState(q_hat, np.diag(np.array(plant.P0_diag, dtype=float)))
    return LoopState(0.0, np.array(plant.q0_true, dtype=float), ekf, ctrl)


def advance(
    controller: Controller,
    plant: PlantConfig,
    state: LoopState,
    u_h: np.ndarray,
    condition: Condition,
    rng: np.random.Generator,
) -> LoopState:
    """One control step (see the module docstring). Mutates and returns ``state``."""
    c = controller.config
    u = controller.flat_inputs(state.ctrl)
    state.step_index += 1
    measure = state.step_index % plant.measurement_every == 0
    # the draws of robot.move (2) and, when a reading is due, of sensor.sense (one per marker), in that order
    noise = rng.standard_normal(2 + c.sensor.markers.shape[0] if measure else 2)
    state.t = state.step_index * plant.dt
    s = state.t % c.period
    ekf = state.ekf
    vec, mats, X, scalars = _world_step(
        state.q_true, ekf.q, ekf.P, u, noise, measure, c.ekf_update == "second_order", plant.step_constants,
        state.ctrl.control_points, state.ctrl.usr_desired, np.asarray(u_h, dtype=np.float64), s, condition.cg_task,
        controller._basis_pair, controller._sensor, controller._param_array)
    n = vec.size - 19  # 2N: u_c and the gradient
    scalars = scalars.tolist()
    used, nees, position_error, heading_error, lam, lam_xy = scalars[8:]
    state.q_true = vec[0:3]
    state.ekf = EKFState(vec[3:6], mats[0], mats[1] if used else None)
    state.ctrl, state.last_output = controller.outputs(s, X, vec[6:8], vec[19 : 19 + n // 2], vec[8:10], vec[10:12],
                                                       vec[19 + n // 2 :], vec[12:19], scalars)
    state.last_inputs = u
    state.quality = EstimateQuality(nees, position_error, heading_error, lam, lam_xy)
    return state


@njit(cache=True)
def _world_step(q_true, q_hat, P, u, noise, measure, second_order, constants, X, usr_d, u_h, s, cg_task, basis,
                sensor, params):
    """The numbers of :func:`advance` in one compiled call: the real robot moves (eq. (6) with the actuation
    noise), the EKF predicts, senses and updates (eq. (7)), the controller steps with P⁻¹ (eqs. (4), (5),
    (8)–(11)), and the estimate's quality. ``noise``: the move's two standard normals, then the sensor's.

    Returns four arrays (each array handed back to Python costs more than slicing one): ``vec`` = (the true
    pose, q̂, usr_d, and of the first sub-step usr, f_usr, the task values, u_c, ∇ log‖G‖_μ), ``mats`` = (P, P⁻¹),
    the new control points X, and the ``scalars`` of :func:`experiment.control.kernel.control_step` followed by
    (1.0 if the update used a reading, the quality's five numbers)."""
    prm = unpack_params(params)
    dt, noise_std, input_cov = constants[0], constants[1:3], np.zeros((2, 2))
    input_cov[0, 0], input_cov[1, 1] = constants[3], constants[4]
    q_true = arc_step(q_true, u + noise[0:2] * noise_std, dt)  # experiment.world.robot.move
    q_hat, P = predict_kernel(q_hat, P, u, dt, input_cov)
    used = 0
    info = P
    if measure:
        markers, r_diag = np.ascontiguousarray(sensor[:, 0:2]), np.ascontiguousarray(sensor[:, 2])
        z, w = sense_kernel(q_true[0:2].copy(), markers, r_diag, prm.d1, prm.d2, noise[2:])
        if second_order:
            q_new, P_new, info, used = second_order_update(q_hat, P, z, w, markers, r_diag)
        else:
            q_new, P_new, info, used = first_order_update(q_hat, P, z, w, markers, r_diag)
        if used > 0:
            q_hat, P = q_new, P_new
    if used == 0:
        info = compiled_inverse(P)
    signals = np.empty(8)
    signals[0:3] = q_hat
    signals[3:6] = np.nan  # q̂̇ from the path (kernel.Q_DOT_FROM_PATH)
    signals[6:8] = u_h
    X, usr_d, first, cap_task, cap_scale, substeps, finite, inputs = euler_substeps(
        X, usr_d, signals, info, s, dt, cg_task, basis, sensor, prm)
    scalars = step_scalars(first, cap_task, cap_scale, substeps, finite, inputs, prm, 6)
    scalars[8] = 1.0 if used > 0 else 0.0
    scalars[9], scalars[10], scalars[11], scalars[12], scalars[13] = quality_numbers(q_true, q_hat, P)
    n = first.u.size
    vec = np.empty(19 + 2 * n)
    vec[0:3], vec[3:6], vec[6:8], vec[8:10], vec[10:12], vec[12:19] = (q_true, q_hat, usr_d, first.usr,
                                                                       first.feedback, first.values)
    vec[19 : 19 + n] = first.u
    vec[19 + n :] = first.grad
    mats = np.empty((2, 3, 3))
    mats[0], mats[1] = P, info
    return vec, mats, X, scalars


def run_fixed_point(
    config: ControllerConfig, plant: PlantConfig, condition: Condition, duration: float, seed: int
) -> dict[str, np.ndarray]:
    """A run with the user's point held still (u_h = 0): time series of the quantities tests check."""
    controller = Controller(config)
    state = initial_state(controller, plant)
    rng = np.random.default_rng(seed)
    n = int(round(duration / plant.dt))
    keys = ("t", "lambda_min_info", "lambda_min_position_info", "loop_length", "coherency_error", "log_schatten",
            "estimation_error", "nees", "cap_task")
    out = {k: np.empty(n) for k in keys}
    zero = np.zeros(2)
    for k in range(n):
        advance(controller, plant, state, zero, condition, rng)
        o, quality = state.last_output, state.quality
        out["t"][k] = state.t
        out["lambda_min_info"][k] = quality.lambda_min_info
        out["lambda_min_position_info"][k] = quality.lambda_min_position_info
        out["loop_length"][k] = o.loop_length
        out["coherency_error"][k] = float(np.linalg.norm(o.task_values[0]))
        out["log_schatten"][k] = o.log_schatten
        out["estimation_error"][k] = quality.position_error
        out["nees"][k] = quality.nees
        out["cap_task"][k] = o.cap_task
    return out
