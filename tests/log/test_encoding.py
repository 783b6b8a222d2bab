"""The payload encoder (orjson, with the standard library's json for what orjson does not write the same way)
decodes to exactly what the standard library's encoder — the one every earlier log was written with — gives:
the same types, the same float bits (-0.0 is not 0.0, 1 is not 1.0), and NaN / infinity refused with a clear
message. The payload builders' fast paths for float64 arrays give the same values as their plain loops."""

from __future__ import annotations

import enum
import json
import math
from collections import OrderedDict
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.log import format as lf
from experiment.log.writer import TrialWriter


def reference(payload) -> bytes:
    """The encoder before orjson: json.dumps, compact, no NaN, numpy through .tolist()."""

    def default(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not JSON serialisable")

    return json.dumps(payload, separators=(",", ":"), allow_nan=False, default=default).encode("utf-8")


def same(a, b) -> bool:
    """Equal as replay --verify compares: same types, floats bit for bit, same key order."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return a.hex() == b.hex()
    return a == b


def _read(decode, data: bytes):
    try:
        return decode(data)
    except ValueError as e:  # orjson cannot read a lone surrogate, whoever wrote it
        return type(e)


def assert_decodes_as_before(payload) -> None:
    data = lf.encode(payload)
    ref = reference(payload)
    for decode in (json.loads, lf.decode):  # lf.decode (orjson) reads an integer beyond 64 bits as a float
        assert same(_read(decode, data), _read(decode, ref)), (payload, data, ref)


class Odd(float):
    def __repr__(self) -> str:
        return "odd"


class Level(enum.IntEnum):
    INFO = 2


TRICKY = {
    "floats": [-0.0, 0.0, 1e-320, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1 / 3, 1e16,
               1e22, 1e-7, 123456789.123456789, 1.0, -1.0, 2.0**53, 2.0**53 + 2, 100.0],
    "ints": [0, -1, 2**53 + 1, 2**63 - 1, 2**63, 2**64 - 1, -(2**63)],
    "numpy scalars": [np.float64(-0.0), np.float64(1e-320), np.int64(-5), np.uint64(2**64 - 1), np.float32(0.1),
                      np.float16(0.1), np.bool_(True), np.int8(-3), np.str_("é")],
    "numpy arrays": [np.array([[1.5, -0.0], [2.0, 3.0]]), np.array([1, 2], dtype=np.int32),
                     np.array([0.1], dtype=np.float32), np.zeros(0), np.arange(3)],
    "nested": [[[1.0, (2, 3.5)]], (), [[]], {"a": {"b": [{"c": -0.0}]}}],
    "others": [True, False, None, Level.INFO, "", "é ☃ \u2028 \x00 \"quoted\" \\ 🦊", "null", "NaN"],
}


@pytest.mark.parametrize("key", list(TRICKY))
def test_tricky_values_decode_as_with_the_standard_library(key):
    assert_decodes_as_before({key: TRICKY[key]})
    for value in TRICKY[key]:
        assert_decodes_as_before({"v": value})


@pytest.mark.parametrize("payload", [
    {"big": 2**64}, {"big": -(2**63) - 1}, {"big": [10**30, 1.5]},  # beyond orjson's 64-bit integers
    {3: "a", 2.5: "b", True: "c", None: "d"},  # keys json.dumps turns into strings
    {"sub": Odd(0.25)}, {"sub": [Odd(-0.0)]},  # a float subclass: json writes float.__repr__
    {"lone": "\ud800"},  # a lone surrogate: json escapes it, orjson refuses it
    {"deep": [[[[[[[[[[1.0]]]]]]]]]] * 3},
], ids=["2**64", "-2**63-1", "10**30", "non-str keys", "float subclass", "float subclass -0.0", "surrogate", "deep"])
def test_what_orjson_refuses_is_written_by_the_standard_library(payload):
    assert_decodes_as_before(payload)


def test_nesting_beyond_orjson_limit():
    deep: list = [0.5]
    for _ in range(300):  # orjson stops at 254 levels
        deep = [deep]
    assert_decodes_as_before({"deep": deep})


def test_key_order_and_compact_form():
    data = lf.encode({"b": 1, "a": [1.5, -0.0], "c": {"z": None, "y": True}})
    assert data == b'{"b":1,"a":[1.5,-0.0],"c":{"z":null,"y":true}}'
    assert lf.encode(OrderedDict(b=1, a=2)) == b'{"b":1,"a":2}'


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), np.float64("nan"), [1.0, float("inf")],
                                 np.array([0.0, np.nan]), {"deep": [{"x": float("nan")}]}, np.float32("inf")])
def test_non_finite_numbers_are_refused(bad):
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        lf.encode({"x": bad})
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        reference({"x": bad})


@dataclass
class Point:
    x: float


@pytest.mark.parametrize("bad", [object(), {1, 2}, Point(1.0), datetime(2024, 5, 1, tzinfo=UTC), b"bytes"],
                         ids=["object", "set", "dataclass", "datetime", "bytes"])
def test_what_json_cannot_hold_is_refused_as_before(bad):
    with pytest.raises(TypeError) as ours:
        lf.encode({"x": bad})
    with pytest.raises(TypeError) as before:
        reference({"x": bad})
    assert str(ours.value) == str(before.value)


def test_the_writer_refuses_a_non_finite_number_naming_topic_and_time(tmp_path):
    md = lf.trial_metadata(pseudonym="P1", scenario="power_grid", condition="N", seed=1, attempt=1, operator="x",
                           protocol_toml="a = 1\n", software_version="0", time_limit_s=90.0)
    with TrialWriter(tmp_path / "t.mcap", md) as w:
        with pytest.raises(ValueError) as e:
            w.write("/estimate/covariance", 200, lf.covariance(np.full((3, 3), np.nan), 1.0))
        assert str(e.value).startswith("/estimate/covariance at t=200 ns: payload is not JSON-serialisable: "
                                       "Out of range float values are not JSON compliant")
        assert w.messages_written == 0


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False, allow_infinity=False) | st.floats(width=32)
    .filter(math.isfinite).map(np.float32) | st.integers(min_value=-(2**70), max_value=2**70) | st.text(),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner, max_size=5),
    max_leaves=30,
)


@settings(max_examples=300, deadline=None)
@given(JSON_VALUES)
def test_any_payload_decodes_as_with_the_standard_library(value):
    assert_decodes_as_before({"v": value})


@settings(max_examples=500, deadline=None)
@given(st.integers(min_value=0, max_value=2**64 - 1))
def test_every_float64_bit_pattern_round_trips(bits):
    x = float(np.uint64(bits).view(np.float64))
    if math.isfinite(x):
        assert_decodes_as_before({"x": x, "a": np.array([x])})
        assert lf.decode(lf.encode({"x": x}))["x"].hex() == x.hex()


# -- the builders' fast paths ------------------------------------------------------------------------


VECTORS = [np.array([0.1, -0.0]), np.array([1, 2]), np.array([0.1, 0.2], dtype=np.float32), [0.5, -0.0], (1, 2),
           np.array([[1.0, 2.0]])[0], np.array([3.0, 1e-320, 4.0])[::2], np.array([True, False])]


@pytest.mark.parametrize("v", VECTORS, ids=range(len(VECTORS)))
def test_vector_builders_give_the_floats_of_a_plain_loop(v):
    plain = [float(a) for a in v]
    assert same(lf.operator_command(v, "d", v)["u_h"], plain)
    state = lf.controller_state(s=0.0, usr=v, usr_desired=v, feedback=v, feedback_mode="none", schatten_norm=1.0,
                                v=0.0, omega=0.0, loop_length=1.0)
    assert same(state["usr"], plain) and same(state["feedback"], plain)


POINTS = [np.array([[0.1, -0.0], [1e-320, 2.0]]), np.arange(6).reshape(3, 2), np.ones((2, 3)),
          np.array([[0.1, 0.2]], dtype=np.float32), [(0.5, 1.5), [2, 3]], np.asfortranarray(np.eye(2)),
          np.zeros((0, 2))]


@pytest.mark.parametrize("pts", POINTS, ids=range(len(POINTS)))
def test_point_builders_give_the_floats_of_a_plain_loop(pts):
    plain = [[float(p[0]), float(p[1])] for p in pts]
    assert same(lf.path(pts, pts), {"control_points": plain, "samples": plain})
    rounded = [{"x": round(float(p[0]), 4), "y": round(float(p[1]), 4), "z": 0.0} for p in pts]
    assert same(lf.line(pts, lf.color(0, 0, 1))["points"], rounded)


@pytest.mark.parametrize("P", [np.arange(9.0).reshape(3, 3) * -0.1, np.eye(3, dtype=np.float32), np.eye(3, dtype=int),
                               np.arange(9.0), [[1, 2, 3], [4, 5, 6], [7, 8, 9.5]], np.arange(9.0).reshape(3, 3).T])
def test_covariance_gives_the_floats_of_a_plain_loop(P):
    plain = [float(a) for a in np.asarray(P, dtype=object).reshape(-1)]
    assert same(lf.covariance(P, 1.0)["P"], plain)


@pytest.mark.parametrize("theta", [0.0, -0.0, 1e-9, 0.3, -2.5, math.pi, 7.0, np.float64(1.25)])
def test_scene_orientation_is_the_rounded_yaw_quaternion(theta):
    pose = lf.arrow(1.23456789, -0.00001, theta, 0.3, lf.color(0, 0, 1))["pose"]
    q = lf.yaw_quaternion(theta) if theta else {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert same(pose["orientation"], {k: round(v, 6) for k, v in q.items()})
    assert same(pose["position"], {"x": 1.2346, "y": -0.0, "z": 0.0})


ROUNDING_EDGES = [0.03125, -0.03125, 0.00005, -0.00005, 0.00015, 2.5e-5, 1.23455, 1.23465, 0.12345, 9.99995, -0.0, 0.0,
                  5e-324, 1e-320, 1e300, -1e300, 2.0**52 / 1e4, 4503599627370.5, 1.7976931348623157e308,
                  float("inf"), -float("inf")]


@pytest.mark.parametrize("decimals", [0, 1, 4, 6])
def test_round_array_is_round_bit_for_bit_at_ties_and_extremes(decimals):
    rng = np.random.default_rng(decimals)
    ties = (rng.integers(-10**6, 10**6, 5000) * 2 + 1) / (2 * 10.0**decimals)  # k + 1/2 in units of 10**-decimals
    values = np.concatenate([ROUNDING_EDGES, ties, rng.normal(size=5000) * 10.0 ** rng.integers(-9, 9, 5000)])
    got = lf.round_array(values, decimals).tolist()
    assert [g.hex() for g in got] == [round(v, decimals).hex() for v in values.tolist()]
    assert math.isnan(lf.round_array(np.array([np.nan]), decimals)[0])
    grid = values.reshape(-1, 1)[: 2 * (values.size // 2)].reshape(-1, 2)  # any shape
    assert lf.round_array(grid, decimals).tolist() == [[round(x, decimals) for x in row] for row in grid.tolist()]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=20),
       st.integers(min_value=0, max_value=8))
def test_round_array_is_round(values, decimals):
    got = lf.round_array(np.array(values), decimals).tolist()
    assert [g.hex() for g in got] == [round(v, decimals).hex() for v in values]


def test_round_array_refuses_inexact_scales():
    with pytest.raises(ValueError, match="decimals must be 0..22"):
        lf.round_array(np.zeros(2), 23)
