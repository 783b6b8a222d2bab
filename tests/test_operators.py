"""The simulated operator (experiment/operators)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from experiment.operators import (
    PARAM_SPECS,
    Command,
    Observation,
    OperatorParams,
    SimulatedOperator,
    describe,
    sample_operator_params,
    sample_population,
)
from experiment.world.scenarios import MonitoringState, PowerGridState, tile_grid

DT = 0.01
ANG = np.linspace(0.0, 2.0 * np.pi, 100, endpoint=False)
UNIT_CIRCLE = np.column_stack([np.cos(ANG), np.sin(ANG)])
QUIET = OperatorParams(noise_const=0.0, noise_sdn=0.0)  # no motor noise: exact responses


def op(params=QUIET, scenario="power_grid", seed=0) -> SimulatedOperator:
    return SimulatedOperator(params, scenario, np.random.default_rng(seed))


def pg_obs(k, *, switch=(1.5, 1.5), robot=(0.0, 0.0, 0.0), cp=(0.5, 0.0), arrow=None, force=None, dt=DT):
    return Observation(
        t=k * dt,
        dt=dt,
        estimated_pose=np.array(robot, dtype=float),
        controlled_point=np.array(cp, dtype=float),
        path_samples=UNIT_CIRCLE,
        next_switch=None if switch is None else np.array(switch, dtype=float),
        arrow=None if arrow is None else np.array(arrow, dtype=float),
        force=None if force is None else np.array(force, dtype=float),
    )


def random_stream(n, seed=1):
    """Observations with varying robot, point, switch, arrow and force."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        out.append(
            pg_obs(
                k,
                switch=(1.5, 1.5) if k < n // 2 else (-1.5, 1.5),
                robot=(*rng.uniform(-2, 2, 2), rng.uniform(-3, 3)),
                cp=tuple(rng.uniform(-2, 2, 2)),
                arrow=tuple(rng.normal(0, 0.2, 2)),
                force=tuple(rng.normal(0, 2.0, 2)),
            )
        )
    return out


# ------------------------------------------------------------------------------------- population


def test_parameters_lie_in_documented_ranges_and_differ_across_seeds():
    draws = [sample_operator_params(seed) for seed in range(300)]
    for name, spec in PARAM_SPECS.items():
        values = np.array([getattr(p, name) for p in draws], dtype=float)
        assert values.min() >= spec.lo and values.max() <= spec.hi, name
        assert values.std() > 0, f"{name} does not vary across people"
        assert spec.unit and spec.source, name
    ten = [sample_operator_params(seed) for seed in range(10)]
    assert len({(p.delay, p.gain, p.compliance, p.attention) for p in ten}) == 10
    # typical spreads: delays around 0.25 s, stiffness 150–800 N/m
    delays = np.array([p.delay for p in draws])
    assert 0.23 < delays.mean() < 0.27
    stiff = 1.0 / np.array([p.compliance for p in draws])
    assert stiff.min() >= 150.0 - 1e-9 and stiff.max() <= 800.0 + 1e-9
    assert isinstance(draws[0].give_up_count, int)


def test_sampling_is_reproducible_and_accepts_generators_and_overrides():
    assert sample_operator_params(7) == sample_operator_params(7)
    assert sample_operator_params(7) != sample_operator_params(8)
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    assert sample_operator_params(g1) == sample_operator_params(g2)
    p = sample_operator_params(7, max_rate=0.3, delay=0.2)
    assert p.max_rate == 0.3 and p.delay == 0.2
    assert replace(p, max_rate=0.5, delay=sample_operator_params(7).delay) == sample_operator_params(7)
    pop = sample_population(10, seed=42)
    assert pop == sample_population(10, seed=42) and len(set(pop)) == 10
    with pytest.raises(ValueError, match="unknown operator parameter"):
        sample_operator_params(1, reaction_time=0.2)
    assert "compliance" in describe() and "Mussa-Ivaldi" in describe()


def test_params_validation_names_the_field():
    with pytest.raises(ValueError, match="delay"):
        OperatorParams(delay=0.0)
    with pytest.raises(ValueError, match="attention"):
        OperatorParams(attention=1.5)
    with pytest.raises(ValueError, match="unknown scenario"):
        SimulatedOperator(OperatorParams(), "maze", np.random.default_rng(0))


# ------------------------------------------------------------------------------------- the model


def test_deterministic_given_params_seed_and_observations():
    params = sample_operator_params(5)
    stream = random_stream(400)
    o1, o2, o3 = op(params, seed=11), op(params, seed=11), op(params, seed=12)
    c1 = np.array([o1.act(o).u_h for o in stream])
    c2 = np.array([o2.act(o).u_h for o in stream])
    c3 = np.array([o3.act(o).u_h for o in stream])
    assert np.array_equal(c1, c2)
    assert not np.array_equal(c1, c3)
    assert isinstance(o2.act(stream[0]), Command)
    # reset + a fresh generator with the same seed replays exactly
    o1.reset()
    o1.rng = np.random.default_rng(11)
    assert np.array_equal(np.array([o1.act(o).u_h for o in stream]), c1)


def test_saturation_holds():
    params = sample_operator_params(2, max_rate=0.5)
    o = op(params, seed=2)
    for k in range(300):
        # far goal, a big arrow and a big force: every term pushes
        far = dict(switch=(50.0, 50.0), robot=(-50.0, -50.0, 0.0), cp=(-50, -50))
        c = o.act(pg_obs(k, **far, arrow=(3, 3), force=(40, 40)))
        assert np.hypot(*c.u_h) <= 0.5 + 1e-12
    assert np.hypot(*c.u_h) == pytest.approx(0.5)
    # the person's own top speed holds without feedback and noise
    q = op(replace(QUIET, max_speed=0.3), seed=0)
    cs = [q.act(pg_obs(k, switch=(5.0, 0.0), robot=(-5.0, 0.0, 0.0), cp=(-5.0, 0.0))) for k in range(60)]
    assert np.hypot(*cs[-1].u_h) == pytest.approx(0.3)


@pytest.mark.parametrize(("delay", "dt", "steps"), [(0.25, 0.01, 25), (0.2, 0.01, 20), (0.3, 0.02, 15)])
def test_delay_shifts_the_response_by_the_right_number_of_steps(delay, dt, steps):
    o = op(replace(QUIET, delay=delay), seed=0)
    k_on = 10  # the switch appears (turns red) at step 10
    us = []
    for k in range(k_on + steps + 5):
        c = o.act(pg_obs(k, switch=None if k < k_on else (1.5, 1.5), dt=dt))
        us.append(np.hypot(*c.u_h))
    assert o.delay_steps == steps
    assert all(u == 0.0 for u in us[: k_on + steps])
    assert us[k_on + steps] > 0.0


def test_command_points_toward_the_switch_without_feedback():
    o = op(QUIET, seed=0)
    robot, cp, sw = np.array([0.0, 0.0]), np.array([0.5, 0.0]), np.array([1.5, 1.5])
    for k in range(40):
        c = o.act(pg_obs(k, switch=sw, robot=(*robot, 0.0), cp=cp))
    u = c.u_h
    # beyond the switch on the approach line: the overshoot plus the follow-through (the robot trails the
    # point by the robot→point gap the person sees)
    lead = QUIET.follow_through * min(np.linalg.norm(cp - robot), QUIET.lead_max)
    goal = sw + (QUIET.overshoot + lead) * (sw - robot) / np.linalg.norm(sw - robot)
    np.testing.assert_allclose(o.goal, goal)
    # without follow-through the point is parked just past the switch
    o = op(replace(QUIET, follow_through=0.0), seed=0)
    for k in range(40):
        o.act(pg_obs(k, switch=sw, robot=(*robot, 0.0), cp=cp))
    np.testing.assert_allclose(o.goal, sw + QUIET.overshoot * (sw - robot) / np.linalg.norm(sw - robot))
    to_goal = (goal - cp) / np.linalg.norm(goal - cp)
    assert u @ to_goal / np.linalg.norm(u) > 0.999
    assert u @ (sw - cp) > 0.9 * np.linalg.norm(u) * np.linalg.norm(sw - cp)


def _paired(params, n, **feedback):
    """Commands of two identical operators, one without feedback and one with it."""
    a, b = op(params, seed=4), op(params, seed=4)
    ua = [a.act(pg_obs(k)).u_h for k in range(n)]
    ub = [b.act(pg_obs(k, **feedback)).u_h for k in range(n)]
    return np.array(ua), np.array(ub), b


def test_arrow_changes_the_command_in_its_direction_cg_v():
    params = replace(QUIET, attention=1.0, visual_gain=0.8, max_rate=5.0, max_speed=0.2)
    arrow = np.array([0.0, -0.1])
    ua, ub, _ = _paired(params, 60, arrow=arrow)
    n = round(params.delay / DT)
    # the arrow is seen with the reaction delay, then adds visual_gain · arrow at once …
    np.testing.assert_allclose(ub[:n], ua[:n])
    np.testing.assert_allclose(ub[n] - ua[n], params.visual_gain * arrow, atol=1e-12)
    # … and keeps pushing its way (the forward model then sees the extra motion and steers back a little)
    d = ub[n:] - ua[n:]
    assert np.all(d @ arrow > 0.9 * np.linalg.norm(d, axis=1) * np.linalg.norm(arrow))
    # an operator who never heeds the arrow ignores it
    ua, ub, _ = _paired(replace(params, attention=0.0), 60, arrow=arrow)
    np.testing.assert_allclose(ub, ua)


def test_attention_is_a_fraction_of_time():
    params = replace(QUIET, attention=0.6, attention_period=2.0)
    o = op(params, seed=9)
    heed = []
    for k in range(60000):  # 600 s
        o.act(pg_obs(k, arrow=(0.1, 0.0)))
        heed.append(o.attending)
    assert 0.5 < np.mean(heed) < 0.7
    switches = np.count_nonzero(np.diff(np.array(heed, dtype=int)))
    assert 400 < switches < 800  # ≈ 2 switches per 2 s cycle over 600 s


def test_force_changes_the_command_in_its_direction_cg_h_without_delay():
    params = replace(QUIET, compliance=1.0 / 400.0, rate_gain=6.0, max_rate=5.0)
    force = np.array([2.0, 1.0])
    ua, ub, _ = _paired(params, 40, force=force)
    # the hand is displaced at once (mechanics, no reaction delay): Δu = k_rate · c · F at every step
    np.testing.assert_allclose(ub[:1] - ua[:1], [6.0 / 400.0 * force], atol=1e-12)
    assert np.all((ub - ua) @ force > 0)


def test_noise_is_signal_dependent_and_smooth():
    params = replace(OperatorParams(), noise_const=0.0, noise_sdn=0.2, noise_tau=0.2, max_rate=10.0)
    o = op(params, seed=1)
    cs = np.array([o.act(pg_obs(k)).u_h for k in range(3000)])
    assert np.all(cs[:25] == 0.0)  # nothing commanded before the delay: no signal, no noise
    q = op(replace(params, noise_sdn=0.0), seed=1)
    clean = np.array([q.act(pg_obs(k)).u_h for k in range(3000)])
    resid = cs[200:] - clean[200:]
    assert resid.std() > 0.0
    # OU noise: strongly correlated from one 10 ms step to the next
    r = resid[:, 0]
    assert np.corrcoef(r[:-1], r[1:])[0, 1] > 0.9


# ------------------------------------------------------------------------------ closed loop, toy #1


def run_toy_power_grid(params, seed, *, offset=(0.0, 0.0), t_max=90.0, dt=DT):
    """A point integrating u_h is the robot; the scenario sees it as real = estimated (+ offset)."""
    o = SimulatedOperator(params, "power_grid", np.random.default_rng(seed))
    sc = PowerGridState()
    p = np.array([1.0, 1.0])
    off = np.asarray(offset, dtype=float)
    t = 0.0
    order = []
    while t < t_max and not sc.completed:
        obs = Observation.build(t, dt, np.array([p[0], p[1], 0.0]), p, UNIT_CIRCLE + p, sc.display())
        pn = p + o.act(obs).u_h * dt
        t += dt
        order += [e.index for e in sc.step(t, p + off, pn + off, p, pn)]
        p = pn
    return sc, o, order


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_toy_closed_loop_reaches_each_switch_in_order(seed):
    sc, _, order = run_toy_power_grid(sample_operator_params(seed), seed)
    assert order == [0, 1, 2, 3]
    assert sc.completed and sc.completion_time < 60.0
    assert sc.estimated_passes_without_activation == 0


def test_toy_closed_loop_keeps_making_passes_when_the_estimate_is_off():
    # the real robot is 0.5 m to the side of what the operator sees: passes over the switch fail
    sc, o, _ = run_toy_power_grid(sample_operator_params(1), 1, offset=(0.0, 0.5), t_max=30.0)
    assert sc.activated.sum() <= 1
    assert o.total_failed_passes >= 3
    assert sc.estimated_passes_without_activation >= 3


# ------------------------------------------------------------------------------------ scenario #2


def mon_obs(k, visited, *, centroid=(0.0, 0.0), radius=1.0, robot_angle=0.0, dt=DT, tiles=None):
    tiles = tile_grid() if tiles is None else tiles
    c = np.array(centroid, dtype=float)
    pos = c + radius * np.array([math.cos(robot_angle), math.sin(robot_angle)])
    return Observation(
        t=k * dt,
        dt=dt,
        estimated_pose=np.array([pos[0], pos[1], robot_angle + math.pi / 2]),
        controlled_point=c,
        path_samples=c + radius * UNIT_CIRCLE,
        tile_centres=tiles,
        tiles_visited=visited,
    )


@pytest.mark.parametrize(("side", "axis", "sign"), [("right", 0, 1), ("bottom", 1, -1), ("left", 0, -1)])
def test_monitoring_heads_for_unvisited_tiles(side, axis, sign):
    tiles = tile_grid()
    unvisited = {"right": tiles[:, 0] > 1.7, "bottom": tiles[:, 1] < -1.7, "left": tiles[:, 0] < -1.7}[side]
    o = op(QUIET, "monitoring")
    for k in range(60):
        c = o.act(mon_obs(k, ~unvisited))
    assert not c.ended
    assert sign * c.u_h[axis] > 0.1
    assert abs(c.u_h[1 - axis]) < abs(c.u_h[axis])


def test_monitoring_ends_when_all_shown_tiles_are_visited():
    o = op(QUIET, "monitoring")
    all_visited = np.ones(100, dtype=bool)
    n = round(QUIET.delay / DT)
    ended = [o.act(mon_obs(k, all_visited)).ended for k in range(n + 3)]
    assert not any(ended[:n]) and all(ended[n:])  # seen after the reaction delay
    assert np.all(o.act(mon_obs(n + 3, all_visited)).u_h == 0.0)


def test_monitoring_gives_up_on_the_last_few_after_patience():
    params = replace(QUIET, patience=5.0, give_up_count=2, replan_period=0.5)
    visited = np.ones(100, dtype=bool)
    visited[[0, 99]] = False  # two corner tiles the (frozen) path never reaches
    o = op(params, "monitoring")
    t_end = None
    for k in range(1200):
        if o.act(mon_obs(k, visited)).ended:
            t_end = k * DT
            break
    assert t_end is not None and 5.0 <= t_end <= 5.0 + params.delay + 0.05
    # with more tiles left than give_up_count it does not give up
    visited[[1, 2, 3]] = False
    o = op(params, "monitoring")
    assert not any(o.act(mon_obs(k, visited)).ended for k in range(1500))


def run_toy_monitoring(params, seed, *, dt=0.02, radius=1.2, speed=0.5, t_limit=400.0):
    """A rigid circular path around the centroid (which integrates u_h); the robot runs around it."""
    o = SimulatedOperator(params, "monitoring", np.random.default_rng(seed))
    sc = MonitoringState()  # default: 10 × 10 tiles over [-2.25, 2.25]², 400 s
    c = np.array([0.0, 0.0])
    phi, t = 0.0, 0.0
    pos = c + radius * np.array([1.0, 0.0])
    while not sc.done and t < t_limit:
        obs = Observation.build(
            t, dt, np.array([pos[0], pos[1], phi + math.pi / 2]), c, c + radius * UNIT_CIRCLE, sc.display()
        )
        cmd = o.act(obs)
        if cmd.ended:
            sc.end(t)
            break
        c = c + cmd.u_h * dt
        phi += speed / radius * dt
        new = c + radius * np.array([math.cos(phi), math.sin(phi)])
        t += dt
        sc.step(t, pos, new, pos, new)
        pos = new
    return sc


def test_toy_closed_loop_monitoring_covers_the_floor():
    sc = run_toy_monitoring(sample_operator_params(1), 1)
    s = sc.summary()
    assert s["tiles_estimated"] == s["tiles_real"] >= 95
    assert sc.done


# ------------------------------------------------------------------------------------ interfaces


def test_observation_build_from_scenario_displays():
    pg = PowerGridState()
    ob = Observation.build(0.0, DT, [0, 0, 0], [0, 0], UNIT_CIRCLE, pg.display(), arrow=np.zeros(2))
    np.testing.assert_allclose(ob.next_switch, pg.positions[0])
    assert ob.tile_centres is None and ob.arrow is not None and ob.force is None
    m = MonitoringState()
    ob = Observation.build(0.0, DT, [0, 0, 0], [0, 0], UNIT_CIRCLE, m.display())
    assert ob.tile_centres.shape == (100, 2) and ob.tiles_visited.dtype == bool
    assert ob.next_switch is None
    with pytest.raises(TypeError):
        Observation.build(0.0, DT, [0, 0, 0], [0, 0], UNIT_CIRCLE, object())
    with pytest.raises(AttributeError):
        ob.t = 1.0  # frozen


def test_monitoring_sweeps_the_stretch_ahead_over_unvisited_tiles():
    # a frozen unit-circle path, the robot at angle 0 running anticlockwise; one unvisited tile 0.3 m
    # outside the circle a quarter loop ahead (inside the attended stretch), one far away behind it
    tiles = np.array([[0.0, 1.3], [0.0, -3.5], [3.0, 3.0]])
    visited = np.array([False, False, True])
    params = replace(QUIET, replan_period=0.2, sweep_lead=0.1, sweep_window=0.3)
    o = op(params, "monitoring")
    for k in range(60):
        o.act(mon_obs(k, visited, robot_angle=0.0, tiles=tiles))
    # the smallest shift that puts the stretch within hit_radius of the near tile: about 0.1 m up
    assert o.covering == 1
    shift = np.array(o.goal)
    assert 0.05 <= shift[1] <= 0.3 + 1e-9 and abs(shift[0]) <= 0.3
    # the same tile behind the robot (outside the stretch): no small shift reaches it, the stretch is dragged
    tiles = np.array([[0.0, -1.3], [3.0, 3.0]])
    o = op(params, "monitoring")
    for k in range(60):
        o.act(mon_obs(k, np.array([False, True]), robot_angle=0.0, tiles=tiles))
    assert o.covering == 0
    assert o.goal[1] < -0.5  # the nearest stretch sample moved onto the tile


# ------------------------------------------------------------------------------------ #2 look: best_shift


def _dense_best_shift(stretch, tiles, shifts, hit_radius, shift_cost):
    """best_shift's definition computed in full: every shift × tile in reach × stretch sample."""
    if stretch.shape[0] == 0 or tiles.shape[0] == 0:
        return np.zeros(2), 0
    reach = float(np.hypot(shifts[:, 0], shifts[:, 1]).max()) + hit_radius
    d0 = tiles[:, None, :] - stretch[None, :, :]
    near = (d0[..., 0] ** 2 + d0[..., 1] ** 2).min(axis=1) <= reach * reach
    if not near.any():
        return np.zeros(2), 0
    rel = d0[near]
    gx = rel[None, :, :, 0] - shifts[:, None, None, 0]
    gy = rel[None, :, :, 1] - shifts[:, None, None, 1]
    count = ((gx * gx + gy * gy).min(axis=2) <= hit_radius * hit_radius).sum(axis=1)
    k = int(np.argmax(count - shift_cost * np.hypot(shifts[:, 0], shifts[:, 1])))
    return (np.zeros(2), 0) if count[k] == 0 else (shifts[k].astype(float), int(count[k]))


@pytest.mark.parametrize("seed", range(6))
def test_best_shift_equals_the_full_count_including_gaps_on_the_radius(seed):
    from experiment.operators.strategies import best_shift, shift_grid

    rng = np.random.default_rng(seed)
    shifts = shift_grid(1.05, 0.15)
    for case in range(40):
        # samples and tiles on a 5 cm lattice: many gaps land on the 0.2 m hit radius (up to rounding)
        w, k = int(rng.integers(0, 40)), int(rng.integers(0, 60))
        stretch = 0.05 * rng.integers(-40, 40, (w, 2)) + (0.0 if case % 2 else rng.normal(0, 0.3, 2))
        tiles = 0.05 * rng.integers(-60, 60, (k, 2)).astype(float)
        for hit, cost in ((0.2, 1.5), (0.15, 0.0), (0.5, 10.0)):
            got, want = best_shift(stretch, tiles, shifts, hit, cost), _dense_best_shift(stretch, tiles, shifts, hit,
                                                                                          cost)
            assert got[1] == want[1] and np.array_equal(got[0], want[0]), (case, hit, cost)
    far = np.array([[50.0, 50.0]])  # no tile in reach: the zero shift, nothing covered
    assert best_shift(UNIT_CIRCLE[:10], far, shifts, 0.2, 1.5)[1] == 0
