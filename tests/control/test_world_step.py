"""The fused world step (:func:`experiment.world.plant.advance`, one compiled call) gives the same numbers bit
for bit as the step written out with the Python-level pieces (move, predict, sense, update, Controller.step,
estimate_quality) and the same random draws — the logs made before the fusion re-simulate exactly."""

from dataclasses import replace

import numpy as np
import pytest

from experiment.control.conditions import CONDITIONS
from experiment.control.controller import Controller, ControllerConfig, ControllerState
from experiment.control.ekf import compiled_inverse, estimate_quality, information, predict, update
from experiment.protocol import load_protocol
from experiment.world.configure import controller_config, plant_config
from experiment.world.plant import PlantConfig, advance, initial_state
from experiment.world.robot import move
from experiment.world.sensor import sense


def _advance_piece_by_piece(controller, plant, state, u_h, condition, rng):
    """advance() as the pieces compose it (the code before the fusion)."""
    c, dt = controller.config, plant.dt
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


def _numbers(state) -> list[np.ndarray]:
    o = state.last_output
    info = np.full((3, 3), np.nan) if state.ekf.info is None else state.ekf.info
    return [state.q_true, state.ekf.q, state.ekf.P, info, state.ctrl.control_points, state.ctrl.usr_desired,
            np.array([state.t, state.ctrl.s, o.log_schatten, o.loop_length, o.cap_scale, o.cap_task, o.substeps]),
            o.u_c, o.usr, o.feedback, o.gradient, *o.task_values, np.array(state.quality), state.last_inputs]


def _configs():
    grid, monitoring = load_protocol("power_grid"), load_protocol("infrastructure_monitoring")
    legacy = ControllerConfig(), PlantConfig(measurement_every=2, input_noise_model=(0.03, 0.01))
    first_order = (replace(controller_config(grid), ekf_update="first_order", saturation="uniform"),
                   replace(plant_config(grid), measurement_every=3))
    return {"power_grid": (controller_config(grid), plant_config(grid)),
            "monitoring": (controller_config(monitoring), plant_config(monitoring)),
            "legacy": legacy, "first_order": first_order}


@pytest.mark.parametrize(("name", "condition"), [("power_grid", "CG-H"), ("power_grid", "N"), ("monitoring", "CG-V"),
                                                 ("legacy", "CG-N"), ("first_order", "CG-H")])
def test_the_fused_step_gives_the_numbers_of_the_pieces_bit_for_bit(name, condition):
    config, plant = _configs()[name]
    runs = []
    for step in (advance, _advance_piece_by_piece):
        controller = Controller(config)
        state, rng, out = initial_state(controller, plant), np.random.default_rng(11), []
        for _ in range(300):  # the operator drives the point far out: steps without a usable reading occur
            a = 0.21 * state.t
            step(controller, plant, state, np.array([0.6 * np.cos(a), 0.6 * np.sin(a)]), CONDITIONS[condition], rng)
            out.append(_numbers(state))
        runs.append(out)
    without_reading = sum(1 for numbers in runs[1] if np.isnan(numbers[3][0, 0]))
    assert 0 < without_reading < 300  # both kinds of step were compared
    for k, (fused, pieces) in enumerate(zip(*runs, strict=True)):
        for a, b in zip(fused, pieces, strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), f"step {k + 1}: {a} != {b}"


def test_the_compiled_inverse_is_numpys_bit_for_bit():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        A = rng.standard_normal((3, 3)) * rng.uniform(0.01, 3.0, size=(3, 1))
        P = A @ A.T + 1e-4 * np.eye(3)
        P = 0.5 * (P + P.T)
        assert np.array_equal(compiled_inverse(P), np.linalg.inv(P))
