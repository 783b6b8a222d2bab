"""A closed-loop run of the controller with no task logic around it: the robot, the sensor, the EKF and
the controller, with a given operator command stream. It is the core of every trial and of
``navstudy bench``; the trial loop (:mod:`experiment.trial`) adds scenarios, operators and recording.

Order of one step of length dt (simulated time t → t + dt):
1. the robot is commanded the flat inputs u_γ(x_c, s_t) (Section V); the real robot moves with
   actuation noise, the EKF predicts with the commanded inputs;
2. the sensor reads at the true pose when a measurement is due (rate f_m), the EKF updates;
3. s_t advances by dt (ṡ = 1), the controller computes u_c from q̂, P and the operator's u_h, and the
   control points move: x_c ← x_c + u_c dt.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experiment.control.conditions import Condition
from experiment.control.controller import Controller, ControllerConfig, ControllerState, ControlOutput
from experiment.control.ekf import EKFState, information, lambda_min_information, predict, update
from experiment.control.spline import circle_through_pose
from experiment.control.unicycle import unicycle_step
from experiment.world.sensor import sense


@dataclass(frozen=True)
class PlantConfig:
    """The simulated world: rates, noise, initial conditions (protocol values)."""

    dt: float = 0.05  # control period, s
    measurement_every: int = 1  # one sensor reading every this many control steps
    actuation_noise_std: tuple[float, float] = (0.02, 0.02)  # (m/s, rad/s) on (v, ω) of the real robot
    q0_true: tuple[float, float, float] = (1.0, 1.0, 0.0)
    q0_estimate: tuple[float, float, float] = (-0.4, 0.5, -0.3)
    P0_diag: tuple[float, float, float] = (1.0, 1.0, 0.25)
    input_noise_model: tuple[float, float] | None = None  # the EKF's Q_u std; None = the true one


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
    noise_std = np.asarray(plant.actuation_noise_std)
    u_real = u + rng.standard_normal(2) * noise_std
    state.q_true = unicycle_step(state.q_true, u_real, dt)
    model_std = noise_std if plant.input_noise_model is None else np.asarray(plant.input_noise_model)
    ekf = predict(state.ekf, u, dt, np.diag(model_std * model_std))
    state.step_index += 1
    if state.step_index % plant.measurement_every == 0:
        z, w = sense(state.q_true[:2], c.sensor.markers, c.sensor.r_diag, c.sensor.d1, c.sensor.d2, rng)
        ekf = update(ekf, z, w, c.sensor.markers, c.sensor.r_diag)
    state.ekf = ekf
    state.t = state.step_index * dt
    state.ctrl = ControllerState(state.ctrl.control_points, state.t % c.period, state.ctrl.usr_desired)
    state.ctrl, state.last_output = controller.step(state.ctrl, ekf.q, ekf.P, u_h, dt, condition,
                                                    P_inv=information(ekf))
    state.last_inputs = u
    return state


def run_fixed_point(
    config: ControllerConfig, plant: PlantConfig, condition: Condition, duration: float, seed: int
) -> dict[str, np.ndarray]:
    """A run with the user's point held still (u_h = 0): time series of the quantities tests check."""
    controller = Controller(config)
    state = initial_state(controller, plant)
    rng = np.random.default_rng(seed)
    n = int(round(duration / plant.dt))
    out = {k: np.empty(n) for k in ("t", "lambda_min_info", "loop_length", "coherency_error", "log_schatten",
                                    "estimation_error")}
    zero = np.zeros(2)
    for k in range(n):
        advance(controller, plant, state, zero, condition, rng)
        o = state.last_output
        out["t"][k] = state.t
        out["lambda_min_info"][k] = lambda_min_information(state.ekf.P)
        out["loop_length"][k] = o.loop_length
        out["coherency_error"][k] = float(np.linalg.norm(o.task_values[0]))
        out["log_schatten"][k] = o.log_schatten
        out["estimation_error"][k] = float(np.linalg.norm(state.q_true[:2] - state.ekf.q[:2]))
    return out
