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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experiment.control.conditions import Condition
from experiment.control.controller import Controller, ControllerConfig, ControllerState, ControlOutput
from experiment.control.ekf import (
    EKFState,
    EstimateQuality,
    estimate_quality,
    information,
    predict,
    update,
)
from experiment.control.spline import circle_through_pose
from experiment.world.robot import actuation_noise_std, move
from experiment.world.sensor import sense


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
    dt = plant.dt
    u = controller.flat_inputs(state.ctrl)
    noise_std = plant.noise_std()
    state.q_true = move(state.q_true, u, dt, noise_std, rng)
    model_std = noise_std if plant.input_noise_model is None else np.asarray(plant.input_noise_model)
    ekf = predict(state.ekf, u, dt, np.diag(model_std * model_std))
    state.step_index += 1
    if state.step_index % plant.measurement_every == 0:
        r = controller.reading_variance
        z, w = sense(state.q_true[:2], c.sensor.markers, r, c.sensor.d1, c.sensor.d2, rng)
        ekf = update(ekf, z, w, c.sensor.markers, r, c.ekf_update == "second_order")
    state.ekf = ekf
    state.t = state.step_index * dt
    state.ctrl = ControllerState(state.ctrl.control_points, state.t % c.period, state.ctrl.usr_desired)
    state.ctrl, state.last_output = controller.step(state.ctrl, ekf.q, ekf.P, u_h, dt, condition,
                                                    P_inv=information(ekf))
    state.last_inputs = u
    state.quality = estimate_quality(state.q_true, ekf)
    return state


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
