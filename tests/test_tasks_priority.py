"""Tasks 1–4 (values, Jacobians, drifts), the recursive priority (Appendix), feedback (eq. (5)), closed loop."""

import numpy as np
import pytest

from experiment.control.conditions import CONDITIONS, get_condition
from experiment.control.controller import Controller, ControllerConfig, ControllerState
from experiment.control.spline import SampledBasis, circle_through_pose
from experiment.control.unicycle import unicycle_step
from experiment.world.plant import PlantConfig, initial_state, run_fixed_point

T = 20.0


def _path(seed, n=12):
    rng = np.random.default_rng(seed)
    basis = SampledBasis.build(n, T, 64)
    X = circle_through_pose(basis, np.array([0.1, -0.2, 0.7]), 10.0)
    return X + 0.15 * rng.standard_normal(X.shape)


def _fd_jacobian(f, X, h=1e-6):
    cols = []
    for i in range(X.size):
        E = np.zeros(X.size)
        E[i] = h
        cols.append((f(X + E.reshape(X.shape)) - f(X - E.reshape(X.shape))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("user_task", ["point", "centroid"])
def test_each_task_value_and_jacobian_match_finite_differences(user_task):
    cfg = ControllerConfig(user_task=user_task, v_min=0.6)  # v_min above some speeds: regularity active
    ctrl = Controller(cfg)
    X = _path(1)
    q_hat = np.array([0.2, 0.1, 0.5])
    state = ControllerState(X, 3.3, np.array([0.4, -0.3]))
    tasks, _ = ctrl.task_terms(state, q_hat, np.zeros(3), np.zeros(2))
    assert tasks[1].value[0] > 0  # the regularity potential is active somewhere on this path
    for i, task in enumerate(tasks):
        def value(Xp, i=i):
            return ctrl.task_terms(ControllerState(Xp, 3.3, state.usr_desired), q_hat, np.zeros(3),
                                   np.zeros(2))[0][i].value
        np.testing.assert_allclose(task.jacobian, _fd_jacobian(value, X), rtol=1e-5, atol=1e-6,
                                   err_msg=f"task {i + 1}")


def test_drifts_are_the_derivatives_along_the_loop_parameter():
    ctrl = Controller(ControllerConfig(user_task="point"))
    X = _path(2)
    q_hat = np.array([0.2, 0.1, 0.5])
    h = 1e-6

    def tasks_at(s):
        return ctrl.task_terms(ControllerState(X, s, np.zeros(2)), q_hat, np.zeros(3), np.zeros(2))[0]

    s = 4.2
    for i in (0, 3):  # coherency (J_s ṡ) and the point ahead (γ'(s_t + s̃))
        fd = (tasks_at(s + h)[i].value - tasks_at(s - h)[i].value) / (2 * h)
        np.testing.assert_allclose(tasks_at(s)[i].drift, fd, rtol=1e-5, atol=1e-6)


def _stack_depths(ctrl, state, q_hat, P, u_h):
    c = ctrl.config
    tasks, _ = ctrl.task_terms(state, q_hat, np.zeros(3), u_h)
    gains = [c.k_coherency, c.k_regularity, c.k_length, c.k_user]
    solutions = [ctrl.stack(tasks[:k], gains[:k]) for k in range(1, 5)]
    _, grad = ctrl.log_schatten_and_gradient(state.control_points, ctrl.rows(state.s)[0], np.linalg.inv(P))
    u4, N4, _ = solutions[-1]
    u5 = u4 + c.k_cg * N4 @ grad
    return tasks, [s[0] for s in solutions] + [u5]


@pytest.mark.parametrize("seed", range(3))
def test_lower_tasks_never_change_the_rates_of_higher_ones(seed):
    ctrl = Controller(ControllerConfig(user_task="centroid", v_min=0.6))
    X = _path(seed)
    state = ControllerState(X, 5.0 + seed, np.array([0.3, 0.2]))
    tasks, us = _stack_depths(ctrl, state, np.array([0.3, -0.1, 0.2]), np.diag([0.3, 0.2, 0.1]),
                              np.array([0.1, -0.05]))
    assert tasks[1].value[0] > 0  # all four tasks active
    for i in range(4):  # task i's rate J_i u with the stack cut after task i, and with every lower task
        ref = tasks[i].jacobian @ us[i]
        for deeper in us[i + 1:]:
            np.testing.assert_allclose(tasks[i].jacobian @ deeper, ref, rtol=0, atol=1e-9)
    # and the higher tasks are regulated as asked: J_i u = −k_i o_i − drift_i
    c = ctrl.config
    for i, k in ((0, c.k_coherency), (2, c.k_length), (3, c.k_user)):
        np.testing.assert_allclose(tasks[i].jacobian @ us[-1], -k * tasks[i].value - tasks[i].drift, atol=1e-8)


def test_feedback_direction_increases_the_schatten_norm():
    """Moving the user's point a small step along f_usr (eq. (5)) — with the path following through the
    stack's least-norm change for the user task — increases ‖G‖_μ."""
    for user_task in ("point", "centroid"):
        ctrl = Controller(ControllerConfig(user_task=user_task))
        for seed in range(4):
            X = _path(seed)
            state = ControllerState(X, 2.0 * seed, ctrl.user_value(ControllerState(X, 2.0 * seed, np.zeros(2))))
            P_inv = np.diag([20.0, 30.0, 5.0])
            q_hat = np.array([*(ctrl.rows(state.s)[0] @ X), 0.0])
            _, out = ctrl.step(state, q_hat, np.linalg.inv(P_inv), np.zeros(2), 0.0, CONDITIONS["N"])
            f = out.feedback
            assert np.linalg.norm(f) > 0
            tasks, _ = ctrl.task_terms(state, q_hat, np.zeros(3), np.zeros(2))
            _, N3, _ = ctrl.stack(tasks[:3], [1.0, 1.0, 1.0])
            J4 = tasks[3].jacobian
            eps = 1e-4 / np.linalg.norm(f)
            dX = (np.linalg.pinv(J4 @ N3) @ (eps * f)).reshape(X.shape)
            b = ctrl.rows(state.s)[0]
            before = ctrl.log_schatten_and_gradient(X, b, P_inv)[0]
            after = ctrl.log_schatten_and_gradient(X + dX, b, P_inv)[0]
            assert after > before, (user_task, seed)


def test_literal_eq5_feedback_is_available_and_differs():
    X = _path(1)
    P = np.diag([0.05, 0.03, 0.2])
    outs = {}
    for mode in ("user", "paper"):
        ctrl = Controller(ControllerConfig(feedback_projection=mode))
        state = ControllerState(X, 2.0, ctrl.user_value(ControllerState(X, 2.0, np.zeros(2))))
        q_hat = np.array([*(ctrl.rows(2.0)[0] @ X), 0.0])
        outs[mode] = ctrl.step(state, q_hat, P, np.zeros(2), 0.0, CONDITIONS["N"])[1].feedback
    assert not np.allclose(outs["user"], outs["paper"])
    with pytest.raises(ValueError, match="feedback_projection must be 'user' or 'paper'"):
        ControllerConfig(feedback_projection="x")


def test_conditions_are_data_and_unknown_names_list_the_known_ones():
    assert [c.name for c in CONDITIONS.values()] == ["N", "CG-N", "CG-V", "CG-H"]
    assert not get_condition("N").cg_task and get_condition("CG-H").feedback == "force"
    with pytest.raises(ValueError, match="unknown condition 'CG-X'; the conditions are N, CG-N, CG-V, CG-H"):
        get_condition("CG-X")


def test_coherency_error_decays_exponentially_at_rate_k1():
    """With an estimate that moves as the EKF predicts (no readings), ¹o decays as exp(−k₁ t)."""
    cfg = ControllerConfig(user_task="centroid")
    ctrl = Controller(cfg)
    dt = 0.005
    X = circle_through_pose(ctrl.basis, np.array([0.0, 0.0, 0.0]), 10.0)
    state = ControllerState(X, 0.0, ctrl.user_value(ControllerState(X, 0.0, np.zeros(2))))
    q_hat = np.array([0.1, -0.08, 0.05])  # an initial coherency error
    errs = []
    for k in range(200):
        u = ctrl.flat_inputs(state)
        state, out = ctrl.step(state, q_hat, np.diag([0.1, 0.1, 0.1]), np.zeros(2), dt, CONDITIONS["N"])
        errs.append(np.linalg.norm(out.task_values[0]))
        q_hat = unicycle_step(q_hat, u, dt)
        state = ControllerState(state.control_points, (k + 1) * dt, state.usr_desired)
    t = np.arange(200) * dt
    slope = np.polyfit(t[10:], np.log(errs[10:]), 1)[0]
    assert slope == pytest.approx(-cfg.k_coherency, rel=0.05)


@pytest.mark.parametrize("user_task", ["point", "centroid"])
def test_sixty_second_closed_loop_keeps_length_within_one_percent(user_task):
    cfg = ControllerConfig(user_task=user_task)
    out = run_fixed_point(cfg, PlantConfig(), CONDITIONS["CG-N"], 60.0, seed=1)
    assert np.abs(out["loop_length"] / cfg.length_desired - 1).max() < 0.01
    # the coherency error, large at the start (estimate 1.5 m off), is small for most of the run
    assert out["coherency_error"][0] > 0.5
    assert np.median(out["coherency_error"][out["t"] > 10]) < 0.05


def test_cg_task_raises_mean_information_for_each_of_five_seeds():
    """Closed-loop evidence (issue item 10): the user's point (the centroid) held still for 60 s; the time
    mean of λ_min(P⁻¹) is higher with the CG task (CG-N) than without it (N), seed by seed."""
    cfg = ControllerConfig(user_task="centroid")
    plant = PlantConfig(q0_true=(0.0, 1.0, 0.0))
    for seed in range(5):
        n = run_fixed_point(cfg, plant, CONDITIONS["N"], 60.0, seed)["lambda_min_info"].mean()
        cg = run_fixed_point(cfg, plant, CONDITIONS["CG-N"], 60.0, seed)["lambda_min_info"].mean()
        assert cg > n, (seed, n, cg)


def test_initial_state_is_coherent_with_the_estimate():
    ctrl = Controller(ControllerConfig())
    st = initial_state(ctrl, PlantConfig())
    np.testing.assert_allclose(ctrl.rows(0.0)[0] @ st.ctrl.control_points, [-0.4, 0.5], atol=0.02)


@pytest.mark.parametrize("user_task", ["point", "centroid"])
def test_the_compiled_step_computes_what_the_task_and_stack_methods_say(user_task):
    """Controller.step runs one compiled kernel; it must equal the composition of the tested pieces."""
    cfg = ControllerConfig(user_task=user_task, point_rate_max=1e6, cg_rate_max=1e6)
    ctrl = Controller(cfg)
    X = _path(4)
    state = ControllerState(X, 3.0, np.array([0.2, -0.1]))
    q_hat, P = np.array([0.1, 0.2, 0.4]), np.diag([0.2, 0.3, 0.1])
    u_h, q_dot = np.array([0.05, 0.02]), np.array([0.3, 0.1, 0.2])
    _, out = ctrl.step(state, q_hat, P, u_h, 0.01, CONDITIONS["CG-V"], q_hat_dot=q_dot)
    tasks, _ = ctrl.task_terms(state, q_hat, q_dot, u_h)
    u4, N4, N3 = ctrl.stack(tasks, [cfg.k_coherency, cfg.k_regularity, cfg.k_length, cfg.k_user])
    _, grad = ctrl.log_schatten_and_gradient(X, ctrl.rows(3.0)[0], np.linalg.inv(P))
    np.testing.assert_allclose(out.gradient, grad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out.u_c, u4 + cfg.k_cg * N4 @ grad, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(out.feedback, cfg.beta * tasks[3].jacobian @ (N3 @ grad - N4 @ grad), atol=1e-10)
    for a, b in zip(out.task_values, (t.value for t in tasks), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


def _held_then_reversed(leash: float, push: float = 3.0, seconds: float = 5.0):
    """The operator pushes the point at ``push`` m/s along +x (faster than point_rate_max) for ``seconds``,
    then reverses; returns usr_d − usr over time (the pull of the user task) and the reversal step."""
    from experiment.world.plant import advance

    cfg = ControllerConfig(user_task="point", user_leash=leash)
    ctrl, plant = Controller(cfg), PlantConfig()
    state = initial_state(ctrl, plant)
    rng = np.random.default_rng(0)
    gaps = []
    n_push, n_back = int(seconds / plant.dt), int(1.5 / plant.dt)
    for k in range(n_push + n_back):
        u_h = np.array([push if k < n_push else -push, 0.0])
        advance(ctrl, plant, state, u_h, CONDITIONS["N"], rng)
        gaps.append(state.ctrl.usr_desired - state.last_output.usr)
    return np.array(gaps), n_push, plant.dt


def test_the_desired_point_is_leashed_so_a_reversal_answers_at_once():
    gaps, n_push, dt = _held_then_reversed(leash=1.0)
    dist = np.hypot(gaps[:, 0], gaps[:, 1])
    assert dist.max() <= 1.0 + 2 * 3.0 * dt  # the leash (+ the one step the point lags the clamp)
    later = n_push + int(1.2 / dt)
    assert gaps[later, 0] < 0  # 1.2 s after the reversal the user task pulls the point back
    # eq. (10) literally: the desired point runs metres ahead and still pulls forward then
    free, _, _ = _held_then_reversed(leash=1e9)
    assert np.hypot(free[:, 0], free[:, 1]).max() > 5.0
    assert free[later, 0] > 5.0


def test_a_non_positive_leash_is_refused():
    with pytest.raises(ValueError, match="user_leash must be > 0 m"):
        ControllerConfig(user_leash=0.0)
