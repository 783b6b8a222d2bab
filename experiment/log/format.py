"""The navstudy trial-log contract: topics, schemas, metadata keys and payload builders (pure data).

Every trial writes one MCAP file (written by ``experiment.log.writer``, read by ``experiment.log.reader``).
Its messages are JSON (``message_encoding = "json"``) and every channel has a JSON schema (``schema_encoding =
"jsonschema"``). Where a Foxglove well-known type fits, the channel uses it under its exact name with
its exact published JSON schema (the verbatim files in ``experiment/log/schemas/``), so the Foxglove app
shows a trial with no set-up; the navstudy-specific types are defined here (``navstudy.*``).

Time: ``log_time`` = ``publish_time`` = simulated nanoseconds since the trial started. Foxglove
``timestamp`` fields carry the same simulated time ({sec, nsec} from trial start), never wall-clock
time; the wall-clock start of the trial is in the ``navstudy.trial`` metadata record.

Frames and units: SI throughout. Positions in metres in the ``world`` frame (z = 0 plane), headings
in radians (counter-clockwise from +x), velocities in m/s and rad/s, forces in newtons.

Topics (``CHANNELS``):

=======================  ==========================  ===========================================
topic                    schema                      rate
=======================  ==========================  ===========================================
/truth/pose              foxglove.PoseInFrame        every control step (the real robot)
/estimate/pose           foxglove.PoseInFrame        every control step (the EKF estimate)
/estimate/covariance     navstudy.Covariance         every control step
/operator/command        navstudy.OperatorCommand    every control step (what replay feeds back)
/controller/state        navstudy.ControllerState    every control step
/path                    navstudy.Path               lower rate: 1 Hz recommended (see Size)
/scene                   foxglove.SceneUpdate        lower rate: markers and tiles 1 Hz, the path
                                                     strip, both robots and the arrow 2-5 Hz
/events                  foxglove.Log                on task events (human-readable)
/task/events             navstudy.TaskEvent          on task events (machine-readable)
/trial/outcome           navstudy.TrialOutcome       once, at the end of the trial
=======================  ==========================  ===========================================

Size (measured by ``tests/test_recording.py::test_bytes_per_minute``, zstd — level 1, the writer's default,
is as small as level 3 on these chunks — chunks flushed every simulated second, full-precision floats with
noise): the five
per-step topics at 50 Hz alone take about 1.2 MB per minute (about 30 varying float64 per step, which cost
~8 bytes each even as compressed JSON digits, plus 16 bytes of MCAP message index per message).
Adding /path (12 control points, 60 samples) and the full /scene (4 markers, 100 tiles, path strip,
robots, arrow) both at 5 Hz gives about 1.9 MB/min, over the 1.5 MB/min budget. With /path at 1 Hz,
the static scene entities (markers, tiles) at 1 Hz and the moving ones at 2 Hz it is about
1.4 MB/min. Every SceneUpdate replaces entities by id and keeps the others, so the moving entities can
be sent alone between full updates; the full scene is repeated (rather than sent once) because a
viewer that seeks may show only the latest message of a topic.

Determinism: ``encode`` writes a payload dict as compact JSON with ``orjson`` (keys in insertion order):
the same dict (same key order, same values) gives the same bytes, and floats round-trip exactly (the
shortest text that reads back as the same float64). What orjson does not write exactly as the standard
library's ``json.dumps(obj, separators=(",", ":"), allow_nan=False)`` would decode — NaN and infinity (orjson
writes ``null``), integers beyond 64 bits, keys that are not strings, float subclasses, strings with lone
surrogates — is written by ``json.dumps`` instead, so it decodes to the same values as before, and NaN and
infinity are refused. The payload builders here produce keys in a fixed order.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from jsonschema import Draft202012Validator, ValidationError, validators
from jsonschema.validators import validator_for

FORMAT_VERSION = "1"
"""Version of this log contract; stored in the metadata as ``format_version``."""

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
MCAP_PROFILE = ""
"""MCAP header profile: none (JSON messages need no profile)."""

WORLD_FRAME = "world"

PARTIAL_SUFFIX = ".partial"
"""A trial is written to ``NAME.mcap.partial`` and renamed to ``NAME.mcap`` when it ends normally."""


def partial_path(path: os.PathLike | str) -> Path:
    """``NAME.mcap`` -> ``NAME.mcap.partial`` (where a trial is written until it closes normally)."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


# --------------------------------------------------------------------------------------------------
# Metadata
# --------------------------------------------------------------------------------------------------

METADATA_NAME = "navstudy.trial"
"""Name of the MCAP Metadata record (a str -> str map) that describes the trial."""

METADATA_KEYS: dict[str, str] = {
    "pseudonym": "participant pseudonym (never a name; demographics live in the registry)",
    "scenario": "scenario identifier, e.g. 'power_grid' (#1) or 'infrastructure_monitoring' (#2)",
    "condition": "condition: 'N', 'CG-N', 'CG-V' or 'CG-H'",
    "seed": "random seed of the trial (decimal integer)",
    "attempt": "attempt number of this (pseudonym, scenario, condition), 1 for the first (decimal)",
    "operator": "who drove: a device driver name (human) or a simulated operator model name",
    "protocol_toml": "full text of the study protocol TOML the trial ran under",
    "protocol_sha256": "SHA-256 (hex) of protocol_toml encoded as UTF-8",
    "software_version": "navstudy version that wrote the file",
    "wall_clock_start": "wall-clock start of the trial, ISO 8601 UTC, e.g. 2024-05-01T09:30:00.123456Z",
    "time_limit_s": "time limit of the trial in seconds (decimal, repr of a float)",
    "counterfactual_of": "'' for a real trial; for a re-run of logged operator input under another "
    "condition, the SHA-256 (hex) of the source MCAP file",
    "format_version": "version of this log contract (experiment.log.format.FORMAT_VERSION)",
}
"""Every key of the ``navstudy.trial`` metadata record, with its meaning. All values are strings."""


def trial_metadata(
    *,
    pseudonym: str,
    scenario: str,
    condition: str,
    seed: int,
    attempt: int,
    operator: str,
    protocol_toml: str,
    software_version: str,
    time_limit_s: float,
    wall_clock_start: datetime | str | None = None,
    counterfactual_of: str = "",
) -> dict[str, str]:
    """Build the ``navstudy.trial`` metadata map (all values strings, keys in METADATA_KEYS order).

    ``protocol_sha256`` is computed from ``protocol_toml``; ``wall_clock_start`` defaults to now (UTC).
    """
    if wall_clock_start is None:
        wall_clock_start = datetime.now(UTC)
    if isinstance(wall_clock_start, datetime):
        wall_clock_start = iso_utc(wall_clock_start)
    md = {
        "pseudonym": str(pseudonym),
        "scenario": str(scenario),
        "condition": str(condition),
        "seed": str(int(seed)),
        "attempt": str(int(attempt)),
        "operator": str(operator),
        "protocol_toml": protocol_toml,
        "protocol_sha256": hashlib.sha256(protocol_toml.encode("utf-8")).hexdigest(),
        "software_version": str(software_version),
        "wall_clock_start": wall_clock_start,
        "time_limit_s": repr(float(time_limit_s)),
        "counterfactual_of": counterfactual_of,
        "format_version": FORMAT_VERSION,
    }
    return {k: md[k] for k in METADATA_KEYS}


def iso_utc(t: datetime) -> str:
    """ISO 8601 UTC with microseconds and a 'Z' suffix (a naive datetime is taken as UTC)."""
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def metadata_problems(metadata: Mapping[str, Any]) -> list[str]:
    """What is wrong with a ``navstudy.trial`` metadata map (empty list: nothing)."""
    problems = []
    missing = [k for k in METADATA_KEYS if k not in metadata]
    if missing:
        problems.append("missing keys: " + ", ".join(missing))
    for k, v in metadata.items():
        if not isinstance(k, str) or not isinstance(v, str):
            problems.append(f"{k!r}: keys and values must be strings, got {type(v).__name__}")
    return problems


# --------------------------------------------------------------------------------------------------
# Schemas
# --------------------------------------------------------------------------------------------------

_FOXGLOVE_FILES = {
    "foxglove.PoseInFrame": "foxglove.PoseInFrame.json",
    "foxglove.SceneUpdate": "foxglove.SceneUpdate.json",
    "foxglove.Log": "foxglove.Log.json",
}


def _load_foxglove(name: str) -> bytes:
    return resources.files("experiment.log.schemas").joinpath(_FOXGLOVE_FILES[name]).read_bytes()


FOXGLOVE_SCHEMA_TEXT: dict[str, bytes] = {name: _load_foxglove(name) for name in _FOXGLOVE_FILES}
"""The verbatim published JSON schema texts (bytes), written as-is into the MCAP schema records."""

FOXGLOVE_SCHEMAS: dict[str, dict] = {n: json.loads(t) for n, t in FOXGLOVE_SCHEMA_TEXT.items()}

FOXGLOVE_EXTRA_REQUIRED: dict[str, tuple[str, ...]] = {
    "foxglove.Log": ("timestamp", "level", "message", "name", "file", "line"),
}
"""Top-level fields ``validate`` also requires: the release snapshot of foxglove.Log has no
``required`` list, newer foxglove-sdk versions require these six (see experiment/log/schemas/README.md)."""


def _num(desc: str) -> dict:
    return {"type": "number", "description": desc}


def _vec(n: int, desc: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n, "description": desc}


def _points(desc: str) -> dict:
    return {"type": "array", "items": _vec(2, "[x, y] in m, world frame"), "description": desc}


def _obj(title: str, desc: str, props: dict, *, additional: bool = False) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": desc,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": additional,
    }


COVARIANCE_SCHEMA = _obj(
    "navstudy.Covariance",
    "EKF covariance of the estimated state q = (x, y, theta) after this control step's update.",
    {
        "P": _vec(
            9,
            "State covariance P, row-major 3x3 over (x [m], y [m], theta [rad]): entries in m^2, m*rad and rad^2.",
        ),
        "lambda_min_info": _num(
            "Smallest eigenvalue of the information matrix P^-1 (mixed units of P^-1: 1/m^2, "
            "1/(m*rad), 1/rad^2); the per-step value whose trial mean is the paper's metric."
        ),
    },
)

OPERATOR_COMMAND_SCHEMA = _obj(
    "navstudy.OperatorCommand",
    "The operator's input at this control step. This stream is what replay feeds back into the "
    "trial loop (re-simulation and counterfactual re-runs).",
    {
        "u_h": _vec(
            2,
            "Commanded rate of the controlled point, world frame, m/s (usr_d' = u_h, Appendix eq. 10).",
        ),
        "device": {
            "type": "string",
            "description": "Input device driver name, or the simulated operator model's name.",
        },
        "force": _vec(
            2,
            "Force rendered on the device, world-frame x/y, N (after saturation at the device's safe "
            "limit); zero unless the condition is haptic (CG-H).",
        ),
        "ended": {
            "type": "boolean",
            "description": "True on the step where the operator declared the task finished.",
        },
    },
)

CONTROLLER_STATE_SCHEMA = _obj(
    "navstudy.ControllerState",
    "State of the shared controller at this control step.",
    {
        "s": _num("Loop parameter s_t of the closed spline, s (the parameter is time over one loop of period T)."),
        "usr": _vec(2, "Controlled point of the user task (point on path or centroid), world frame, m."),
        "usr_desired": _vec(2, "Desired controlled point usr_d, integrated from u_h, world frame, m."),
        "feedback": _vec(
            2,
            "Feedback vector f_usr = beta J4 (I - N4) grad ||G||_mu (eq. 5) in the plane of the "
            "controlled point, m/s; shown as the arrow (CG-V) or scaled to the force (CG-H).",
        ),
        "feedback_mode": {
            "type": "string",
            "enum": ["none", "arrow", "force"],
            "description": "How feedback reaches the operator: none (N, CG-N), arrow (CG-V), force (CG-H).",
        },
        "schatten_norm": _num(
            "Schatten norm ||G||_mu of the Constructibility Gramian over the next loop (units of G)."
        ),
        "v": _num("Commanded linear velocity of the unicycle, m/s."),
        "omega": _num("Commanded angular velocity of the unicycle, rad/s."),
        "loop_length": _num("Length of the closed path (one loop), m."),
    },
)

PATH_SCHEMA = _obj(
    "navstudy.Path",
    "The closed cubic B-spline path the robot follows.",
    {
        "control_points": _points("Control points of the closed uniform cubic B-spline, m."),
        "samples": _points("Points of the path at the fixed sample parameters (one loop), m."),
    },
)

TASK_EVENT_KINDS = ("switch_activated", "tile_visited", "operator_ended", "time_limit", "trial_started")
TASK_EVENT_BY = ("real", "estimated", "operator", "")

TASK_EVENT_SCHEMA = _obj(
    "navstudy.TaskEvent",
    "A task event, machine-readable (the same event is also on /events as a foxglove.Log line).",
    {
        "kind": {"type": "string", "enum": list(TASK_EVENT_KINDS), "description": "What happened."},
        "index": {
            "type": "integer",
            "description": "Index of the switch or tile concerned (0-based), -1 if none.",
        },
        "by": {
            "type": "string",
            "enum": list(TASK_EVENT_BY),
            "description": "Who caused it: the real robot, the estimated robot, the operator, or '' "
            "(e.g. the time limit).",
        },
        "x": _num("x of the event's position (the robot's position, or the switch/tile centre), m."),
        "y": _num("y of the event's position, m."),
    },
)

TRIAL_OUTCOME_SCHEMA = _obj(
    "navstudy.TrialOutcome",
    "Per-trial metrics, written once at the end of the trial. Additional properties are allowed.",
    {
        "completed": {"type": "boolean", "description": "Whether the task was completed in time."},
        "completion_time_s": _num("Time at which the trial ended (completion, operator end or limit), s."),
        "time_limit_s": _num("Time limit of the scenario, s."),
        "completion_time_normalized": _num("completion_time_s / time_limit_s (dimensionless)."),
        "lambda_min_info_mean": _num("Mean over the trial of lambda_min(P^-1) (units of P^-1)."),
        "switches_activated": {
            "type": "integer",
            "description": "Switches activated by the real robot (scenario #1 only).",
        },
        "tiles_real": {"type": "integer", "description": "Tiles visited by the real robot (scenario #2)."},
        "tiles_estimated": {
            "type": "integer",
            "description": "Tiles visited by the estimated robot (scenario #2).",
        },
        "tile_difference": {"type": "integer", "description": "tiles_estimated - tiles_real."},
        "estimation_error_mean_m": _num("Mean over the trial of the true position error ||p - p_hat||, m."),
        "path_length_m": _num("Distance travelled by the real robot, m."),
        "operator_effort": _num(
            "Operator effort: time integral of ||u_h|| over the trial, m (defined by the trial loop)."
        ),
        "ended_by": {
            "type": "string",
            "description": "What ended the trial, e.g. 'completed', 'operator', 'time_limit'.",
        },
    },
    additional=True,
)
# the per-scenario metrics are present only in their scenario's outcome
TRIAL_OUTCOME_SCHEMA["required"] = [
    k for k in TRIAL_OUTCOME_SCHEMA["required"]
    if k not in ("switches_activated", "tiles_real", "tiles_estimated", "tile_difference")
]

NAVSTUDY_SCHEMAS: dict[str, dict] = {
    s["title"]: s
    for s in (
        COVARIANCE_SCHEMA,
        OPERATOR_COMMAND_SCHEMA,
        CONTROLLER_STATE_SCHEMA,
        PATH_SCHEMA,
        TASK_EVENT_SCHEMA,
        TRIAL_OUTCOME_SCHEMA,
    )
}

SCHEMAS: dict[str, dict] = {**FOXGLOVE_SCHEMAS, **NAVSTUDY_SCHEMAS}

TOPIC_TRUTH_POSE = "/truth/pose"
TOPIC_ESTIMATE_POSE = "/estimate/pose"
TOPIC_COVARIANCE = "/estimate/covariance"
TOPIC_OPERATOR_COMMAND = "/operator/command"
TOPIC_CONTROLLER_STATE = "/controller/state"
TOPIC_PATH = "/path"
TOPIC_SCENE = "/scene"
TOPIC_EVENTS = "/events"
TOPIC_TASK_EVENTS = "/task/events"
TOPIC_OUTCOME = "/trial/outcome"

CHANNELS: dict[str, tuple[str, dict]] = {
    TOPIC_TRUTH_POSE: ("foxglove.PoseInFrame", SCHEMAS["foxglove.PoseInFrame"]),
    TOPIC_ESTIMATE_POSE: ("foxglove.PoseInFrame", SCHEMAS["foxglove.PoseInFrame"]),
    TOPIC_COVARIANCE: ("navstudy.Covariance", COVARIANCE_SCHEMA),
    TOPIC_OPERATOR_COMMAND: ("navstudy.OperatorCommand", OPERATOR_COMMAND_SCHEMA),
    TOPIC_CONTROLLER_STATE: ("navstudy.ControllerState", CONTROLLER_STATE_SCHEMA),
    TOPIC_PATH: ("navstudy.Path", PATH_SCHEMA),
    TOPIC_SCENE: ("foxglove.SceneUpdate", SCHEMAS["foxglove.SceneUpdate"]),
    TOPIC_EVENTS: ("foxglove.Log", SCHEMAS["foxglove.Log"]),
    TOPIC_TASK_EVENTS: ("navstudy.TaskEvent", TASK_EVENT_SCHEMA),
    TOPIC_OUTCOME: ("navstudy.TrialOutcome", TRIAL_OUTCOME_SCHEMA),
}
"""topic -> (schema name, JSON schema dict): every channel a trial log may hold."""

# Live (wall-clock paced) trials only: the loop's own timing, once per simulated second and at the end
# (written by experiment.live.LiveLoop; wall-clock measurements, so not re-simulated by replay).
TOPIC_LIVE_TIMING = "/live/timing"
_MS, _US = "over the steps since the last message, ms", "over the device-thread ticks since the last message, µs"
LIVE_TIMING_SCHEMA = _obj(
    "navstudy.LiveTiming",
    "Timing of a live trial's control loop and device thread (wall clock). Drivers may add device_* counters.",
    {
        "wall_time_s": _num("Wall-clock time since the trial's first step, s."),
        "steps": {"type": "integer", "description": "Control steps since the last message."},
        **{f"step_latency_ms_{s}": _num(f"{s} of the step latency (step start to force handed over) {_MS}.")
           for s in ("median", "p99", "max")},
        **{f"jitter_ms_{s}": _num(f"{s} of |time between step starts - dt| {_MS}.") for s in ("median", "p99", "max")},
        "overruns": {"type": "integer", "description": "Steps started over a period late since the last message."},
        "overruns_total": {"type": "integer", "description": "Overruns since the trial started."},
        "paused_s_total": _num("Wall time paused (Ctrl-C) since the trial started, s."),
        "device_rate_hz": _num("Nominal rate of the device thread, Hz (0: no device thread)."),
        "device_ticks": {"type": "integer", "description": "Device-thread ticks since the last message."},
        **{f"device_period_us_{s}": _num(f"{s} of the device-thread tick period {_US}.")
           for s in ("median", "p99", "max")},
        "force_rendered_n": _vec(3, "Force the device thread renders now (clamped, ramped), N, device frame."),
    },
    additional=True,
)
NAVSTUDY_SCHEMAS[LIVE_TIMING_SCHEMA["title"]] = SCHEMAS[LIVE_TIMING_SCHEMA["title"]] = LIVE_TIMING_SCHEMA
CHANNELS[TOPIC_LIVE_TIMING] = ("navstudy.LiveTiming", LIVE_TIMING_SCHEMA)

# Beside λ_min(P⁻¹), what a reader needs to trust it, and the priority order under the speed cap: one
# message per control step. Files made before the topic existed do not have it (see ADDED_TOPICS).
TOPIC_DIAGNOSTICS = "/controller/diagnostics"
DIAGNOSTICS_SCHEMA = _obj(
    "navstudy.Diagnostics",
    "Per control step: the estimate's quality against the truth (never used for control) and the speed cap.",
    {
        "nees": _num("Normalised estimation error squared eᵀ P⁻¹ e (χ²(3), mean 3, for a consistent filter)."),
        "position_error_m": _num("‖true − estimated position‖, m."),
        "heading_error_rad": _num("|true − estimated heading|, wrapped, rad."),
        "lambda_min_position_info": _num("1/λ_max of the position block of P: the information about the position "
                                         "alone, m⁻²."),
        "cap_task": {"type": "integer", "minimum": 0, "maximum": 5,
                     "description": "The most important task the speed cap scaled (0 none, 5 only the CG ascent, "
                                    "1–4 a task of Problem 1 gave way)."},
        "cap_scale": _num("The factor that task's rate was scaled by."),
        "substeps": {"type": "integer", "minimum": 1, "description": "Euler sub-steps of ẋ_c = u_c taken."},
    },
)
NAVSTUDY_SCHEMAS[DIAGNOSTICS_SCHEMA["title"]] = SCHEMAS[DIAGNOSTICS_SCHEMA["title"]] = DIAGNOSTICS_SCHEMA
CHANNELS[TOPIC_DIAGNOSTICS] = ("navstudy.Diagnostics", DIAGNOSTICS_SCHEMA)

ADDED_TOPICS: tuple[str, ...] = (TOPIC_DIAGNOSTICS,)
"""Topics this build writes that files of earlier builds do not have: replay --verify of such a file does not
count their absence as a difference (it says so)."""


def diagnostics(quality: Any, cap_task: int, cap_scale: float, substeps: int) -> dict:
    """The /controller/diagnostics payload (``quality``: an experiment.control.ekf.EstimateQuality)."""
    return {"nees": float(quality.nees), "position_error_m": float(quality.position_error),
            "heading_error_rad": float(quality.heading_error),
            "lambda_min_position_info": float(quality.lambda_min_position_info),
            "cap_task": int(cap_task), "cap_scale": float(cap_scale), "substeps": int(substeps)}


PER_STEP_TOPICS = (
    TOPIC_TRUTH_POSE,
    TOPIC_ESTIMATE_POSE,
    TOPIC_COVARIANCE,
    TOPIC_OPERATOR_COMMAND,
    TOPIC_CONTROLLER_STATE,
)


def schema_bytes(schema_name: str) -> bytes:
    """The schema text written into the MCAP Schema record.

    Foxglove types: the verbatim published file. navstudy types: ``json.dumps(schema, indent=2)``.
    """
    if schema_name in FOXGLOVE_SCHEMA_TEXT:
        return FOXGLOVE_SCHEMA_TEXT[schema_name]
    return (json.dumps(NAVSTUDY_SCHEMAS[schema_name], indent=2, ensure_ascii=False) + "\n").encode("utf-8")


# --------------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------------


def _to_json_native(o: Any) -> Any:
    # numpy arrays and scalars (and anything else with .tolist()) become Python lists / numbers.
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


_ORJSON_OPTIONS = orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME
"""Dataclasses and datetimes go to ``_to_json_native`` (and so are refused), as with ``json.dumps``. numpy is
not serialised natively (``OPT_SERIALIZE_NUMPY`` would write a float32 as its own shortest text, not as the
float64 ``.tolist()`` gives)."""


def _encode_stdlib(payload: Any) -> bytes:
    return json.dumps(payload, separators=(",", ":"), sort_keys=False, allow_nan=False, default=_to_json_native).encode(
        "utf-8"
    )


def encode(payload: Mapping[str, Any]) -> bytes:
    """Deterministic JSON bytes of a payload (same dict -> same bytes; floats exact; no NaN/inf).

    numpy arrays/scalars are converted with ``.tolist()``; tuples become lists. ``orjson`` writes it; a
    payload orjson refuses (ints beyond 64 bits, non-string keys, float subclasses, lone surrogates ...) or
    writes with a ``null`` in it (NaN and infinity become ``null`` in orjson) is written by ``json.dumps``
    instead, which keeps its values and refuses NaN and infinity (``ValueError``) and what JSON cannot hold
    (``TypeError``). A payload's ``None`` is written ``null`` either way.
    """
    try:
        data = orjson.dumps(payload, default=_to_json_native, option=_ORJSON_OPTIONS)
    except TypeError:  # orjson.JSONEncodeError
        return _encode_stdlib(payload)
    if b"null" in data:
        return _encode_stdlib(payload)
    return data


def decode(data: bytes) -> Any:
    """The payload of a message's JSON bytes (``orjson``: the same values as ``json.loads`` for what
    ``encode`` writes; NaN, infinity and malformed JSON raise ``ValueError``)."""
    return orjson.loads(data)


# --------------------------------------------------------------------------------------------------
# Foxglove payload builders
# --------------------------------------------------------------------------------------------------


def time_of(t_ns: int) -> dict:
    """Foxglove ``time`` {sec, nsec} of a non-negative simulated time in nanoseconds."""
    t_ns = int(t_ns)
    if t_ns < 0:
        raise ValueError(f"a time must be >= 0 ns, got {t_ns}")
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def duration_of(d_ns: int) -> dict:
    """Foxglove ``duration`` {sec, nsec} (nsec in [0, 1e9))."""
    sec, nsec = divmod(int(d_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def yaw_quaternion(theta: float) -> dict:
    """Quaternion {x, y, z, w} of a rotation by ``theta`` rad about +z."""
    half = 0.5 * float(theta)
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _pose(x: float, y: float, theta: float = 0.0, z: float = 0.0) -> dict:
    return {
        "position": {"x": float(x), "y": float(y), "z": float(z)},
        "orientation": yaw_quaternion(theta),
    }


def pose_in_frame(t_ns: int, x: float, y: float, theta: float, frame: str = WORLD_FRAME) -> dict:
    """A ``foxglove.PoseInFrame`` for a planar pose (x, y in m; theta in rad about +z)."""
    return {"timestamp": time_of(t_ns), "frame_id": frame, "pose": _pose(x, y, theta)}


LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
"""foxglove.LogLevel enum values."""


def log_message(t_ns: int, level: int | str, message: str, name: str, file: str = "", line: int = 0) -> dict:
    """A ``foxglove.Log``; ``level`` is the enum integer (1 DEBUG ... 5 FATAL) or its name."""
    if isinstance(level, str):
        try:
            level = LOG_LEVELS[level.upper()]
        except KeyError:
            raise ValueError(f"unknown log level {level!r}; expected one of {', '.join(LOG_LEVELS)}") from None
    level = int(level)
    if level not in LOG_LEVELS.values():
        raise ValueError(f"log level must be 0..5 (foxglove.LogLevel), got {level}")
    return {
        "timestamp": time_of(t_ns),
        "level": level,
        "message": str(message),
        "name": str(name),
        "file": str(file),
        "line": int(line),
    }


SCENE_DECIMALS = 4
"""Scene (display-only) coordinates and sizes are rounded to 1e-4 m by the scene builders, which
roughly halves the size of /scene; every other topic carries exact floats."""


def _r(v: float) -> float:
    return round(float(v), SCENE_DECIMALS)


def round_array(a: np.ndarray, decimals: int) -> np.ndarray:
    """``round(float(v), decimals)`` of every element of a float64 array, bit for bit, mostly vectorised.

    Python's ``round`` is correctly rounded: the float nearest to the decimal nearest to the exact ``v``
    (ties to even). With ``s = 10**decimals`` (exact for decimals <= 22) and ``y = fl(v * s)``, which is within
    half an ulp of the exact product, the nearest integer ``n`` of the exact product is ``rint(y)`` wherever
    ``y`` is not within a few ulps of a half-integer and ``|y| < 2**52``; then ``n / s`` (an exact integer
    over an exact power of ten, one correctly rounded division) is the float nearest to the decimal
    ``n * 10**-decimals``: what ``round`` gives. Every other element (near a tie, huge, non-finite) is
    rounded by ``round`` itself.
    """
    if not 0 <= decimals <= 22:
        raise ValueError(f"decimals must be 0..22 (10**decimals exact in float64), got {decimals}")
    scale = 10.0**decimals
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite elements go to round() below
        y = a * scale
        out = np.rint(y) / scale
        frac = np.abs(y - np.trunc(y))  # exact (Sterbenz), in [0, 1)
        sure = (np.abs(frac - 0.5) > 4.0 * np.spacing(np.abs(y))) & (np.abs(y) < 2.0**52)
    if not sure.all():
        flat_in, flat_out = a.reshape(-1), out.reshape(-1)
        for i in np.flatnonzero(~sure.reshape(-1)).tolist():
            flat_out[i] = round(float(flat_in[i]), decimals)
    return out


def color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    """A ``foxglove.Color`` (components in [0, 1])."""
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


def _scene_pose(x: float, y: float, z: float, theta: float) -> dict:
    if theta:  # yaw_quaternion(theta), its components rounded to 1e-6
        half = 0.5 * float(theta)
        orientation = {"x": 0.0, "y": 0.0, "z": round(math.sin(half), 6), "w": round(math.cos(half), 6)}
    else:
        orientation = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    return {"position": {"x": _r(x), "y": _r(y), "z": _r(z)}, "orientation": orientation}


def cube(
    x: float,
    y: float,
    size: Sequence[float],
    rgba: Mapping[str, float],
    *,
    z: float = 0.0,
    theta: float = 0.0,
) -> dict:
    """A ``foxglove.CubePrimitive`` centred at (x, y, z); ``size`` = (sx, sy, sz) in m."""
    sx, sy, sz = size
    return {
        "pose": _scene_pose(x, y, z, theta),
        "size": {"x": _r(sx), "y": _r(sy), "z": _r(sz)},
        "color": dict(rgba),
    }


def sphere(x: float, y: float, diameter: float, rgba: Mapping[str, float], *, z: float = 0.0) -> dict:
    """A ``foxglove.SpherePrimitive`` (a ball of the given diameter, m)."""
    d = _r(diameter)
    return {"pose": _scene_pose(x, y, z, 0.0), "size": {"x": d, "y": d, "z": d}, "color": dict(rgba)}


def cylinder(x: float, y: float, diameter: float, height: float, rgba: Mapping[str, float], *, z: float = 0.0) -> dict:
    """A ``foxglove.CylinderPrimitive`` standing on the plane (axis along z)."""
    d = _r(diameter)
    return {
        "pose": _scene_pose(x, y, z + 0.5 * height, 0.0),
        "size": {"x": d, "y": d, "z": _r(height)},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": dict(rgba),
    }


LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2


def line(
    points: Iterable[Sequence[float]],
    rgba: Mapping[str, float],
    *,
    thickness: float = 0.02,
    closed: bool = False,
    z: float = 0.0,
) -> dict:
    """A ``foxglove.LinePrimitive`` through planar points [(x, y), ...]: a strip, or a loop if closed."""
    zr = _r(z)
    if type(points) is np.ndarray and points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 2:
        pts = [{"x": x, "y": y, "z": zr} for x, y in round_array(points, SCENE_DECIMALS).tolist()]
    else:
        pts = [{"x": _r(p[0]), "y": _r(p[1]), "z": zr} for p in points]
    return {
        "type": LINE_LOOP if closed else LINE_STRIP,
        "pose": _scene_pose(0.0, 0.0, 0.0, 0.0),
        "thickness": float(thickness),
        "scale_invariant": False,
        "points": pts,
        "color": dict(rgba),
        "colors": [],
        "indices": [],
    }


def arrow(
    x: float,
    y: float,
    theta: float,
    length: float,
    rgba: Mapping[str, float],
    *,
    shaft_diameter: float = 0.03,
    head_diameter: float = 0.08,
    head_length: float | None = None,
    z: float = 0.0,
) -> dict:
    """A ``foxglove.ArrowPrimitive`` with its tail at (x, y), pointing along ``theta``, total ``length`` m."""
    length = max(float(length), 0.0)
    hl = min(0.3 * length, 0.1) if head_length is None else float(head_length)
    return {
        "pose": _scene_pose(x, y, z, theta),
        "shaft_length": _r(max(length - hl, 0.0)),
        "shaft_diameter": float(shaft_diameter),
        "head_length": _r(hl),
        "head_diameter": float(head_diameter),
        "color": dict(rgba),
    }


def text(x: float, y: float, label: str, rgba: Mapping[str, float], *, font_size: float = 0.2, z: float = 0.1) -> dict:
    """A ``foxglove.TextPrimitive`` (billboarded label)."""
    return {
        "pose": _scene_pose(x, y, z, 0.0),
        "billboard": True,
        "font_size": float(font_size),
        "scale_invariant": False,
        "color": dict(rgba),
        "text": str(label),
    }


def scene_entity(
    t_ns: int,
    entity_id: str,
    *,
    frame_id: str = WORLD_FRAME,
    arrows: Iterable[dict] = (),
    cubes: Iterable[dict] = (),
    spheres: Iterable[dict] = (),
    cylinders: Iterable[dict] = (),
    lines: Iterable[dict] = (),
    texts: Iterable[dict] = (),
    lifetime_ns: int = 0,
    frame_locked: bool = False,
    metadata: Mapping[str, str] | None = None,
) -> dict:
    """A ``foxglove.SceneEntity`` with every field the schema requires (unused primitive lists empty).

    An entity replaces any earlier entity with the same id on the topic; ``lifetime_ns`` = 0 keeps it
    until replaced.
    """
    return {
        "timestamp": time_of(t_ns),
        "frame_id": frame_id,
        "id": str(entity_id),
        "lifetime": duration_of(lifetime_ns),
        "frame_locked": bool(frame_locked),
        "metadata": [{"key": str(k), "value": str(v)} for k, v in (metadata or {}).items()],
        "arrows": list(arrows),
        "cubes": list(cubes),
        "spheres": list(spheres),
        "cylinders": list(cylinders),
        "lines": list(lines),
        "triangles": [],
        "texts": list(texts),
        "models": [],
    }


def scene_update(t_ns: int, *entities: dict, deletions: Iterable[dict] = ()) -> dict:
    """A ``foxglove.SceneUpdate`` of the given entities (built with ``scene_entity``)."""
    return {"deletions": list(deletions), "entities": list(entities)}


def scene_deletion(t_ns: int, entity_id: str | None = None) -> dict:
    """A ``foxglove.SceneEntityDeletion``: of one entity id, or of all entities when id is None."""
    return {"timestamp": time_of(t_ns), "type": 1 if entity_id is None else 0, "id": entity_id or ""}


# --------------------------------------------------------------------------------------------------
# navstudy payload builders (fixed key order; numpy input accepted)
# --------------------------------------------------------------------------------------------------


def _floats(v: Iterable[float]) -> list[float]:
    """``[float(a) for a in v]``; a 1-D float64 ndarray by ``tolist()`` (the same floats, a few times faster)."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1:
        return v.tolist()
    return [float(a) for a in v]


def _xy_list(points: Iterable[Sequence[float]]) -> list[list[float]]:
    """``[[float(p[0]), float(p[1])] for p in points]``; an (n, 2) float64 ndarray by ``tolist()``."""
    if type(points) is np.ndarray and points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 2:
        return points.tolist()
    return [[float(p[0]), float(p[1])] for p in points]


def covariance(P: Any, lambda_min_info: float) -> dict:
    """``navstudy.Covariance`` from a 3x3 (or flat 9) covariance, row-major."""
    if type(P) is np.ndarray and P.dtype == np.float64:
        flat = P.reshape(-1).tolist()
    elif hasattr(P, "reshape"):
        flat = [float(a) for a in P.reshape(-1)]
    elif len(P) and isinstance(P[0], Sequence):
        flat = [float(a) for row in P for a in row]
    else:
        flat = [float(a) for a in P]
    return {"P": flat, "lambda_min_info": float(lambda_min_info)}


def operator_command(
    u_h: Iterable[float], device: str, force: Iterable[float] = (0.0, 0.0), ended: bool = False
) -> dict:
    return {"u_h": _floats(u_h), "device": str(device), "force": _floats(force), "ended": bool(ended)}


def controller_state(
    *,
    s: float,
    usr: Iterable[float],
    usr_desired: Iterable[float],
    feedback: Iterable[float],
    feedback_mode: str,
    schatten_norm: float,
    v: float,
    omega: float,
    loop_length: float,
) -> dict:
    return {
        "s": float(s),
        "usr": _floats(usr),
        "usr_desired": _floats(usr_desired),
        "feedback": _floats(feedback),
        "feedback_mode": str(feedback_mode),
        "schatten_norm": float(schatten_norm),
        "v": float(v),
        "omega": float(omega),
        "loop_length": float(loop_length),
    }


def path(control_points: Iterable[Sequence[float]], samples: Iterable[Sequence[float]]) -> dict:
    return {
        "control_points": _xy_list(control_points),
        "samples": _xy_list(samples),
    }


def task_event(kind: str, index: int = -1, by: str = "", x: float = 0.0, y: float = 0.0) -> dict:
    return {"kind": str(kind), "index": int(index), "by": str(by), "x": float(x), "y": float(y)}


# --------------------------------------------------------------------------------------------------
# Validation (the jsonschema library, one cached validator per topic)
# --------------------------------------------------------------------------------------------------


def _finite_number(_checker: Any, value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _strict_integer(_checker: Any, value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _array(_checker: Any, value: Any) -> bool:
    return isinstance(value, list | tuple)


_PAYLOAD_TYPES = Draft202012Validator.TYPE_CHECKER.redefine_many(
    {"number": _finite_number, "integer": _strict_integer, "array": _array}
)
"""JSON types as the payloads are built in Python: a number is finite (the encoder refuses NaN and
infinity), an integer is an ``int`` (``1.0`` would be written as ``1.0``), an array a list or a tuple."""


class PayloadError(ValueError):
    """A payload does not fit its topic's schema."""


@cache
def _validator(topic: str) -> Any:
    """The jsonschema validator of a topic's schema (its declared draft, Draft 2020-12 when it declares
    none), with the Foxglove fields of ``FOXGLOVE_EXTRA_REQUIRED`` added to ``required``."""
    name, schema = CHANNELS[topic]
    extra = [k for k in FOXGLOVE_EXTRA_REQUIRED.get(name, ()) if k not in schema.get("required", ())]
    if extra:
        schema = {**schema, "required": [*schema.get("required", ()), *extra]}
    base = validator_for(schema, default=Draft202012Validator)
    base.check_schema(schema)
    return validators.extend(base, type_checker=_PAYLOAD_TYPES)(schema)


def _message(error: ValidationError) -> str:
    value = error.instance
    if error.validator == "type" and isinstance(value, float) and not math.isfinite(value):
        return f"{error.json_path}: {value!r} is not a finite number"
    return f"{error.json_path}: {error.message}"


def problems(topic: str, payload: Any) -> list[str]:
    """What is wrong with ``payload`` for ``topic`` (empty list: nothing); each problem starts with the
    JSON path of the field (``$.pose.orientation: 'w' is a required property``)."""
    if topic not in CHANNELS:
        return [f"unknown topic {topic!r}; the log has: {', '.join(CHANNELS)}"]
    return [_message(e) for e in _validator(topic).iter_errors(payload)]


def validate(topic: str, payload: Any) -> None:
    """Raise ``PayloadError`` naming the topic, the schema and each problem if the payload is malformed."""
    found = problems(topic, payload)
    if found:
        name = CHANNELS[topic][0] if topic in CHANNELS else "?"
        raise PayloadError(f"{topic} ({name}): " + "; ".join(found))
