"""The compiled control step (Controller.step) against the independent plain-numpy reference
(tests/control/reference_step.py), over the eight branches point/centroid × user/paper feedback ×
flatness regularity on/off, with the speed cap and the Euler sub-steps inactive and active, under both
saturation rules, with the cap falling on every level of the stack it can reach."""

from dataclasses import replace
from itertools import product

import numpy as np
import pytest
import reference_step as ref

from experiment.control.conditions import CONDITIONS
from experiment.control.controller import Controller, ControllerConfig, ControllerState
from experiment.control.spline import SampledBasis, circle_through_pose

BRANCHES = list(product(("point", "centroid"), ("user", "paper"), (True, False)))
OFF = 1e6  # a cap that never acts


def _case(seed: int, user_task: str, regularity: bool):
    """A perturbed loop, an estimate near its pose at s, a command, a prior; regularity on via v_min."""
    rng = np.random.default_rng(seed)
    basis = SampledBasis.build(12, 20.0, 64)
    X = circle_through_pose(basis, np.array([0.1, -0.2, 0.7]), 10.0) + 0.15 * rng.standard_normal((12, 2))
    s = float(rng.uniform(0, 20))
    p, d1, _ = ref.Geometry(_cfg(user_task, regularity)).rows(s)
    q_hat = np.array([*(p @ X + rng.normal(0, 0.02, 2)), np.arctan2(*(d1 @ X)[::-1]) + rng.normal(0, 0.02)])
    A = rng.standard_normal((3, 3))
    return X, s, q_hat, A @ A.T + np.diag([2.0, 2.0, 0.5]), rng.normal(0, 0.4, 2), rng.normal(0, 0.3, 2)


def _cfg(user_task: str, regularity: bool, **kw) -> ControllerConfig:
    return ControllerConfig(user_task=user_task, v_min=0.6 if regularity else 0.05, **kw)


def _compare(cfg: ControllerConfig, X, s, usr_d, q_hat, P_inv, u_h, dt, condition) -> dict:
    """Run both; assert every output agrees to 1e-9 (relative to its size); return the reference's."""
    ctrl = Controller(cfg)
    new, out = ctrl.step(ControllerState(X, s, usr_d), q_hat, np.linalg.inv(P_inv), u_h, dt, CONDITIONS[condition],
                         P_inv=P_inv)
    r = ref.control_step(cfg, X, s, usr_d, q_hat, P_inv, u_h, dt, CONDITIONS[condition].cg_task)
    pairs = {"u_c": (out.u_c, r["u"]), "X": (new.control_points, r["X"]), "usr_d": (new.usr_desired, r["usr_d"]),
             "usr": (out.usr, r["usr"]), "feedback": (out.feedback, r["feedback"]),
             "log_norm": (out.log_schatten, r["log_norm"]), "gradient": (out.gradient, r["grad"]),
             "task values": (np.concatenate(out.task_values), r["values"]),
             "inputs": (ctrl.flat_inputs(new), r["inputs"]), "cap_scale": (out.cap_scale, r["cap_scale"])}
    for name, (got, want) in pairs.items():
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * scale, err_msg=f"{name} ({cfg.saturation})")
    assert (out.cap_task, out.substeps) == (r["cap_task"], r["substeps"])
    return r


def _caps_reaching_every_level(levels: list[np.ndarray]) -> list[float]:
    """Caps between the speeds of the partial sums of the levels: each makes the stack rule scale another."""
    partial = np.cumsum(np.array(levels), axis=0)
    speeds = np.unique([0.0] + [ref.fastest(u) for u in partial])
    return [float(c) for c in 0.5 * (speeds[1:] + speeds[:-1])]


@pytest.mark.parametrize(("user_task", "feedback", "regularity"), BRANCHES)
def test_the_compiled_step_equals_the_reference(user_task, feedback, regularity):
    X, s, q_hat, P_inv, u_h, gap = _case(4, user_task, regularity)
    cfg0 = _cfg(user_task, regularity, feedback_projection=feedback, point_rate_max=OFF, cg_rate_max=OFF,
                max_point_step=OFF)
    usr_d = ref.user_value(ref.Geometry(cfg0), X.astype(complex), s, np.zeros(2)).real + gap
    reached = set()
    for condition in ("N", "CG-V"):
        free = _compare(cfg0, X, s, usr_d, q_hat, P_inv, u_h, 0.05, condition)  # nothing capped, one step
        assert (free["values"][3] > 0) == regularity
        assert free["cap_task"] == 0 and free["substeps"] == 1
        substeps = replace(cfg0, max_point_step=0.2 * ref.fastest(free["u"]) * 0.05)
        assert _compare(substeps, X, s, usr_d, q_hat, P_inv, u_h, 0.05, condition)["substeps"] > 1
        capped_cg = replace(cfg0, cg_rate_max=1.0)
        levels = ref.evaluate(ref.Geometry(capped_cg), X, s, q_hat, _q_dot(cfg0, X, s, q_hat), usr_d, u_h, P_inv,
                              CONDITIONS[condition].cg_task)["levels"]
        for cap, rule, step in product(_caps_reaching_every_level(levels), ("uniform", "stack"), (OFF, 0.01)):
            cfg = replace(capped_cg, point_rate_max=cap, saturation=rule, max_point_step=step)
            reached.add((rule, _compare(cfg, X, s, usr_d, q_hat, P_inv, u_h, 0.05, condition)["cap_task"]))
    assert {("uniform", 1), ("stack", 1), ("stack", 3), ("stack", 4), ("stack", 5)} <= reached, reached


@pytest.mark.parametrize("user_task", ["point", "centroid"])
def test_literal_eq5_is_beta_j4_times_the_gradient(user_task):
    """f_usr = β J₄ (I − N₄) ∇ and J₄ N₄ = 0, so eq. (5) as printed is β J₄ ∇ (to 1e-9)."""
    X, s, q_hat, P_inv, u_h, gap = _case(5, user_task, True)
    cfg = _cfg(user_task, True, feedback_projection="paper", beta=0.7)
    usr_d = ref.user_value(ref.Geometry(cfg), X.astype(complex), s, np.zeros(2)).real + gap
    _, out = Controller(cfg).step(ControllerState(X, s, usr_d), q_hat, np.linalg.inv(P_inv), u_h, 0.05,
                                  CONDITIONS["CG-V"], P_inv=P_inv)
    r = ref.evaluate(ref.Geometry(cfg), X, s, q_hat, _q_dot(cfg, X, s, q_hat), usr_d, u_h, P_inv, True)
    J4 = r["tasks"][3][1]
    want = cfg.beta * J4 @ r["grad"]
    np.testing.assert_allclose(out.feedback, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    assert np.abs(J4 @ r["N4"]).max() < 1e-9
    user = Controller(_cfg(user_task, True, beta=0.7)).step(ControllerState(X, s, usr_d), q_hat,
                                                           np.linalg.inv(P_inv), u_h, 0.05, CONDITIONS["CG-V"],
                                                           P_inv=P_inv)[1].feedback
    assert np.linalg.norm(user - out.feedback) > 1e-3 * np.linalg.norm(out.feedback)  # the default differs


def _q_dot(cfg, X, s, q_hat):
    v, w = ref.flat_inputs(ref.Geometry(cfg), X, s)
    return np.array([v * np.cos(q_hat[2]), v * np.sin(q_hat[2]), w])


def test_the_reference_derivatives_agree_with_finite_differences():
    """The reference's complex steps are right (a check of the checker): central differences at 1e-6."""
    X, s, q_hat, P_inv, u_h, gap = _case(7, "centroid", True)
    geo = ref.Geometry(_cfg("centroid", True))
    _, grad = ref.log_norm_and_gradient(geo, X, s, P_inv, geo.cfg.reading_variances())
    e = np.zeros(X.size)
    e[5] = 1e-6
    plus = ref.log_norm_and_gradient(geo, X + e.reshape(X.shape), s, P_inv, geo.cfg.reading_variances())[0]
    minus = ref.log_norm_and_gradient(geo, X - e.reshape(X.shape), s, P_inv, geo.cfg.reading_variances())[0]
    assert grad[5] == pytest.approx((plus - minus) / 2e-6, rel=1e-6)
    J = ref.tasks(geo, X, s, q_hat, np.zeros(3), gap, u_h)[3][1]
    fd = (ref.user_value(geo, X + e.reshape(X.shape), s, gap) - ref.user_value(geo, X - e.reshape(X.shape), s,
                                                                                gap)) / 2e-6
    np.testing.assert_allclose(J[:, 5], fd, rtol=1e-6, atol=1e-9)
