"""The log contract: verbatim Foxglove schemas, payload builders, validation, deterministic JSON."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from experiment.log import format as lf

# SHA-256 of the verbatim published schema files (see experiment/schemas/README.md).
PINNED = {
    "foxglove.PoseInFrame": "9d74aeca46361e91f416f7acf145791d63c197e642518c797c838c5581895a5c",
    "foxglove.SceneUpdate": "43544a255faf0dcaea4ab7698fa2bec309c35e939218b5d7da1d42a673e6c185",
    "foxglove.Log": "ae14c52865815d12967293ae1c795177a6dbe85915040a2c61471d3f46a00655",
}


def test_foxglove_schema_files_are_the_pinned_verbatim_texts():
    for name, sha in PINNED.items():
        text = lf.FOXGLOVE_SCHEMA_TEXT[name]
        assert hashlib.sha256(text).hexdigest() == sha, name
        assert json.loads(text)["title"] == name
        assert lf.schema_bytes(name) == text


def test_foxglove_schema_field_names():
    pif = lf.FOXGLOVE_SCHEMAS["foxglove.PoseInFrame"]
    assert pif["required"] == ["timestamp", "frame_id", "pose"]
    assert list(pif["properties"]["pose"]["properties"]) == ["position", "orientation"]
    assert list(pif["properties"]["pose"]["properties"]["orientation"]["properties"]) == list("xyzw")
    log = lf.FOXGLOVE_SCHEMAS["foxglove.Log"]
    assert [a["const"] for a in log["properties"]["level"]["oneOf"]] == [0, 1, 2, 3, 4, 5]
    assert set(log["properties"]) == {"timestamp", "level", "message", "name", "file", "line"}
    entity = lf.FOXGLOVE_SCHEMAS["foxglove.SceneUpdate"]["properties"]["entities"]["items"]
    for prim in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        assert prim in entity["required"]


def test_every_channel_has_a_schema_with_a_name_and_described_fields():
    assert set(lf.CHANNELS) == {
        "/truth/pose",
        "/estimate/pose",
        "/estimate/covariance",
        "/operator/command",
        "/controller/state",
        "/path",
        "/scene",
        "/events",
        "/task/events",
        "/trial/outcome",
        "/live/timing",
        "/controller/diagnostics",
    }
    for _topic, (name, schema) in lf.CHANNELS.items():
        assert lf.SCHEMAS[name] is schema
        if name.startswith("navstudy."):
            assert schema["title"] == name
            for field, sub in schema["properties"].items():
                assert sub.get("description"), (name, field)
            json.loads(lf.schema_bytes(name))


def test_pose_in_frame_and_quaternion():
    p = lf.pose_in_frame(3_250_000_001, 1.5, -2.0, math.pi / 2)
    assert p["timestamp"] == {"sec": 3, "nsec": 250_000_001}
    assert p["frame_id"] == "world"
    q = p["pose"]["orientation"]
    assert q["x"] == 0.0 and q["y"] == 0.0
    assert q["z"] == pytest.approx(math.sqrt(0.5)) and q["w"] == pytest.approx(math.sqrt(0.5))
    # yaw back from the quaternion
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.pi / 2)
    assert lf.problems("/truth/pose", p) == []
    with pytest.raises(ValueError):
        lf.pose_in_frame(-1, 0, 0, 0)


def test_log_message_levels():
    m = lf.log_message(5, "warning", "switch 2 activated by the real robot", "trial")
    assert m["level"] == 3
    assert list(m) == ["timestamp", "level", "message", "name", "file", "line"]
    lf.validate("/events", m)
    assert lf.log_message(0, 5, "x", "y")["level"] == 5
    with pytest.raises(ValueError, match="unknown log level"):
        lf.log_message(0, "LOUD", "x", "y")
    with pytest.raises(ValueError):
        lf.log_message(0, 9, "x", "y")


def _full_scene(t):
    c = lf.color(0.1, 0.2, 0.3)
    return lf.scene_update(
        t,
        lf.scene_entity(t, "markers", cylinders=[lf.cylinder(0, 2, 0.1, 0.3, c)], texts=[lf.text(0, 2, "M1", c)]),
        lf.scene_entity(t, "tiles", cubes=[lf.cube(0.5 * i, 0, (0.4, 0.4, 0.01), c) for i in range(5)]),
        lf.scene_entity(t, "path", lines=[lf.line([(0, 0), (1, 0), (1, 1)], c, closed=True)]),
        lf.scene_entity(t, "robots", arrows=[lf.arrow(0, 0, 0.3, 0.3, c)], spheres=[lf.sphere(1, 1, 0.1, c)]),
        lf.scene_entity(t, "tmp", lifetime_ns=1_500_000_000, metadata={"k": "v"}),
        deletions=[lf.scene_deletion(t, "old"), lf.scene_deletion(t)],
    )


def test_scene_update_fits_the_real_schema():
    s = _full_scene(2_000_000_000)
    assert lf.problems("/scene", s) == []
    lf.validate("/scene", s)
    ent = s["entities"][4]
    assert ent["lifetime"] == {"sec": 1, "nsec": 500_000_000}
    assert s["deletions"][1]["type"] == 1 and s["deletions"][0]["type"] == 0


def test_validation_catches_malformed_messages():
    pose = lf.pose_in_frame(0, 1, 2, 0)
    del pose["pose"]["orientation"]["w"]
    assert lf.problems("/truth/pose", pose) == ["$.pose.orientation: 'w' is a required property"]
    ent = lf.scene_entity(0, "e")
    del ent["models"]
    assert lf.problems("/scene", lf.scene_update(0, ent)) == ["$.entities[0]: 'models' is a required property"]
    with pytest.raises(lf.PayloadError) as e:
        lf.validate("/estimate/covariance", {"P": [0.0] * 8, "lambda_min_info": float("nan")})
    assert str(e.value) == (
        "/estimate/covariance (navstudy.Covariance): $.P: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] is too short; "
        "$.lambda_min_info: nan is not a finite number"
    )
    with pytest.raises(lf.PayloadError, match=r"\$\.kind: 'teleported' is not one of \['switch_activated'"):
        lf.validate("/task/events", lf.task_event("teleported"))
    with pytest.raises(lf.PayloadError, match=r"\$: Additional properties are not allowed \('extra' was unexpected\)"):
        lf.validate("/operator/command", {**lf.operator_command([0, 0], "kbd"), "extra": 1})
    with pytest.raises(lf.PayloadError, match=r"\$\.ended: 1 is not of type 'boolean'"):
        lf.validate("/operator/command", {**lf.operator_command([0, 0], "kbd"), "ended": 1})
    # as the payloads are built in Python: an integer is an int, an array may be a tuple, bool is no number
    assert lf.problems("/task/events", {**lf.task_event("tile_visited"), "index": 1.0}) == [
        "$.index: 1.0 is not of type 'integer'"
    ]
    assert lf.problems("/operator/command", {**lf.operator_command([0, 0], "kbd"), "u_h": (0.5, 1)}) == []
    assert lf.problems("/estimate/covariance", {"P": [0.0] * 9, "lambda_min_info": True}) == [
        "$.lambda_min_info: True is not of type 'number'"
    ]
    # Foxglove's enums are oneOf consts: True is not the level 1, and the six fields are required
    log = lf.log_message(0, 1, "m", "n")
    assert lf.problems("/events", {**log, "level": True}) == [
        "$.level: True is not valid under any of the given schemas"
    ]
    assert lf.problems("/events", {k: v for k, v in log.items() if k != "line"}) == ["$: 'line' is a required property"]
    assert lf.problems("/events", {**log, "timestamp": {"sec": 1, "nsec": 10**9}}) == [
        "$.timestamp.nsec: 1000000000 is greater than the maximum of 999999999"
    ]
    with pytest.raises(lf.PayloadError, match="unknown topic"):
        lf.validate("/nope", {})
    # TrialOutcome allows additional properties
    outcome = {
        "completed": True,
        "completion_time_s": 80.0,
        "time_limit_s": 90.0,
        "completion_time_normalized": 80 / 90,
        "lambda_min_info_mean": 2.0,
        "switches_activated": 4,
        "tiles_real": 0,
        "tiles_estimated": 0,
        "tile_difference": 0,
        "estimation_error_mean_m": 0.1,
        "path_length_m": 30.0,
        "operator_effort": 3.0,
        "ended_by": "completed",
        "anything_else": [1, 2],
    }
    lf.validate("/trial/outcome", outcome)


def test_navstudy_builders_validate_and_accept_numpy():
    P = np.diag([0.1, 0.2, 0.3])
    lf.validate("/estimate/covariance", lf.covariance(P, 1 / 0.3))
    assert lf.covariance(P, 1.0)["P"] == [0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.3]
    lf.validate("/operator/command", lf.operator_command(np.array([0.1, -0.2]), "omega6", np.zeros(2), True))
    lf.validate(
        "/controller/state",
        lf.controller_state(
            s=1.0,
            usr=np.ones(2),
            usr_desired=[0, 1],
            feedback=(0.0, 0.0),
            feedback_mode="none",
            schatten_norm=2.5,
            v=np.float64(0.3),
            omega=np.float32(0.1),
            loop_length=10.0,
        ),
    )
    lf.validate("/path", lf.path(np.zeros((8, 2)), [(1, 2), (3, 4)]))
    lf.validate("/task/events", lf.task_event("tile_visited", 17, "estimated", 0.5, 1.5))


def test_encode_is_deterministic_and_exact():
    floats = [0.1, 1 / 3, 1e-300, 5e-324, 2.0**0.5, -0.0, 1.7976931348623157e308, 123456789.123456789]
    payload = {"b": floats, "a": {"z": 1, "y": np.float64(0.1)}, "n": np.arange(3), "t": (1.5, 2.5)}
    data = lf.encode(payload)
    assert data == lf.encode(payload)
    assert data.startswith(b'{"b":[')  # key order kept, no spaces
    back = lf.decode(data)
    assert back["b"] == floats and all(
        math.copysign(1, a) == math.copysign(1, b) for a, b in zip(back["b"], floats, strict=True)
    )
    assert back["n"] == [0, 1, 2] and back["t"] == [1.5, 2.5]
    with pytest.raises(ValueError):
        lf.encode({"x": float("nan")})
    with pytest.raises(ValueError):
        lf.encode({"x": float("inf")})


def test_trial_metadata():
    md = lf.trial_metadata(
        pseudonym="P07",
        scenario="power_grid",
        condition="CG-H",
        seed=42,
        attempt=2,
        operator="omega6",
        protocol_toml="[scenario]\nlimit = 90\n",
        software_version="0.1.0",
        time_limit_s=90,
        wall_clock_start="2024-05-01T09:30:00.000000Z",
    )
    assert list(md) == list(lf.METADATA_KEYS)
    assert md["seed"] == "42" and md["attempt"] == "2" and md["time_limit_s"] == "90.0"
    assert md["protocol_sha256"] == hashlib.sha256(b"[scenario]\nlimit = 90\n").hexdigest()
    assert md["counterfactual_of"] == "" and md["format_version"] == lf.FORMAT_VERSION
    assert lf.metadata_problems(md) == []
    assert lf.metadata_problems({"pseudonym": "P1"})[0].startswith("missing keys: scenario")
    auto = lf.trial_metadata(
        **{
            **{k: md[k] for k in ("pseudonym", "scenario", "condition", "operator")},
            "seed": 1,
            "attempt": 1,
            "protocol_toml": "",
            "software_version": "x",
            "time_limit_s": 1.0,
        }
    )
    assert auto["wall_clock_start"].endswith("Z") and "T" in auto["wall_clock_start"]
