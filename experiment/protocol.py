"""Scenario protocols: a TOML file → one typed, validated, frozen configuration (a protocol is data, not code).

A protocol file (``protocols/power_grid.toml``, ``protocols/infrastructure_monitoring.toml``) holds every
number of one scenario: the paper's (Section V: markers at d = 2 m, R = I, D1 = 1.5 m, D2 = 2.5 m,
L_d = 10 m, the real and estimated starts, the time limits 90 s and 400 s, which user task) and
navstudy's documented defaults for what the paper leaves open.

The format is the pydantic models below, one per TOML section, whose field names are the TOML keys
(:class:`ProtocolConfig` is the whole file; ``navstudy protocol --schema`` prints its JSON Schema for
editors). Every field has its default and a description; a key left out takes the default. Numbers are
checked against their ranges and against resource bounds (control points, samples, rates, durations,
switch and tile counts: an absurd size is refused with the bound in the message, it does not run for
minutes); NaN and inf are refused. :func:`load_protocol` and :func:`parse_protocol` turn every problem of
a bad file into one line of a :class:`ProtocolError`, ``power_grid.toml: controller.mu: must be < -1,
got 3``, never a traceback or pydantic's own dump.

This module is light on purpose (pydantic and numpy only): the log's metrics and the analysis import it
for the scenario names (:data:`SCENARIOS`, :func:`scenario_kind`) and the one definition of the switch
and tile geometry (:meth:`PowerGridConfig.layout`, :meth:`MonitoringConfig.centres`). It never imports
the controller or the simulated world: :mod:`experiment.world.configure` builds the controller's and
the plant's configuration of a protocol.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass
from functools import cached_property
from importlib import import_module
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator, model_validator

import protocols
from experiment.errors import UserError

# --- resource bounds (#14): a protocol beyond these is refused with the bound in the message -------------
#: Longest trial, s (the paper's longest is 400 s).
MAX_TIME_LIMIT_S = 3600.0
#: Fastest control (and sensing, logging) rate, Hz.
MAX_CONTROL_HZ = 1000.0
#: Most control steps of one trial (time limit × control rate; the paper's trials have 1800 and 8000).
MAX_STEPS = 200_000
#: Most control points N of the closed spline, and quadrature samples M per loop.
MAX_CONTROL_POINTS = 100
MAX_SAMPLES = 1024
#: Most switches (#1), tiles per side and explicitly listed tile centres (#2).
MAX_SWITCHES = 100
MAX_TILES_PER_SIDE = 100
MAX_TILE_CENTRES = MAX_TILES_PER_SIDE**2
#: Largest |coordinate| (m) and the largest protocol file (bytes).
MAX_COORDINATE = 1000.0
MAX_TEXT_BYTES = 1_000_000


class ProtocolError(UserError, ValueError):
    """A protocol file that cannot be used; the message has one line per problem, each naming the file, the
    key (``section.key``), what was expected and the value found."""


# --- value types: TOML numbers (an int is a number; a bool or a string is not), finite (model config) ----
Number = Annotated[float, Strict()]
Whole = Annotated[int, Strict()]
Coordinate = Annotated[float, Strict(), Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Positive = Annotated[float, Strict(), Field(gt=0.0, le=1e6)]
Point = Annotated[tuple[Coordinate, ...], Field(min_length=2, max_length=2)]
Pose = Annotated[tuple[Coordinate, ...], Field(min_length=3, max_length=3)]
Range = Annotated[tuple[Coordinate, ...], Field(min_length=2, max_length=2)]


class _Section(BaseModel):
    """A TOML table: unknown keys refused, values frozen, NaN and inf refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _LocatedError(ValueError):
    """A problem found by a validator across keys: ``key`` (dotted, relative to where it is raised) locates it."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


# --------------------------------------------------------------------------------------------- sections


class ProtocolSection(_Section):
    """``[protocol]``: which scenario, a title, the time limit."""

    scenario: Literal["power_grid", "infrastructure_monitoring"] = Field(
        description="which scenario of Section V: power_grid (#1) or infrastructure_monitoring (#2)")
    title: str = Field("", max_length=200, description="a title for people")
    time_limit_s: Number = Field(gt=0.0, le=MAX_TIME_LIMIT_S, description="trial time limit, s (paper: 90 and 400)")


class WorldSection(_Section):
    """``[world]``: the markers and the range sensor (eq. (7)), the starts, the initial covariance, the noise."""

    marker_distance: Number = Field(2.0, gt=0.0, le=MAX_COORDINATE, description="d of eq. (7), m")
    measurement_variance: Number = Field(1.0, ge=1e-6, le=1e6, description="R = r I, per reading")
    weight_full_below: Number = Field(1.5, gt=0.0, le=MAX_COORDINATE, description="D1, m")
    weight_zero_above: Number = Field(2.5, gt=0.0, le=MAX_COORDINATE, description="D2, m")
    true_start: Pose = Field(description="the real robot's start [x, y, θ] (m, m, rad)")
    estimated_start: Pose = Field(description="the EKF's initial estimate [x, y, θ] (m, m, rad)")
    initial_covariance_diag: Annotated[tuple[Positive, ...], Field(min_length=3, max_length=3)] = Field(
        (1.0, 1.0, 0.25), description="P0 = diag(…), m², m², rad² (each > 0: P0 positive definite)")
    measurement_variance_rate: Annotated[Number, Field(gt=0.0, le=MAX_CONTROL_HZ)] | None = Field(
        None, description="Hz: measurement_variance is that of one reading at this rate (a reading at f_m has "
                          "r · f_m / this); left out: r per reading at any rate (older logs)")
    actuation_noise_std: Annotated[tuple[Annotated[Number, Field(ge=0.0, le=100.0)], ...],
                                   Field(min_length=2, max_length=2)] = Field(
        (0.02, 0.02), description="std of the per-step noise on (v, ω) of the real robot, m/s and rad/s "
                                  "(used when actuation_noise_density is left out)")
    actuation_noise_density: Annotated[tuple[Annotated[Number, Field(ge=0.0, le=100.0)], ...],
                                       Field(min_length=2, max_length=2)] | None = Field(
        None, description="variance per second of the actuation noise on (v, ω), m²/s and rad²/s: the world "
                          "then does not depend on the control rate; left out: actuation_noise_std per step")

    @model_validator(mode="after")
    def _d1_below_d2(self) -> WorldSection:
        if not self.weight_full_below < self.weight_zero_above:
            d1, d2 = self.weight_full_below, self.weight_zero_above
            message = f"must be less than weight_zero_above = {d2!r} (D1 < D2), got {d1!r}"
            raise _LocatedError("weight_full_below", message)
        return self


class RatesSection(_Section):
    """``[rates]``: the control rate (also the sensing and logging rate) and how often a reading comes."""

    control_hz: Number = Field(20.0, gt=0.0, le=MAX_CONTROL_HZ, description="control steps per second")
    measurement_every: Whole = Field(1, ge=1, le=1000, description="one sensor reading every this many steps")


class PathSection(_Section):
    """``[path]``: the closed B-spline, its loop, and which geometric property the operator moves."""

    length: Number = Field(10.0, gt=0.0, le=MAX_COORDINATE, description="L_d, the desired loop length, m")
    period_s: Number = Field(20.0, gt=0.0, le=MAX_TIME_LIMIT_S, description="T, the time of one loop, s")
    control_points: Whole = Field(12, ge=6, le=MAX_CONTROL_POINTS, description="N, control points of the spline")
    samples: Whole = Field(64, ge=16, le=MAX_SAMPLES, description="M, quadrature samples per loop")
    user_task: Literal["point", "centroid"] = Field(
        description="the geometric property the operator moves: a point on the path (#1) or the centroid (#2)")
    point_ahead_s: Number = Field(2.0, gt=0.0, le=MAX_TIME_LIMIT_S,
                                  description="s̃, loop-parameter offset of the controlled point (point task), s")


class ControllerSection(_Section):
    """``[controller]``: the gains of the task stack (eqs. (8)–(11)) and of the feedback (eq. (5))."""

    mu: Number = Field(-10.0, lt=-1.0, ge=-1000.0, description="Schatten exponent μ ≪ −1")
    k_coherency: Number = Field(5.0, gt=0.0, le=1000.0, description="gain of task 1, 1/s")
    k_regularity: Number = Field(1.0, gt=0.0, le=1000.0, description="gain of task 2, 1/s")
    k_length: Number = Field(2.0, gt=0.0, le=1000.0, description="gain of task 3, 1/s")
    k_user: Number = Field(2.0, gt=0.0, le=1000.0, description="gain of task 4, 1/s")
    k_cg: Number = Field(2.0, gt=0.0, le=1000.0, description="gain of the CG ascent (task 5)")
    cg_rate_max: Number = Field(1.0, gt=0.0, le=100.0, description="cap on the CG step, m/s")
    point_rate_max: Number = Field(2.0, gt=0.0, le=100.0, description="cap on any control point's speed, m/s")
    saturation: Literal["uniform", "stack"] = Field(
        "uniform", description="how the speed cap is met: 'uniform' slows the whole step (older logs), 'stack' "
                               "takes speed from the lowest priority first (experiment.control.saturation)")
    # left out = no leash (eq. (10) as written), so protocols logged before the key existed re-simulate exactly
    user_leash: Annotated[Number, Field(gt=0.0, le=MAX_COORDINATE)] | None = Field(
        None, description="largest distance of usr_d from the controlled point (anti-windup of eq. (10)), m; "
                          "left out: no leash, eq. (10) as written")
    v_min: Number = Field(0.15, gt=0.0, le=100.0, description="flatness-regularity threshold, m/s")
    v_guard: Number = Field(0.0, ge=0.0, le=10.0, description="divisions by v use max(v, v_guard) near the "
                                                            "flatness singularity v = 0, m/s (0: none, older logs)")
    beta: Number = Field(1.0, gt=0.0, le=1000.0, description="feedback gain β of eq. (5)")
    ekf_update: Literal["first_order", "second_order"] = Field(
        "first_order", description="the EKF's measurement update: 'first_order' (older logs) or 'second_order' "
                                   "(the exact mean and covariance of the squared-distance readings of eq. (7))")
    max_point_step: Number = Field(0.08, gt=0.0, le=10.0, description="largest control-point move of one Euler "
                                                                       "sub-step of ẋ_c = u_c, m")
    max_substeps: Whole = Field(8, ge=1, le=64, description="Euler sub-steps per control step at most")
    rank_eps: Number = Field(1e-9, ge=0.0, le=1.0, description="singular values above it are removed by the "
                                                             "null-space projectors (Appendix)")
    sigma0: Number = Field(1e-3, gt=0.0, le=1.0, description="damping of the pseudo-inverse starts below this "
                                                            "singular value (Appendix)")
    lambda_max: Number = Field(1e-2, ge=0.0, le=1.0, description="largest damping λ of the pseudo-inverse")
    feedback_projection: Literal["user", "paper"] = Field(
        "user", description="'user': β J₄ (N₃ − N₄) ∇; 'paper': eq. (5) literally (see experiment.control.controller)")


class FeedbackConfig(_Section):
    """``[feedback]``: how f_usr (eq. (5)) is shown: an arrow of ``arrow_scale`` m per unit (CG-V), or a force
    of ``force_gain`` N per unit saturated at ``force_max`` N (CG-H; the device's safe continuous limit)."""

    arrow_scale: Number = Field(1.0, gt=0.0, le=1000.0, description="arrow length per unit of f_usr, m")
    force_gain: Number = Field(2.0, gt=0.0, le=1000.0, description="force per unit of f_usr, N")
    force_max: Number = Field(3.0, gt=0.0, le=100.0, description="saturation of the rendered force, N")


class RecordingConfig(_Section):
    """``[recording]``: rates (Hz) of the low-rate topics; the per-step topics are written every control step."""

    path_hz: Number = Field(1.0, gt=0.0, le=MAX_CONTROL_HZ, description="rate of /path, Hz")
    scene_hz: Number = Field(2.0, gt=0.0, le=MAX_CONTROL_HZ, description="rate of /scene, Hz")


# ------------------------------------------------------------------------------- the scenarios' geometry


@dataclass(frozen=True)
class Layout:
    """Switch positions and tile centres (read-only arrays (K, 2), or None) and where they came from."""

    switches: np.ndarray | None = None
    tiles: np.ndarray | None = None
    source: str = "none"


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


def grid_centres(nx: int, ny: int, x_range: tuple[float, float], y_range: tuple[float, float]) -> np.ndarray:
    """``nx`` × ``ny`` centres spanning the ranges inclusive (one column or row: the middle), shape (nx·ny, 2),
    row-major with x fastest: centre ``k`` is column ``k % nx``, row ``k // nx``."""
    xs = np.linspace(x_range[0], x_range[1], nx) if nx > 1 else np.array([0.5 * (x_range[0] + x_range[1])])
    ys = np.linspace(y_range[0], y_range[1], ny) if ny > 1 else np.array([0.5 * (y_range[0] + y_range[1])])
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


class PowerGridConfig(_Section):
    """``[power_grid]``: scenario #1's switches, their activation order and the activation radius."""

    switches: Annotated[tuple[Point, ...], Field(min_length=1, max_length=MAX_SWITCHES)] = Field(
        ((1.5, 1.5), (-1.5, 1.5), (-1.5, -1.5), (1.5, -1.5)), description="switch centres [[x, y], …], m")
    order: tuple[Whole, ...] | None = Field(
        None, description="activation order, indices into switches (left out: the order they are listed in)")
    activation_radius: Number = Field(0.15, gt=0.0, le=100.0,
                                      description="a pass of the real robot within this of the centre activates, m")

    @model_validator(mode="after")
    def _order_is_a_permutation(self) -> PowerGridConfig:
        n = len(self.switches)
        if self.order is not None and sorted(self.order) != list(range(n)):
            raise _LocatedError("order", f"must list each switch index 0..{n - 1} once, got {list(self.order)!r}")
        return self

    @property
    def activation_order(self) -> tuple[int, ...]:
        """The switch indices in the order they must be activated."""
        return tuple(range(len(self.switches))) if self.order is None else tuple(self.order)

    @property
    def switch_positions(self) -> np.ndarray:
        """The switch centres, a read-only array (S, 2), index order."""
        return _readonly(np.asarray(self.switches, dtype=float).reshape(-1, 2))

    def layout(self, source: str = "protocol") -> Layout:
        return Layout(switches=self.switch_positions, source=source)

    def describe(self) -> str:
        """One line for people."""
        where = ", ".join(f"({x:g}, {y:g})" for x, y in self.switches)
        order = " ".join(str(i) for i in self.activation_order)
        return (f"{len(self.switches)} switches at {where}, activated in the order {order} by a pass within "
                f"{self.activation_radius:g} m of a centre")


_GRID_KEYS = ("tiles_x", "tiles_y", "x_range", "y_range")
#: The default span of the tile centres in x and in y, m: 10 × 10 tiles at a 0.5 m pitch (the paper: the count only).
_PAPER_FLOOR = (-2.25, 2.25)


class MonitoringConfig(_Section):
    """``[infrastructure_monitoring]``: scenario #2's tiles — a grid of ``tiles_x`` × ``tiles_y`` centres over
    the ranges, or explicit ``tile_centres`` — and the visit radius."""

    tiles_x: Whole = Field(10, ge=1, le=MAX_TILES_PER_SIDE, description="tile columns (paper: 10 × 10 tiles)")
    tiles_y: Whole = Field(10, ge=1, le=MAX_TILES_PER_SIDE, description="tile rows")
    x_range: Range = Field(_PAPER_FLOOR, description="x of the first and the last tile centres [low, high], m")
    y_range: Range = Field(_PAPER_FLOOR, description="y of the first and the last tile centres [low, high], m")
    tile_centres: Annotated[tuple[Point, ...], Field(min_length=1, max_length=MAX_TILE_CENTRES)] | None = Field(
        None, description="explicit tile centres [[x, y], …], m, instead of the grid (left out: the grid)")
    visit_radius: Number = Field(0.2, gt=0.0, le=100.0, description="a pass within this of a centre visits the tile, m")

    @field_validator("x_range", "y_range")
    @classmethod
    def _low_below_high(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v[0] < v[1]:
            raise ValueError(f"must be [low, high] with low < high, got {list(v)!r}")
        return v

    @model_validator(mode="after")
    def _grid_or_list(self) -> MonitoringConfig:
        given = [k for k in _GRID_KEYS if k in self.model_fields_set]
        if self.tile_centres is not None and given:
            raise _LocatedError("tile_centres", f"give either tile_centres or the grid ({', '.join(given)}), not both")
        return self

    def centres(self) -> np.ndarray:
        """The tile centres, a read-only array (K, 2): tile ``k`` is row ``k`` (grid: x fastest)."""
        if self.tile_centres is not None:
            return _readonly(np.asarray(self.tile_centres, dtype=float).reshape(-1, 2))
        return _readonly(grid_centres(self.tiles_x, self.tiles_y, self.x_range, self.y_range))

    @property
    def n_tiles(self) -> int:
        return len(self.tile_centres) if self.tile_centres is not None else self.tiles_x * self.tiles_y

    def layout(self, source: str = "protocol") -> Layout:
        return Layout(tiles=self.centres(), source=source)

    def describe(self) -> str:
        """One line for people."""
        if self.tile_centres is not None:
            tiles = f"{self.n_tiles} tiles at listed centres"
        else:
            (x0, x1), (y0, y1) = self.x_range, self.y_range
            tiles = f"{self.n_tiles} tiles ({self.tiles_x} × {self.tiles_y}) centred over x [{x0:g}, {x1:g}] m, " \
                    f"y [{y0:g}, {y1:g}] m"
        return f"{tiles}, visited by a pass within {self.visit_radius:g} m of a centre"


TaskConfig = PowerGridConfig | MonitoringConfig


# ---------------------------------------------------------------------------------- the scenario names


@dataclass(frozen=True)
class ScenarioKind:
    """One scenario's names and facts. ``name`` is the protocol's and the logs' (``[protocol] scenario``, the
    metadata), and the TOML section of its layout; ``kind`` the short name the world's states, the simulated
    operators and the metrics use; ``aliases`` what people type (``#1``, ``tiles``, …)."""

    name: str
    kind: str
    number: int
    title: str
    user_task: str
    paper_time_limit_s: float
    config: type[PowerGridConfig] | type[MonitoringConfig]
    aliases: tuple[str, ...]


#: The scenarios of Section V by protocol name (the world's classes: experiment.world.scenarios.SCENARIO_CLASSES).
SCENARIOS: dict[str, ScenarioKind] = {
    s.name: s
    for s in (
        ScenarioKind("power_grid", "power_grid", 1, "power grid activation", "point", 90.0, PowerGridConfig,
                     ("power_grid", "power-grid", "powergrid", "1", "#1", "switches", "point")),
        ScenarioKind("infrastructure_monitoring", "monitoring", 2, "infrastructure monitoring", "centroid", 400.0,
                     MonitoringConfig, ("infrastructure_monitoring", "infrastructure-monitoring", "monitoring",
                                        "2", "#2", "tiles", "centroid")),
    )
}
SCENARIO_NAMES: tuple[str, ...] = tuple(SCENARIOS)


def find_scenario(name: str | int) -> ScenarioKind | None:
    """The scenario of any accepted name or alias (case and surrounding blanks ignored), or None."""
    key = str(name).strip().lower()
    return next((s for s in SCENARIOS.values() if key in s.aliases), None)


def lookup_scenario(name: str | int) -> ScenarioKind:
    """:func:`find_scenario`, or ``ValueError`` listing the scenarios and their aliases."""
    found = find_scenario(name)
    if found is None:
        known = "; ".join(f"{s.name!r} (aliases: {', '.join(s.aliases[1:])})" for s in SCENARIOS.values())
        raise ValueError(f"unknown scenario {name!r}; expected one of {known}")
    return found


def canonical_scenario(name: str | int) -> str:
    """``"power_grid"`` or ``"monitoring"`` (the kind) for any accepted alias; ``ValueError`` otherwise."""
    return lookup_scenario(name).kind


def scenario_kind(name: str) -> str:
    """``"power_grid"`` (#1), ``"monitoring"`` (#2) or ``"unknown"``."""
    found = find_scenario(name)
    return "unknown" if found is None else found.kind


AXES = ("+x", "-x", "+y", "-y", "+z", "-z")

OMEGA6_SAFE_FORCE_N = 6.0
"""The default safe limit for the Omega.6: half its 12 N continuous force. A participant holds the
handle lightly and is not braced for a push; the study's feedback saturates at 5 N (``[feedback]
force_max``), so 6 N never changes the intended force and only bounds what a fault could render."""


class DeviceConfig(_Section):
    """``[device]``: how a live handle maps to u_h of eq. (10) and f_usr of eq. (5) to a force (every key
    optional; the defaults are the paper's Omega.6). The mapping itself: :mod:`experiment.devices.mapping`."""

    centre_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="handle position (device frame, m) at which u_h = 0")
    dead_band_m: float = Field(0.004, ge=0.0, le=0.05, description="radius around the centre with u_h = 0, m")
    gain_per_s: float = Field(6.0, gt=0.0, description="rate per displacement beyond the dead band, (m/s)/m")
    max_rate_m_s: float = Field(0.5, gt=0.0, description="largest |u_h|, m/s")
    axes: tuple[str, str] = Field(
        ("+y", "-x"), description="the device axis (with sign) that drives world x, and world y")
    end_button: int = Field(0, ge=-1, le=15, description="button that ends a trial of scenario #2 (-1: none)")
    force_limit_n: float = Field(
        OMEGA6_SAFE_FORCE_N, gt=0.0, le=12.0, description="safe force limit, N (the driver's own is never exceeded)")
    ramp_in_s: float = Field(1.0, ge=0.0, le=10.0, description="force ramp-in at the start of a trial, s")
    ramp_out_s: float = Field(0.5, ge=0.0, le=10.0, description="force ramp-out at the end of a trial, s")
    stall_timeout_ms: float = Field(
        80.0, gt=0.0, le=90.0, description="no command from the control loop for this long: force zeroed (stall)")
    silence_timeout_ms: float = Field(
        80.0, gt=0.0, le=90.0, description="nothing from the device for this long: force zeroed (device fault)")

    @field_validator("axes")
    @classmethod
    def _axes(cls, v: tuple[str, str]) -> tuple[str, str]:
        for a in v:
            if a not in AXES:
                raise ValueError(f"each axis must be one of {', '.join(AXES)}, got {a!r}")
        if v[0][1] == v[1][1]:
            raise ValueError(f"world x and world y need two different device axes, got {list(v)}")
        return v


# -------------------------------------------------------------------------------------- the whole file


class ProtocolConfig(_Section):
    """A protocol file: one field per TOML section. ``[protocol]``, ``[world]`` and ``[path]`` are required
    (they have keys without a default); the others may be left out. Only the protocol's own scenario may
    have its section (``[power_grid]`` or ``[infrastructure_monitoring]``)."""

    model_config = ConfigDict(title="navstudy protocol", json_schema_extra={
        "description": "A navstudy scenario protocol (TOML): every number of one scenario of Cognetti et al., "
                       "RA-L 2020, Section V. Keys left out take the default."})

    protocol: ProtocolSection
    world: WorldSection
    rates: RatesSection = Field(default_factory=RatesSection, description="control and sensing rates")
    path: PathSection
    controller: ControllerSection = Field(default_factory=ControllerSection, description="the task stack's gains")
    feedback: FeedbackConfig = Field(default_factory=FeedbackConfig, description="how f_usr is shown (eq. (5))")
    recording: RecordingConfig = Field(default_factory=RecordingConfig, description="rates of the low-rate topics")
    power_grid: PowerGridConfig = Field(default_factory=PowerGridConfig, description="scenario #1's layout")
    infrastructure_monitoring: MonitoringConfig = Field(default_factory=MonitoringConfig,
                                                        description="scenario #2's layout")
    device: DeviceConfig = Field(default_factory=DeviceConfig, description="a live handle's mapping and limits")

    @model_validator(mode="after")
    def _consistent(self) -> ProtocolConfig:
        kind = self.kind
        if self.path.user_task != kind.user_task:
            raise _LocatedError("path.user_task", f"must be {kind.user_task!r} for scenario {kind.name!r} (Section "
                                                  f"V: #1 moves a point on the path, #2 the centroid), "
                                                  f"got {self.path.user_task!r}")
        for other in SCENARIOS.values():
            if other is not kind and other.name in self.model_fields_set:
                raise _LocatedError(other.name, f"is the section of scenario {other.name!r}; this is a {kind.name!r} "
                                           f"protocol (its layout goes in [{kind.name}])")
        t, hz = self.protocol.time_limit_s, self.rates.control_hz
        if t * hz > MAX_STEPS:
            raise _LocatedError("protocol.time_limit_s", f"must be ≤ {MAX_STEPS / hz:g} s at rates.control_hz = {hz:g} "
                                                    f"(at most {MAX_STEPS} control steps a trial), got {t:g}")
        if t * hz < 1.0:
            raise _LocatedError("protocol.time_limit_s", f"must be at least one control step ({1.0 / hz:g} s at "
                                                    f"rates.control_hz = {hz:g}), got {t:g}")
        return self

    @property
    def kind(self) -> ScenarioKind:
        return SCENARIOS[self.protocol.scenario]

    @property
    def task(self) -> TaskConfig:
        """The section of this protocol's scenario (its defaults where the file has none)."""
        return getattr(self, self.kind.name)


def protocol_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a protocol file, for editors (``navstudy protocol --schema``)."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **ProtocolConfig.model_json_schema()}


# ---------------------------------------------------------------------------------------- the protocol


@dataclass(frozen=True)
class Protocol:
    """One scenario's protocol, loaded and checked: the validated ``config``, the file's ``text`` (logged with
    every trial; its SHA-256 identifies the protocol) and where it came from (``source``)."""

    config: ProtocolConfig
    text: str
    source: str

    @property
    def scenario(self) -> str:
        """``"power_grid"`` | ``"infrastructure_monitoring"``."""
        return self.config.protocol.scenario

    @property
    def kind(self) -> ScenarioKind:
        return self.config.kind

    @property
    def title(self) -> str:
        return self.config.protocol.title

    @property
    def time_limit(self) -> float:
        return self.config.protocol.time_limit_s

    @property
    def task(self) -> TaskConfig:
        return self.config.task

    @property
    def layout(self) -> Layout:
        return self.task.layout(f"protocol {self.source}")

    @property
    def feedback(self) -> FeedbackConfig:
        return self.config.feedback

    @property
    def recording(self) -> RecordingConfig:
        return self.config.recording

    @property
    def device(self) -> DeviceConfig:
        return self.config.device

    @property
    def dt(self) -> float:
        """The control period, s."""
        return 1.0 / self.config.rates.control_hz

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    # Transitional: the loop layer's ``protocol.controller`` / ``protocol.plant``, built by
    # experiment.world.configure and imported only when asked for (by the loop, never by the log or the
    # analysis), so that this module neither loads nor depends on the controller, the world or numba (the
    # import-linter layers). Prefer experiment.world.configure.controller_config / plant_config(protocol).
    @cached_property
    def controller(self) -> Any:
        """The :class:`experiment.control.controller.ControllerConfig` of this protocol."""
        return import_module("experiment.world.configure").controller_config(self)

    @cached_property
    def plant(self) -> Any:
        """The :class:`experiment.world.plant.PlantConfig` of this protocol."""
        return import_module("experiment.world.configure").plant_config(self)

    def with_time_limit(self, seconds: float) -> Protocol:
        """The same protocol with another ``[protocol] time_limit_s`` (its text rewritten, so the logged text,
        its hash and a replay agree with what ran)."""
        line = re.compile(r"^(\s*time_limit_s\s*=\s*)([^#\r\n]*?)([ \t]*(#.*)?)$", re.MULTILINE)
        def value(m: re.Match) -> str:  # a comment after the value keeps its column where it can
            new = repr(float(seconds))
            return m.group(1) + (new.ljust(len(m.group(2))) if m.group(4) else new) + m.group(3)

        text, n = line.subn(value, self.text, count=1)
        if n != 1:
            raise ProtocolError(f"{self.source}: no 'time_limit_s = …' line to rewrite")
        return parse_protocol(text, self.source)


# ------------------------------------------------------------------------------ reading and the errors


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Check and convert a protocol's TOML text; a bad one raises :class:`ProtocolError` (module docstring)."""
    if len(text) > MAX_TEXT_BYTES:
        raise ProtocolError(f"{source}: {len(text)} characters: a protocol has at most {MAX_TEXT_BYTES}")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ProtocolError(f"{source}: not valid TOML: arrays or tables nested too deeply") from None
    try:
        config = ProtocolConfig.model_validate(raw)
    except ValidationError as exc:
        raise ProtocolError("\n".join(f"{source}: {p}" for p in describe_errors(exc, ProtocolConfig))) from None
    return Protocol(config, text, source)


def describe_errors(exc: ValidationError, root: type[BaseModel], section: str = "") -> list[str]:
    """One readable line per problem of a validation of ``root`` (``section.key: what was expected, got …``);
    ``section``: the TOML section ``root`` is (when it is one section, not the whole file).

    An error of a container that only repeats one of its items' (pydantic reports both) is left out.
    """
    errors = exc.errors(include_url=False)
    locs = [tuple(e["loc"]) for e in errors]
    lines = [
        _describe(e, root, (section,) if section else ())
        for e, loc in zip(errors, locs, strict=True)
        if not any(len(other) > len(loc) and other[: len(loc)] == loc for other in locs)
    ]
    return list(dict.fromkeys(lines))


_BOUNDS = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", "≥"), "less_than": ("lt", "<"),
           "less_than_equal": ("le", "≤")}
_TYPES = {
    "int_type": "must be an integer", "int_from_float": "must be an integer", "float_type": "must be a number",
    "finite_number": "must be a finite number (not nan or inf)", "string_type": "must be a string",
    "tuple_type": "must be a list", "list_type": "must be a list", "model_type": "must be a table",
    "dict_type": "must be a table", "model_attributes_type": "must be a table",
}


def _describe(error: dict[str, Any], root: type[BaseModel], prefix: tuple) -> str:
    loc, kind, ctx = tuple(error["loc"]), error["type"], error.get("ctx") or {}
    where = _where(prefix + loc)
    cause = ctx.get("error")
    if isinstance(cause, _LocatedError):
        return f"{_where(prefix + loc + tuple(cause.key.split('.')))}: {cause}"
    if kind == "extra_forbidden":
        return _unknown(loc, root, prefix)
    field = _field_at(root, loc)
    if kind == "missing":
        if field is not None and isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
            needed = [k for k, f in field.annotation.model_fields.items() if f.is_required()]
            keys = f"its key {needed[0]} has" if len(needed) == 1 else f"its keys {', '.join(needed)} have"
            return f"[{loc[-1]}]: missing section ({keys} no default)"
        note = f" ({field.description})" if field is not None and field.description else ""
        return f"{where}: missing{note}"
    if kind in _BOUNDS:
        name, sign = _BOUNDS[kind]
        expected = f"must be {sign} {_number(ctx[name])}"
    elif kind in ("too_short", "too_long"):
        expected = _length_expected(kind, ctx, loc, field)
    elif kind == "literal_error":
        expected = f"must be {ctx['expected']}"
    elif kind == "value_error" and cause is not None:
        return f"{where}: {cause}"
    else:
        expected = _TYPES.get(kind, error["msg"][:1].lower() + error["msg"][1:])
    return f"{where}: {expected}, got {_show(error['input'])}"


def _where(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{_name(part)}" if out else _name(part))
    return out


def _name(part: Any) -> str:
    """A key as the message shows it: as written, or quoted with escapes when it holds a control character
    (a carriage return or an escape sequence from the file must not rewrite the person's terminal)."""
    text = str(part)
    return text if text.isprintable() else repr(text)


def _field_at(root: type[BaseModel], loc: tuple) -> Any:
    """The FieldInfo of the key at ``loc`` below ``root`` (None for an item of a list, or no such key)."""
    model: Any = root
    field = None
    for part in loc:
        if isinstance(part, int) or not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        field = model.model_fields.get(part)
        if field is None:
            return None
        model = field.annotation
    return field


def _unknown(loc: tuple, root: type[BaseModel], prefix: tuple) -> str:
    model = root if len(loc) == 1 else getattr(_field_at(root, loc[:-1]), "annotation", None)
    keys = list(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else []
    if model is ProtocolConfig:
        return f"[{_name(loc[-1])}]: unknown section; the sections are " + ", ".join(f"[{k}]" for k in keys)
    table = _name((prefix + loc)[-2]) if len(prefix + loc) > 1 else "it"
    return f"{_where(prefix + loc)}: unknown key; the keys of [{table}] are " + ", ".join(keys)


def _length_expected(kind: str, ctx: dict, loc: tuple, field: Any) -> str:
    if loc and isinstance(loc[-1], int):
        return "must be a point [x, y]"
    lengths = {getattr(m, "min_length", None) for m in getattr(field, "metadata", [])} | {
        getattr(m, "max_length", None) for m in getattr(field, "metadata", [])}
    lengths.discard(None)
    if len(lengths) == 1:
        return f"must have {lengths.pop()} items"
    if kind == "too_short":
        return f"must have at least {ctx.get('min_length')} items"
    return f"must have at most {ctx.get('max_length')} items (a resource bound)"


def _number(v: Any) -> str:
    v = float(v)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def _show(value: Any) -> str:
    if isinstance(value, list | tuple) and len(value) > 8:
        return f"a list of {len(value)} items"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "…"


# ------------------------------------------------------------------------------------------ the files


def protocols_dir() -> Path:
    """The shipped ``protocols/`` folder (package data: in a checkout or in an installed wheel)."""
    return protocols.folder()


def resolve_protocol_path(name_or_path: str | Path) -> Path:
    """A path as given, or a scenario name → its shipped protocol file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    if str(name_or_path) in SCENARIO_NAMES:
        return protocols.shipped(str(name_or_path))
    raise ProtocolError(
        f"no protocol {str(name_or_path)!r}: give a .toml file or one of the scenarios " + ", ".join(SCENARIO_NAMES)
    )


def load_protocol(name_or_path: str | Path) -> Protocol:
    """Load a protocol from a file, or a shipped scenario by name (``power_grid``, …)."""
    path = resolve_protocol_path(name_or_path)
    try:
        if path.stat().st_size > 4 * MAX_TEXT_BYTES:
            raise ProtocolError(f"{path}: {path.stat().st_size} bytes: a protocol has at most {MAX_TEXT_BYTES}")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(f"{path}: no such protocol file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: cannot be read: {exc}") from None
    return parse_protocol(text, str(path))
