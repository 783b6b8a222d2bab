"""Rules of the two scenarios (experiment/world/scenarios.py), their registry and their protocol sections."""

from __future__ import annotations

import numpy as np
import pytest

from experiment.protocol import load_protocol
from experiment.world.scenarios import (
    SCENARIO_CLASSES,
    MonitoringConfig,
    MonitoringDisplay,
    MonitoringState,
    PowerGridConfig,
    PowerGridDisplay,
    PowerGridState,
    canonical_scenario,
    make_scenario,
    make_state,
    scenario_class,
    segment_point_distance,
    tile_grid,
)

SW = ((1.5, 1.5), (-1.5, 1.5), (-1.5, -1.5), (1.5, -1.5))
FAR = np.array([10.0, 10.0])


def pg(time_limit: float | None = 90.0, **kw) -> PowerGridState:
    return PowerGridState(PowerGridConfig(switches=SW, **kw), time_limit)


def real_step(state, t, a, b):
    """A step where the real robot moves a→b and the estimate stays far away."""
    return state.step(t, np.asarray(a, float), np.asarray(b, float), FAR, FAR)


# ------------------------------------------------------------------------------------------- geometry


def test_segment_point_distance_vectorised():
    pts = np.array([[0.5, 1.0], [-1.0, 0.0], [3.0, -4.0], [0.5, 0.0]])
    d, tau = segment_point_distance(np.array([0.0, 0.0]), np.array([1.0, 0.0]), pts)
    np.testing.assert_allclose(d, [1.0, 1.0, np.hypot(2.0, 4.0), 0.0])
    np.testing.assert_allclose(tau, [0.5, 0.0, 1.0, 0.5])
    # zero-length segment: plain point distance
    d0, tau0 = segment_point_distance(np.array([1.0, 1.0]), np.array([1.0, 1.0]), pts)
    np.testing.assert_allclose(d0, np.hypot(*(pts - 1.0).T))
    assert np.all(tau0 == 0.0)


def test_tile_grid_default_is_paper_size_and_pitch():
    c = tile_grid()
    assert c.shape == (100, 2)
    np.testing.assert_allclose(c[0], [-2.25, -2.25])
    np.testing.assert_allclose(c[-1], [2.25, 2.25])
    np.testing.assert_allclose(c[1, 0] - c[0, 0], 0.5)
    np.testing.assert_allclose(c[10, 1] - c[0, 1], 0.5)


def test_tile_grid_single_row_or_column_is_centred_and_bad_grids_are_refused():
    np.testing.assert_allclose(tile_grid(1, 3, (0.0, 2.0), (-1.0, 1.0)), [[1.0, -1.0], [1.0, 0.0], [1.0, 1.0]])
    with pytest.raises(ValueError, match="tiles_x"):
        tile_grid(0, 3)
    with pytest.raises(ValueError, match="x_range"):
        tile_grid(3, 3, (1.0, -1.0))


def test_scenario_names_and_factory():
    assert canonical_scenario("#1") == "power_grid"
    assert canonical_scenario(2) == "monitoring"
    assert canonical_scenario("infrastructure_monitoring") == "monitoring"
    with pytest.raises(ValueError, match="unknown scenario 'maze'; expected one of 'power_grid'"):
        canonical_scenario("maze")
    s = make_scenario("power_grid", switches=[[0, 0], [1, 1]], activation_radius=0.1)
    assert isinstance(s, PowerGridState) and s.positions.shape == (2, 2) and s.time_limit == 90.0
    m = make_scenario("monitoring", time_limit=None, tiles_x=3, tiles_y=2)
    assert isinstance(m, MonitoringState) and m.n_tiles == 6 and m.time_limit is None
    with pytest.raises(ValueError, match=r"infrastructure_monitoring.radius: unknown key; the keys of "
                       r"\[infrastructure_monitoring\] are tiles_x"):
        make_scenario("monitoring", radius=0.3)


def test_registry_builds_each_protocols_state_with_its_section_and_time_limit():
    assert set(SCENARIO_CLASSES) == {"power_grid", "infrastructure_monitoring"}
    for name, display in (("power_grid", PowerGridDisplay), ("infrastructure_monitoring", MonitoringDisplay)):
        cls = scenario_class(name)
        assert cls.state.info.name == name and cls.display is display and cls is scenario_class(cls.info.kind)
        protocol = load_protocol(name).with_time_limit(7.0)
        state = make_state(protocol)
        assert type(state) is cls.state and isinstance(protocol.task, cls.config)
        assert state.time_limit == 7.0 and isinstance(state.display(), display)
    grid = make_state(load_protocol("power_grid"))
    np.testing.assert_array_equal(grid.positions, [[2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0], [2.0, -2.0]])
    assert grid.radius == 0.3 and not grid.operator_may_end
    tiles = make_state(load_protocol("infrastructure_monitoring"))
    np.testing.assert_allclose(tiles.tile_centres[[0, 1, 10, 99]], [[-4.05, -4.05], [-3.15, -4.05], [-4.05, -3.15],
                                                                    [4.05, 4.05]])
    assert tiles.operator_may_end and not tiles.completed


def test_outcome_entries_per_scenario():
    s = pg()
    real_step(s, 1.0, (1.5, 1.0), (1.5, 2.0))
    assert s.outcome() == {"switches_activated": 1, "estimated_passes_without_activation": 0}
    m = mon()
    c = m.tile_centres
    m.step(1.0, c[0] - [0.1, 0.0], c[0] + [0.1, 0.0], c[5] - [0.1, 0.0], c[7] + [0.1, 0.0])
    assert m.outcome() == {"tiles_real": 1, "tiles_estimated": 3, "tile_difference": 2}


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="activation_radius"):
        PowerGridConfig(activation_radius=0.0)
    with pytest.raises(ValueError, match="order"):
        PowerGridConfig(order=(0, 1, 1, 3))
    with pytest.raises(ValueError, match="visit_radius"):
        MonitoringConfig(visit_radius=-1)
    with pytest.raises(ValueError, match="time_limit"):
        PowerGridState(time_limit=0.0)


# ------------------------------------------------------------------------------------------ scenario #1


def test_switch_activates_when_real_robot_passes_centre():
    s = pg()
    assert s.next_index == 0
    assert real_step(s, 0.1, (1.0, 1.5), (1.3, 1.5)) == []  # 0.2 m short of the centre
    ev = real_step(s, 0.2, (1.3, 1.5), (1.36, 1.5))  # within 0.15 m
    assert len(ev) == 1
    e = ev[0]
    assert (e.kind, e.index, e.by) == ("switch_activated", 0, "real")
    assert e.t == pytest.approx(0.2)  # closest point is the end of the segment
    assert (e.x, e.y) == pytest.approx((1.36, 1.5))
    assert s.activated.tolist() == [True, False, False, False]
    assert s.next_index == 1


def test_order_passing_a_later_switch_does_nothing():
    s = pg()
    # straight through switch 2 (index 2) and switch 1 (index 1) before switch 0: nothing
    assert real_step(s, 0.1, (-1.5, -2.0), (-1.5, -1.0)) == []
    assert real_step(s, 0.2, (-2.0, 1.5), (-1.0, 1.5)) == []
    assert s.activated.sum() == 0 and s.next_index == 0
    # now 0, then 2 (out of order: nothing), then 1
    assert [e.index for e in real_step(s, 0.3, (1.5, 1.0), (1.5, 2.0))] == [0]
    assert real_step(s, 0.4, (-1.5, -2.0), (-1.5, -1.0)) == []
    assert s.next_index == 1
    assert [e.index for e in real_step(s, 0.5, (-2.0, 1.5), (-1.0, 1.5))] == [1]
    assert s.next_index == 2


def test_custom_order():
    s = pg(order=(3, 2, 1, 0))
    assert s.next_index == 3
    assert real_step(s, 0.1, (1.5, 1.0), (1.5, 2.0)) == []  # switch 0 is last now
    assert [e.index for e in real_step(s, 0.2, (1.0, -1.5), (2.0, -1.5))] == [3]
    assert s.display().next_index == 2


def test_segment_crossing_between_samples_counts():
    s = pg()
    # both samples 0.5 m from the centre, the segment goes right through it
    ev = s.step(1.0, np.array([1.0, 1.5]), np.array([2.0, 1.5]), FAR, FAR)
    assert len(ev) == 1 and ev[0].index == 0
    assert (ev[0].x, ev[0].y) == pytest.approx((1.5, 1.5))


def test_event_time_interpolated_within_step():
    s = pg()
    real_step(s, 1.0, (0.0, 0.0), (0.0, 0.1))
    ev = real_step(s, 2.0, (1.0, 1.5), (2.0, 1.5))  # closest at the middle of the step
    assert ev[0].t == pytest.approx(1.5)


def test_estimated_robot_does_not_activate_and_is_counted():
    s = pg()
    far_real = np.array([0.0, 0.0])
    # estimated robot goes over switch 0 in three steps: one pass, no activation
    steps = [
        ((1.0, 1.5), (1.4, 1.5)),
        ((1.4, 1.5), (1.6, 1.5)),
        ((1.6, 1.5), (1.7, 1.5)),
        ((1.7, 1.5), (2.0, 1.5)),
    ]
    for k, (a, b) in enumerate(steps):
        assert s.step(0.1 * (k + 1), far_real, far_real, np.array(a), np.array(b)) == []
    assert s.activated.sum() == 0
    assert s.estimated_passes_without_activation == 1
    # a second pass
    s.step(0.5, far_real, far_real, np.array([1.5, 1.0]), np.array([1.5, 2.0]))
    s.step(0.6, far_real, far_real, np.array([1.5, 2.0]), np.array([1.5, 2.5]))
    assert s.estimated_passes_without_activation == 2
    assert s.summary()["estimated_passes_without_activation"] == 2
    assert s.summary()["switches_activated"] == 0


def test_estimated_pass_during_which_real_robot_activates_is_not_counted():
    s = pg()
    est_in = (np.array([1.4, 1.5]), np.array([1.5, 1.5]))
    s.step(0.1, np.zeros(2), np.zeros(2), *est_in)  # estimate enters the disc
    s.step(0.2, np.array([1.4, 1.4]), np.array([1.5, 1.5]), *est_in)  # real robot activates
    s.step(0.3, np.zeros(2), np.zeros(2), np.array([1.5, 1.5]), np.array([3.0, 3.0]))  # estimate leaves
    assert s.activated[0] and s.estimated_passes_without_activation == 0


def test_open_pass_closed_by_finish():
    s = pg()
    s.step(0.1, np.zeros(2), np.zeros(2), np.array([1.0, 1.5]), np.array([1.5, 1.5]))
    assert s.estimated_passes_without_activation == 0
    s.finish()
    assert s.estimated_passes_without_activation == 1


def test_done_when_fourth_switch_is_on_and_summary():
    s = pg()
    path = [((1.5, 1.0), (1.5, 2.0)), ((-1.0, 1.5), (-2.0, 1.5)), ((-1.5, -1.0), (-1.5, -2.0))]
    for k, (a, b) in enumerate(path):
        real_step(s, 10.0 * (k + 1), a, b)
        assert not s.done
    real_step(s, 45.0, (1.0, -1.5), (2.0, -1.5))
    assert s.done and s.completed and s.next_index is None
    d = s.display()
    assert d.next_position is None and d.activated.all()
    summ = s.summary()
    assert summ["switches_activated"] == 4
    assert summ["completion_time"] == pytest.approx(37.5)  # halfway between the steps at 30 s and 45 s
    assert summ["normalized_time"] == pytest.approx(37.5 / 90.0)


def test_power_grid_time_limit():
    s = pg()
    real_step(s, 89.0, (0, 0), (0, 0.1))
    assert not s.done
    real_step(s, 90.0, (0, 0.1), (0, 0.2))
    assert s.done and s.timed_out and not s.completed
    assert s.summary()["normalized_time"] == 1.0


def test_one_long_step_activates_consecutive_switches_in_order():
    s = PowerGridState(PowerGridConfig(switches=((0.0, 0.0), (1.0, 0.0), (0.5, 0.0))))
    # passes 0 then (0.5) then 1 — but the order is 0, 1, 2: 0 and 1 activate, 2 was passed before 1
    ev = real_step(s, 1.0, (-0.5, 0.0), (1.5, 0.0))
    assert [e.index for e in ev] == [0, 1]
    assert s.next_index == 2


def test_display_is_a_snapshot():
    s = pg()
    d0 = s.display()
    real_step(s, 0.1, (1.0, 1.5), (2.0, 1.5))
    assert not d0.activated.any() and d0.next_index == 0
    np.testing.assert_allclose(d0.next_position, SW[0])
    with pytest.raises(ValueError):
        d0.activated[0] = True


# ------------------------------------------------------------------------------------------ scenario #2


def mon(time_limit: float | None = 400.0, **kw) -> MonitoringState:
    return MonitoringState(MonitoringConfig(**kw), time_limit)


def test_tile_visited_by_segment_crossing_and_counted_once():
    m = mon()
    c = m.tile_centres
    j = 55
    a = c[j] + np.array([-0.24, 0.0])
    b = c[j] + np.array([0.24, 0.0])  # both ends 0.24 m away; the segment goes through the centre
    ev = m.step(1.0, a, b, FAR, FAR)
    assert [e.index for e in ev] == [j]
    assert ev[0].by == "real" and ev[0].kind == "tile_visited"
    # again: no new event, still one tile
    assert m.step(2.0, b, a, FAR, FAR) == []
    s = m.summary()
    assert s["tiles_real"] == 1 and s["tiles_estimated"] == 0 and s["tile_difference"] == -1


def test_real_and_estimated_visit_sets_are_separate():
    m = mon()
    c = m.tile_centres
    real_seg = (c[0] + [-0.1, 0.0], c[0] + [0.1, 0.0])
    est_seg = (c[99] + [-0.1, 0.0], c[99] + [0.1, 0.0])
    ev = m.step(1.0, *real_seg, *est_seg)
    assert {(e.index, e.by) for e in ev} == {(0, "real"), (99, "estimated")}
    assert m.visited_real.tolist().count(True) == 1 and m.visited_real[0]
    assert m.visited_estimated[99] and not m.visited_estimated[0]
    d = m.display()
    assert d.visited[99] and not d.visited[0]  # the participant sees only the estimated visits
    # the estimated robot now goes over tile 0: it becomes visited for the estimate too, once
    ev = m.step(2.0, FAR, FAR, *real_seg)
    assert [(e.index, e.by) for e in ev] == [(0, "estimated")]
    s = m.summary()
    assert (s["tiles_real"], s["tiles_estimated"], s["tile_difference"]) == (1, 2, 1)
    assert s["tiles_both"] == 1 and s["tiles_estimated_only"] == 1 and s["tiles_real_only"] == 0


def test_visit_radius_boundary_and_several_tiles_in_one_step_in_order():
    m = mon()
    c = m.tile_centres
    # along the row y = -2.25 at 0.19 m offset: all 10 tiles of the row, in order of passing
    y = c[0, 1] + 0.19
    ev = m.step(1.0, np.array([2.5, y]), np.array([-2.5, y]), FAR, FAR)
    assert [e.index for e in ev] == list(range(9, -1, -1))
    ts = [e.t for e in ev]
    assert ts == sorted(ts)
    m2 = mon()
    y = c[0, 1] + 0.21  # outside the 0.2 m radius
    assert m2.step(1.0, np.array([2.5, y]), np.array([-2.5, y]), FAR, FAR) == []


def test_monitoring_ends_by_participant_or_time_limit():
    m = mon()
    assert not m.done
    m.step(10.0, FAR, FAR, FAR, FAR)
    m.end(12.5)
    assert m.done and m.summary()["ended_by"] == "participant"
    assert m.summary()["completion_time"] == 12.5
    assert m.step(13.0, *(m.tile_centres[[0, 0]]), *(m.tile_centres[[0, 0]])) == []  # ended: ignored
    m2 = mon(time_limit=5.0)
    m2.step(4.9, FAR, FAR, FAR, FAR)
    assert not m2.done
    m2.step(5.0, FAR, FAR, FAR, FAR)
    assert m2.done and m2.ended_by == "time_limit"
    assert m2.summary()["normalized_time"] == pytest.approx(1.0)


def test_explicit_tile_centres():
    m = mon(tile_centres=((0.0, 0.0), (1.0, 0.0)))
    assert m.n_tiles == 2
    ev = m.step(0.1, np.array([-0.1, 0.0]), np.array([1.1, 0.0]), FAR, FAR)
    assert [e.index for e in ev] == [0, 1]


def _visits_by_definition(m: MonitoringState, p0, p1, visited):
    """The tiles a step segment visits, by segment_point_distance over all tiles: (index, tau) in pass order."""
    dist, tau = segment_point_distance(p0, p1, m.tile_centres)
    new = np.flatnonzero((dist <= m.radius) & ~visited)
    return [(int(j), float(tau[j])) for j in new[np.argsort(tau[new], kind="stable")]]


def test_monitoring_steps_follow_the_segment_distance_rule_exactly():
    rng = np.random.default_rng(3)
    m = mon()
    real, est = rng.uniform(-2.5, 2.5, 2), rng.uniform(-2.5, 2.5, 2)
    t = 0.0
    for k in range(400):
        t_new = t + 0.05
        real_new, est_new = real + rng.normal(0, 0.15, 2), est + rng.normal(0, 0.15, 2)
        if k % 50 == 0:
            real_new = real.copy()  # a zero-length segment now and then
        expect = [("real", j, tau, real) for j, tau in _visits_by_definition(m, real, real_new, m.visited_real)]
        expect += [("estimated", j, tau, est) for j, tau in _visits_by_definition(m, est, est_new, m.visited_estimated)]
        # poses as the loop gives them (x, y, θ)
        ev = m.step(t_new, np.r_[real, 0.3], np.r_[real_new, 0.4], np.r_[est, 0.1], np.r_[est_new, 0.2])
        assert [(e.by, e.index) for e in ev] == [(by, j) for by, j, _, _ in expect]
        for e, (_, _, tau, p0) in zip(ev, expect, strict=True):
            p1 = real_new if e.by == "real" else est_new
            t0 = t if k else t_new  # the first step has no previous time: its events are at its time
            assert (e.t, e.x, e.y) == (t0 + tau * (t_new - t0), p0[0] + tau * (p1[0] - p0[0]),
                                       p0[1] + tau * (p1[1] - p0[1]))
        real, est, t = real_new, est_new, t_new
    assert 0 < m.visited_real.sum() < 100 and 0 < m.visited_estimated.sum() < 100


def test_positions_may_be_poses_tuples_or_lists():
    a, b = mon(), mon()
    c = a.tile_centres[12]
    ev_a = a.step(1.0, np.r_[c - 0.1, 0.5], np.r_[c + 0.1, 0.5], FAR, FAR)
    ev_b = b.step(1.0, tuple(c - 0.1), list(c + 0.1), (10.0, 10.0), [10.0, 10.0, 0.0])
    assert ev_a == ev_b and [e.index for e in ev_a] == [12]
    with pytest.raises(ValueError, match="at least"):
        b.step(2.0, [1.0], [1.0, 2.0], FAR, FAR)


def test_monitoring_display_is_a_snapshot_until_a_tile_is_shown_visited():
    m = mon()
    d0 = m.display()
    assert m.display() is d0  # nothing changed: the same (read-only) display
    c = m.tile_centres[7]
    m.step(1.0, FAR, FAR, c - 0.1, c + 0.1)
    d1 = m.display()
    assert not d0.visited.any() and d1.visited[7] and d1.visited.sum() == 1
    m.step(2.0, c - 0.1, c + 0.1, FAR, FAR)  # the real robot's visit is not shown
    assert m.display() is d1
    with pytest.raises(ValueError):
        d1.visited[0] = True
    m.reset()
    assert not m.display().visited.any()
