"""Handle → u_h (eq. 10) and force → handle: the mapping's properties and the [device] keys' checks."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from experiment.devices.mapping import (
    DeviceConfig,
    axis_matrix,
    clamp_force,
    device_config,
    force_to_device,
    handle_to_rate,
    ramp,
)

CFG = DeviceConfig()


def test_pushing_the_handle_away_moves_the_point_up_the_screen_and_right_moves_it_right():
    # the SDK's frame: x towards the participant, y to their right
    away = handle_to_rate((-0.03, 0.0, 0.0), CFG)
    right = handle_to_rate((0.0, 0.03, 0.0), CFG)
    assert away[0] == 0.0 and away[1] > 0.0
    assert right[0] > 0.0 and right[1] == 0.0
    assert np.allclose(handle_to_rate((0.0, 0.0, 0.05), CFG), 0.0)  # up/down does nothing


def test_dead_band_gain_and_saturation():
    db, g = CFG.dead_band_m, CFG.gain_per_s
    assert np.all(handle_to_rate((0.0, db * 0.999, 0.0), CFG) == 0.0)
    for r in (0.01, 0.02, 0.05):
        assert np.hypot(*handle_to_rate((0.0, r, 0.0), CFG)) == pytest.approx(min(g * (r - db), CFG.max_rate_m_s))
    # continuous at the edge of the band, and the full half-workspace reaches about the top rate
    assert np.hypot(*handle_to_rate((0.0, db + 1e-9, 0.0), CFG)) < 1e-7
    assert np.hypot(*handle_to_rate((0.0, 0.08, 0.0), CFG)) == pytest.approx(0.45, abs=0.06)


def test_the_rate_points_along_the_displacement_and_the_centre_is_the_zero():
    cfg = DeviceConfig(centre_m=(0.01, -0.02, 0.0))
    assert np.all(handle_to_rate((0.01, -0.02, 0.0), cfg) == 0.0)
    rng = np.random.default_rng(1)
    A = axis_matrix(cfg.axes)
    for _ in range(50):
        p = rng.uniform(-0.08, 0.08, 3)
        u = handle_to_rate(p, cfg)
        d = A @ (p - np.asarray(cfg.centre_m))
        if np.hypot(*d) > cfg.dead_band_m:
            assert u[0] * d[1] - u[1] * d[0] == pytest.approx(0.0, abs=1e-12) and u @ d > 0


def test_the_force_goes_back_through_the_same_axes():
    """f_device = Aᵀ f: the power f · u is the same in both frames (a force along a rate pushes the handle
    the way that produces that rate)."""
    rng = np.random.default_rng(2)
    A = axis_matrix(CFG.axes)
    for _ in range(20):
        f = rng.normal(size=2)
        d = rng.normal(size=3)
        assert np.dot(force_to_device(f, CFG), d) == pytest.approx(f @ (A @ d))
    assert force_to_device((0.0, 1.0), CFG) == (-1.0, 0.0, 0.0)  # up the screen: away from the participant


def test_clamp_never_exceeds_the_limit_and_a_non_finite_force_is_zero():
    rng = np.random.default_rng(3)
    for _ in range(200):
        f = tuple(rng.normal(scale=20, size=3))
        c = clamp_force(f, 6.0)
        assert math.sqrt(sum(x * x for x in c)) <= 6.0 + 1e-12
        if math.sqrt(sum(x * x for x in f)) <= 6.0:
            assert c == f
    assert clamp_force((math.nan, 1.0, 0.0), 6.0) == (0.0, 0.0, 0.0)
    assert clamp_force((math.inf, 0.0, 0.0), 6.0) == (0.0, 0.0, 0.0)


def test_ramp_is_smooth_and_monotone_from_zero_to_one():
    xs = np.linspace(-0.5, 1.5, 401)
    ys = [ramp(x) for x in xs]
    assert ys[0] == 0.0 and ys[-1] == 1.0 and all(b >= a for a, b in zip(ys, ys[1:], strict=False))
    assert ramp(1e-4) < 1e-6 and 1 - ramp(1 - 1e-4) < 1e-6  # starts and ends with zero slope


@pytest.mark.parametrize(("key", "value", "says"), [
    ("axes", ["+x", "-x"], "two different device axes"),
    ("axes", ["+y", "up"], "one of +x"),
    ("stall_timeout_ms", 150.0, "less than or equal to 90"),
    ("force_limit_n", 20.0, "less than or equal to 12"),
    ("dead_band_m", -0.01, "greater than or equal to 0"),
    ("gain", 2.0, "Extra inputs are not permitted"),
])
def test_bad_device_keys_are_refused_naming_the_key(key, value, says):
    with pytest.raises(ValidationError) as info:
        DeviceConfig.model_validate({key: value})
    assert key in str(info.value) and says in str(info.value)


def test_device_config_of_a_protocol_without_the_section_is_the_default():
    class P:
        pass

    assert device_config(P()) == DeviceConfig()

    class Q:
        device = {"gain_per_s": 3.0}

    assert device_config(Q()).gain_per_s == 3.0
