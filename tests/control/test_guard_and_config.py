"""The guard at the flatness singularity (v → 0) and the controller's configuration: every constant a field
with its documented default, the defaults that re-simulate older logs, refused values named."""

import inspect
from dataclasses import fields, replace

import numpy as np
import pytest

from experiment.control.conditions import CONDITIONS
from experiment.control.controller import Controller, ControllerConfig, ControllerState
from experiment.control.spline import circle_through_pose

CUSP_S = 5.0  # a sample s_k = 16 T/M and the knot 3 T/N coincide there (T = 20, M = 64, N = 12)


def _cusp_path(ctrl: Controller) -> np.ndarray:
    """A loop whose control points 3, 4 and 5 coincide: γ' = (P₅ − P₃)/2 · N/T = 0 at the knot s = 5."""
    X = circle_through_pose(ctrl.basis, np.array([0.0, 0.0, 0.0]), 10.0)
    X[3:6] = X[4]
    return X


def _step(cfg: ControllerConfig, s: float):
    ctrl = Controller(cfg)
    X = _cusp_path(ctrl)
    state = ControllerState(X, s, ctrl.user_value(ControllerState(X, s, np.zeros(2))))
    q_hat = np.array([*(ctrl.rows(s)[0] @ X), 0.3])
    with np.errstate(all="ignore"):
        return ctrl, state, ctrl.step(state, q_hat, np.diag([0.2, 0.2, 0.1]), np.zeros(2), 0.05, CONDITIONS["CG-N"])


def test_the_cusp_path_has_zero_speed_at_a_sample_and_at_the_robot():
    ctrl = Controller(ControllerConfig())
    X = _cusp_path(ctrl)
    assert np.linalg.norm(ctrl.rows(CUSP_S)[1] @ X) < 1e-12
    assert np.min(np.linalg.norm(ctrl.basis.b1 @ X, axis=1)) < 1e-12


def test_without_the_guard_the_step_breaks_at_the_singularity_and_with_it_stays_finite():
    try:
        ctrl, _, (new, out) = _step(ControllerConfig(v_guard=0.0), CUSP_S)
        broken = not (np.all(np.isfinite(out.u_c)) and np.all(np.isfinite(ctrl.flat_inputs(new))))
    except ZeroDivisionError:  # numba's scalar division
        broken = True
    assert broken
    ctrl, state, (new, out) = _step(ControllerConfig(v_guard=0.01), CUSP_S)
    assert np.all(np.isfinite(out.u_c)) and np.all(np.isfinite(out.feedback))
    assert np.all(np.isfinite(ctrl.flat_inputs(new)))
    assert abs(ctrl.flat_inputs(state)[1]) < 1e-20  # ω = cross / max(v², v_guard²) with cross ≈ 0
    tasks, _ = ctrl.task_terms(state, np.zeros(3), np.zeros(3), np.zeros(2))
    for t in tasks:  # every Jacobian finite and bounded (1/v is at most 1/v_guard; 𝒰' ~ 1/v³)
        assert np.all(np.isfinite(t.jacobian)) and np.abs(t.jacobian).max() < 1e6


def test_the_guard_changes_nothing_above_v_guard_bit_for_bit():
    ctrl = Controller(ControllerConfig())
    X = circle_through_pose(ctrl.basis, np.array([0.2, -0.1, 0.4]), 10.0)
    state = ControllerState(X, 3.0, ctrl.user_value(ControllerState(X, 3.0, np.zeros(2))))
    args = (np.array([0.3, -0.2, 0.5]), np.diag([0.2, 0.3, 0.1]), np.array([0.1, 0.0]), 0.05, CONDITIONS["CG-H"])
    c0, c1 = Controller(ControllerConfig(v_guard=0.0)), Controller(ControllerConfig(v_guard=0.01))
    plain, guarded = c0.step(state, *args), c1.step(state, *args)
    for a, b in ((plain[0].control_points, guarded[0].control_points), (plain[1].u_c, guarded[1].u_c),
                 (plain[1].feedback, guarded[1].feedback), (c0.flat_inputs(plain[0]), c1.flat_inputs(guarded[0]))):
        assert np.array_equal(a, b)


# the constants issue #12 named; each a field with a default and a comment saying what it is
CONSTANTS = {"max_point_step": 0.08, "max_substeps": 8, "rank_eps": 1e-9, "sigma0": 1e-3, "lambda_max": 1e-2,
             "point_rate_max": 2.0, "cg_rate_max": 1.0, "v_min": 0.15, "v_guard": 0.0, "saturation": "uniform",
             "measurement_variance_rate": None, "ekf_update": "first_order"}


def test_every_constant_is_a_field_with_its_default():
    defaults = {f.name: f.default for f in fields(ControllerConfig)}
    for name, value in CONSTANTS.items():
        assert defaults[name] == value, name
    lines = inspect.getsource(ControllerConfig).splitlines()
    for name in defaults:  # documented: a comment on the field's line or the one above it
        line = next(i for i, text in enumerate(lines) if text.strip().startswith(f"{name}:"))
        assert "#" in lines[line - 1] + lines[line], f"ControllerConfig.{name} has no comment saying what it is"


@pytest.mark.parametrize(("field", "value", "message"), [
    ("saturation", "fast", "saturation must be 'uniform' or 'stack', got 'fast'"),
    ("ekf_update", "ukf", "ekf_update must be 'first_order' or 'second_order', got 'ukf'"),
    ("max_substeps", 0, "max_substeps must be an integer ≥ 1, got 0"),
    ("max_point_step", 0.0, "max_point_step must be > 0, got 0.0"),
    ("v_guard", -1.0, "v_guard must be ≥ 0, got -1.0"),
    ("rank_eps", -1e-9, "rank_eps must be ≥ 0, got -1e-09"),
    ("sigma0", 0.0, "sigma0 must be > 0, got 0.0"),
    ("measurement_variance_rate", 0.0, "measurement_variance_rate must be > 0 Hz (or left out), got 0.0"),
])
def test_a_bad_value_is_refused_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        replace(ControllerConfig(), **{field: value})


def test_the_flat_inputs_the_step_remembers_are_those_of_the_path_it_returned():
    """The step computes the next flat inputs with the new path; a state with other control points or
    another s is computed afresh (never a stale value)."""
    ctrl = Controller(ControllerConfig())
    X = circle_through_pose(ctrl.basis, np.array([0.2, -0.1, 0.4]), 10.0)
    state = ControllerState(X, 3.0, ctrl.user_value(ControllerState(X, 3.0, np.zeros(2))))
    new, _ = ctrl.step(state, np.array([0.3, -0.2, 0.5]), np.diag([0.2, 0.3, 0.1]), np.zeros(2), 0.05,
                       CONDITIONS["CG-N"])
    fresh = Controller(ControllerConfig())
    np.testing.assert_allclose(ctrl.flat_inputs(new), fresh.flat_inputs(new), rtol=1e-15)
    for other in (replace(new, s=4.0), replace(new, control_points=new.control_points + 0.1)):
        assert np.array_equal(ctrl.flat_inputs(other), fresh.flat_inputs(other))
