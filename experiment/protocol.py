"""Scenario protocols: TOML files → typed, frozen configuration (a protocol is data, not code).

A protocol file (``protocols/power_grid.toml``, ``protocols/infrastructure_monitoring.toml``) holds every
number of one scenario: the paper's (Section V: markers at d = 2 m, R = I, D1 = 1.5 m, D2 = 2.5 m,
L_d = 10 m, the real and estimated starts, the time limits 90 s and 400 s, which user task) and
navstudy's documented defaults for what the paper leaves open. :func:`load_protocol` checks every key;
a bad file gets one :class:`ProtocolError` naming the file, the key, the value and what was expected
(unknown keys too), never a traceback. A key left out takes the default in :data:`FIELDS`.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import protocols
from experiment.control.controller import ControllerConfig
from experiment.control.sensor_model import SensorModel, marker_positions
from experiment.world.plant import PlantConfig
from experiment.world.scenarios import MonitoringConfig, PowerGridConfig, canonical_scenario

SCENARIO_NAMES = ("power_grid", "infrastructure_monitoring")


class ProtocolError(ValueError):
    """A protocol file that cannot be used; the message says where and why."""


@dataclass(frozen=True)
class FeedbackConfig:
    """How f_usr (eq. 5) is shown: an arrow of ``arrow_scale`` m per unit (CG-V), or a force of
    ``force_gain`` N per unit saturated at ``force_max`` N (CG-H; the device's safe continuous limit)."""

    arrow_scale: float = 1.0
    force_gain: float = 2.0
    force_max: float = 3.0


@dataclass(frozen=True)
class RecordingConfig:
    """Rates (Hz) of the low-rate topics; the per-step topics are written every control step."""

    path_hz: float = 1.0
    scene_hz: float = 2.0


@dataclass(frozen=True)
class Protocol:
    """One scenario's protocol, loaded and checked."""

    scenario: str  # "power_grid" | "infrastructure_monitoring"
    title: str
    time_limit: float
    controller: ControllerConfig
    plant: PlantConfig
    task: PowerGridConfig | MonitoringConfig
    feedback: FeedbackConfig
    recording: RecordingConfig
    text: str
    source: str

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    @property
    def dt(self) -> float:
        return self.plant.dt


# --- the schema: section → key → (kind, default, description) ---------------------------------------
# kinds: "str", "pos" (> 0), "num", "neg" (< -1), "int>=N", "pose" ([x, y, θ]), "pos3", "pos2", "points",
# "range", "order", "choice:a|b"
FIELDS: dict[str, dict[str, tuple[str, Any, str]]] = {
    "protocol": {
        "scenario": ("choice:power_grid|infrastructure_monitoring", None, "which scenario"),
        "title": ("str", "", "a title for people"),
        "time_limit_s": ("pos", None, "trial time limit, s (paper: 90 and 400)"),
    },
    "world": {
        "marker_distance": ("pos", 2.0, "d of eq. (7), m"),
        "measurement_variance": ("pos", 1.0, "R = r I, per reading"),
        "weight_full_below": ("pos", 1.5, "D1, m"),
        "weight_zero_above": ("pos", 2.5, "D2, m"),
        "true_start": ("pose", None, "real robot's start (x, y, θ)"),
        "estimated_start": ("pose", None, "the EKF's initial estimate (x, y, θ)"),
        "initial_covariance_diag": ("pos3", (1.0, 1.0, 0.25), "P0 = diag(…), m², m², rad²"),
        "actuation_noise_std": ("pos2", (0.02, 0.02), "std of the noise on (v, ω) of the real robot"),
    },
    "rates": {
        "control_hz": ("pos", 20.0, "control steps per second"),
        "measurement_every": ("int>=1", 1, "one sensor reading every this many steps"),
    },
    "path": {
        "length": ("pos", 10.0, "L_d, m"),
        "period_s": ("pos", 20.0, "T, the time of one loop, s"),
        "control_points": ("int>=6", 12, "N"),
        "samples": ("int>=16", 64, "M, quadrature samples per loop"),
        "user_task": ("choice:point|centroid", None, "the geometric property the operator moves"),
        "point_ahead_s": ("pos", 2.0, "s̃, loop-parameter offset of the controlled point (point task), s"),
    },
    "controller": {
        "mu": ("neg", -10.0, "Schatten exponent μ ≪ −1"),
        "k_coherency": ("pos", 5.0, "gain of task 1, 1/s"),
        "k_regularity": ("pos", 1.0, "gain of task 2, 1/s"),
        "k_length": ("pos", 2.0, "gain of task 3, 1/s"),
        "k_user": ("pos", 2.0, "gain of task 4, 1/s"),
        "k_cg": ("pos", 2.0, "gain of the CG ascent (task 5)"),
        "cg_rate_max": ("pos", 1.0, "cap on the CG step, m/s"),
        "point_rate_max": ("pos", 2.0, "cap on any control point's speed, m/s"),
        # missing = no leash (eq. 10 as written), so protocols logged before the key existed re-simulate exactly
        "user_leash": ("pos", math.inf, "largest distance of usr_d from the controlled point (anti-windup), m"),
        "v_min": ("pos", 0.15, "flatness-regularity threshold, m/s"),
        "beta": ("pos", 1.0, "feedback gain β of eq. (5)"),
        "feedback_projection": ("choice:user|paper", "user", "see experiment.control.controller"),
    },
    "feedback": {
        "arrow_scale": ("pos", 1.0, "arrow length per unit of f_usr, m"),
        "force_gain": ("pos", 2.0, "force per unit of f_usr, N"),
        "force_max": ("pos", 3.0, "saturation of the rendered force, N"),
    },
    "recording": {
        "path_hz": ("pos", 1.0, "rate of /path"),
        "scene_hz": ("pos", 2.0, "rate of /scene"),
    },
    "power_grid": {
        "switches": ("points", ((1.5, 1.5), (-1.5, 1.5), (-1.5, -1.5), (1.5, -1.5)), "switch centres, m"),
        "order": ("order", (0, 1, 2, 3), "activation order (indices into switches)"),
        "activation_radius": ("pos", 0.15, "a pass within this of the centre activates, m"),
    },
    "infrastructure_monitoring": {
        "tiles_x": ("int>=1", 10, "tile columns"),
        "tiles_y": ("int>=1", 10, "tile rows"),
        "x_range": ("range", (-2.25, 2.25), "x of the first and last tile centres, m"),
        "y_range": ("range", (-2.25, 2.25), "y of the first and last tile centres, m"),
        "visit_radius": ("pos", 0.2, "a pass within this of a centre visits the tile, m"),
    },
}

_REQUIRED_SECTIONS = ("protocol", "world", "path")


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check(kind: str, v: Any) -> tuple[Any, str | None]:
    """(converted value, None) or (None, what was expected)."""
    if kind == "str":
        return (v, None) if isinstance(v, str) else (None, "a string")
    if kind.startswith("choice:"):
        options = kind.split(":", 1)[1].split("|")
        return (v, None) if v in options else (None, "one of " + ", ".join(repr(o) for o in options))
    if kind == "pos":
        return (float(v), None) if _number(v) and v > 0 else (None, "a number > 0")
    if kind == "num":
        return (float(v), None) if _number(v) else (None, "a number")
    if kind == "neg":
        return (float(v), None) if _number(v) and v < -1 else (None, "a number < −1 (e.g. −10)")
    if kind.startswith("int>="):
        lo = int(kind[5:])
        ok = isinstance(v, int) and not isinstance(v, bool) and v >= lo
        return (v, None) if ok else (None, f"an integer ≥ {lo}")
    if kind in ("pose", "pos3", "pos2", "range"):
        n = {"pose": 3, "pos3": 3, "pos2": 2, "range": 2}[kind]
        ok = isinstance(v, list) and len(v) == n and all(_number(a) for a in v)
        if ok and kind in ("pos3", "pos2"):
            ok = all(a >= 0 for a in v)
        if ok and kind == "range":
            ok = v[0] < v[1]
        expected = {
            "pose": "[x, y, θ] (three numbers)",
            "pos3": "three numbers ≥ 0",
            "pos2": "two numbers ≥ 0",
            "range": "[low, high] with low < high",
        }[kind]
        return (tuple(float(a) for a in v), None) if ok else (None, expected)
    if kind == "points":
        ok = isinstance(v, list) and len(v) >= 1 and all(
            isinstance(p, list) and len(p) == 2 and all(_number(a) for a in p) for p in v
        )
        return (tuple((float(p[0]), float(p[1])) for p in v), None) if ok else (None, "a list of [x, y] points")
    if kind == "order":
        ok = isinstance(v, list) and all(isinstance(a, int) and not isinstance(a, bool) for a in v)
        return (tuple(v), None) if ok else (None, "a list of switch indices")
    raise AssertionError(kind)


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Check and convert a protocol's TOML text (see the module docstring)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{source}: not valid TOML: {exc}") from None
    for section in raw:
        if section not in FIELDS:
            raise ProtocolError(
                f"{source}: unknown section [{section}]; the sections are " + ", ".join(f"[{s}]" for s in FIELDS)
            )
        if not isinstance(raw[section], dict):
            raise ProtocolError(f"{source}: {section} must be a table [{section}], got {raw[section]!r}")
    for section in _REQUIRED_SECTIONS:
        if section not in raw:
            raise ProtocolError(f"{source}: missing section [{section}]")
    values: dict[str, dict[str, Any]] = {}
    for section, spec in FIELDS.items():
        given = raw.get(section, {})
        for key in given:
            if key not in spec:
                raise ProtocolError(
                    f"{source}: unknown key [{section}] {key}; the keys of [{section}] are " + ", ".join(spec)
                )
        out = {}
        for key, (kind, default, description) in spec.items():
            if key not in given:
                if default is None:
                    raise ProtocolError(f"{source}: missing key [{section}] {key} ({description})")
                out[key] = default
                continue
            value, expected = _check(kind, given[key])
            if expected is not None:
                raise ProtocolError(
                    f"{source}: [{section}] {key} = {given[key]!r}: expected {expected} ({description})"
                )
            out[key] = value
        values[section] = out
    return _build(values, text, source)


def _build(v: dict[str, dict[str, Any]], text: str, source: str) -> Protocol:
    p, w, path, ctl = v["protocol"], v["world"], v["path"], v["controller"]
    scenario = p["scenario"]
    expected_task = "point" if scenario == "power_grid" else "centroid"
    if path["user_task"] != expected_task:
        raise ProtocolError(
            f"{source}: [path] user_task = {path['user_task']!r}: expected {expected_task!r} for scenario "
            f"{scenario!r} (Section V: #1 moves a point on the path, #2 the centroid)"
        )
    if not w["weight_full_below"] < w["weight_zero_above"]:
        raise ProtocolError(
            f"{source}: [world] weight_full_below = {w['weight_full_below']!r}: expected less than "
            f"weight_zero_above = {w['weight_zero_above']!r} (D1 < D2)"
        )
    if min(w["initial_covariance_diag"]) <= 0:
        raise ProtocolError(
            f"{source}: [world] initial_covariance_diag = {list(w['initial_covariance_diag'])!r}: "
            "expected three numbers > 0 (P0 must be positive definite)"
        )
    control_hz = v["rates"]["control_hz"]
    sensor = SensorModel(
        marker_positions(w["marker_distance"]),
        np.full(4, w["measurement_variance"]),
        w["weight_full_below"],
        w["weight_zero_above"],
    )
    controller = ControllerConfig(
        sensor=sensor,
        n_control=path["control_points"],
        period=path["period_s"],
        n_samples=path["samples"],
        length_desired=path["length"],
        user_task=path["user_task"],
        point_ahead=path["point_ahead_s"],
        measurement_rate=control_hz / v["rates"]["measurement_every"],
        **ctl,
    )
    plant = PlantConfig(
        dt=1.0 / control_hz,
        measurement_every=v["rates"]["measurement_every"],
        actuation_noise_std=w["actuation_noise_std"],
        q0_true=w["true_start"],
        q0_estimate=w["estimated_start"],
        P0_diag=w["initial_covariance_diag"],
    )
    try:
        if scenario == "power_grid":
            g = v["power_grid"]
            task: PowerGridConfig | MonitoringConfig = PowerGridConfig(
                switch_positions=g["switches"], order=g["order"], activation_radius=g["activation_radius"],
                time_limit=p["time_limit_s"],
            )
        else:
            m = v["infrastructure_monitoring"]
            task = MonitoringConfig(
                nx=m["tiles_x"], ny=m["tiles_y"], x_range=m["x_range"], y_range=m["y_range"],
                visit_radius=m["visit_radius"], time_limit=p["time_limit_s"],
            )
    except ValueError as exc:
        raise ProtocolError(f"{source}: {exc}") from None
    canonical_scenario(scenario)  # both names are known aliases
    return Protocol(
        scenario=scenario,
        title=p["title"],
        time_limit=p["time_limit_s"],
        controller=controller,
        plant=plant,
        task=task,
        feedback=FeedbackConfig(**v["feedback"]),
        recording=RecordingConfig(**v["recording"]),
        text=text,
        source=source,
    )


def protocols_dir() -> Path:
    """The shipped ``protocols/`` folder (package data: in a checkout or in an installed wheel)."""
    return protocols.folder()


def resolve_protocol_path(name_or_path: str | Path) -> Path:
    """A path as given, or a scenario name → its shipped protocol file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    if str(name_or_path) in SCENARIO_NAMES:
        return protocols_dir() / f"{name_or_path}.toml"
    raise ProtocolError(
        f"no protocol {str(name_or_path)!r}: give a .toml file or one of the scenarios " + ", ".join(SCENARIO_NAMES)
    )


def load_protocol(name_or_path: str | Path) -> Protocol:
    """Load a protocol from a file, or a shipped scenario by name (``power_grid``, …)."""
    path = resolve_protocol_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(f"{path}: no such protocol file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: cannot be read: {exc}") from None
    return parse_protocol(text, str(path))
