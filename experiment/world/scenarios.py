"""The two task scenarios of the study (Cognetti et al., RA-L 2020, Sec. V) as pure rules.

Scenario #1, *power grid activation* (``"power_grid"``): switches must be activated in a given order. A
switch activates only when the **real** robot passes over its centre: the segment travelled by the real
robot during the step (previous → current true position) comes within ``activation_radius`` of the
centre of the *next* switch in the order. Passing over a later switch does nothing, and so does the
*estimated* robot passing over the next one — but that last event is what frustrates participants (they
see the robot go over the switch and it does not turn green), so it is counted: one "pass without
activation" per entry of the estimated robot into the activation disc of the next switch that ends
(the estimated robot leaves the disc, or the trial ends) without that switch having been activated.
Done when the last switch is on (or at the time limit).

Scenario #2, *infrastructure monitoring* (``"monitoring"``): a grid of tiles. A tile counts as visited by
the real robot and, separately, by the estimated robot, when *that* robot's step segment comes within
``visit_radius`` of its centre; each tile counts once per robot. The participant sees only the tiles
visited by the estimated robot. Done at the time limit or when the participant ends the trial
(:meth:`MonitoringState.end`).

Everything here is a deterministic function of the positions fed to ``step``; nothing knows about the
controller, the EKF or the operator. Segment–point distances are computed for all switches/tiles at once
(:func:`segment_point_distance`), so a step costs a few microseconds whatever the number of tiles.

Crossing a centre between two samples counts (the whole segment is tested, not its end points). The
reported event time is interpolated along the segment between the previous and the current step time,
and the event position is the point of the segment closest to the centre. ``display()`` returns
*copies* (read-only arrays): a simulated operator with a reaction delay keeps old displays in a queue,
and they must not change under it.

Default parameters (protocol parameters; the paper gives the counts and limits but not the layout):

* #1: four switches at (1.5, 1.5), (−1.5, 1.5), (−1.5, −1.5), (1.5, −1.5), activated in that order;
  activation radius 0.15 m; time limit 90 s (paper).
* #2: 10 × 10 = 100 tiles (paper) with centres on a regular grid over [−2.25, 2.25]² (pitch 0.5 m);
  visit radius 0.2 m; time limit 400 s (paper).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

__all__ = [
    "SCENARIOS",
    "MonitoringConfig",
    "MonitoringDisplay",
    "MonitoringState",
    "PowerGridConfig",
    "PowerGridDisplay",
    "PowerGridState",
    "ScenarioState",
    "TaskEvent",
    "canonical_scenario",
    "make_scenario",
    "segment_point_distance",
    "tile_grid",
]

EventKind = Literal["switch_activated", "tile_visited"]
Actor = Literal["real", "estimated"]

#: Canonical scenario names and their accepted aliases.
SCENARIOS: dict[str, tuple[str, ...]] = {
    "power_grid": ("power_grid", "power-grid", "powergrid", "1", "#1", "switches", "point"),
    "monitoring": (
        "monitoring",
        "infrastructure_monitoring",
        "infrastructure-monitoring",
        "2",
        "#2",
        "tiles",
        "centroid",
    ),
}


def canonical_scenario(name: str | int) -> str:
    """Return ``"power_grid"`` or ``"monitoring"`` for any accepted alias; ``ValueError`` otherwise."""
    key = str(name).strip().lower()
    for canonical, aliases in SCENARIOS.items():
        if key in aliases:
            return canonical
    known = ", ".join(f"{c!r} (aliases: {', '.join(a[1:])})" for c, a in SCENARIOS.items())
    raise ValueError(f"unknown scenario {name!r}; expected one of {known}")


# --------------------------------------------------------------------------------------------- geometry


@njit(cache=True)
def _segment_point_distance(p0: np.ndarray, p1: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    l2 = dx * dx + dy * dy
    n = pts.shape[0]
    dist = np.empty(n)
    tau = np.zeros(n)
    for k in range(n):
        rx, ry = pts[k, 0] - p0[0], pts[k, 1] - p0[1]
        t = 0.0
        if l2 > 0.0:
            t = min(max((rx * dx + ry * dy) / l2, 0.0), 1.0)
        tau[k] = t
        ex, ey = rx - t * dx, ry - t * dy
        dist[k] = np.sqrt(ex * ex + ey * ey)
    return dist, tau


def segment_point_distance(p0: np.ndarray, p1: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each of ``points`` (K, 2) to the segment p0→p1, and the segment parameter.

    Returns ``(dist, tau)``, both shape (K,): ``tau`` ∈ [0, 1] locates the closest point
    ``p0 + tau·(p1 − p0)``. A zero-length segment is a point (``tau = 0``). Compiled with numba (it runs
    twice per control step over all tiles).
    """
    p0 = np.ascontiguousarray(np.asarray(p0, dtype=float)[:2])
    p1 = np.ascontiguousarray(np.asarray(p1, dtype=float)[:2])
    pts = np.ascontiguousarray(points, dtype=float)
    return _segment_point_distance(p0, p1, pts)


def tile_grid(
    nx: int = 10,
    ny: int = 10,
    x_range: tuple[float, float] = (-2.25, 2.25),
    y_range: tuple[float, float] = (-2.25, 2.25),
) -> np.ndarray:
    """Tile centres, shape (nx·ny, 2): ``nx`` × ``ny`` centres spanning the given ranges inclusive.

    Row-major with x fastest: tile ``k`` is column ``k % nx``, row ``k // nx``.
    """
    if nx < 1 or ny < 1:
        raise ValueError(f"tile grid needs nx ≥ 1 and ny ≥ 1, got nx={nx}, ny={ny}")
    xs = np.linspace(x_range[0], x_range[1], nx) if nx > 1 else np.array([0.5 * (x_range[0] + x_range[1])])
    ys = np.linspace(y_range[0], y_range[1], ny) if ny > 1 else np.array([0.5 * (y_range[0] + y_range[1])])
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _xy(p: Sequence[float] | np.ndarray) -> np.ndarray:
    a = np.asarray(p, dtype=float).ravel()
    if a.size < 2:
        raise ValueError(f"a position needs at least (x, y), got {p!r}")
    return a[:2]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, slots=True)
class TaskEvent:
    """Something that happened in a scenario during one step.

    ``kind`` is ``"switch_activated"`` or ``"tile_visited"``; ``index`` the switch/tile index (into the
    configured positions / tile centres); ``by`` is ``"real"`` or ``"estimated"``; ``t`` the time of the
    pass (interpolated within the step); ``x, y`` the point of the travelled segment closest to the centre.
    """

    kind: EventKind
    index: int
    by: Actor
    t: float
    x: float
    y: float


# ------------------------------------------------------------------------------------------ scenario #1

DEFAULT_SWITCHES: tuple[tuple[float, float], ...] = ((1.5, 1.5), (-1.5, 1.5), (-1.5, -1.5), (1.5, -1.5))


@dataclass(frozen=True)
class PowerGridConfig:
    """Scenario #1 parameters. ``order`` lists switch indices in activation order (default: as given)."""

    switch_positions: tuple[tuple[float, float], ...] = DEFAULT_SWITCHES
    order: tuple[int, ...] | None = None
    activation_radius: float = 0.15
    time_limit: float | None = 90.0

    def __post_init__(self) -> None:
        n = len(self.switch_positions)
        if n < 1:
            raise ValueError("power_grid.switch_positions: expected at least one (x, y) switch position")
        for i, p in enumerate(self.switch_positions):
            if len(p) != 2:
                raise ValueError(f"power_grid.switch_positions[{i}]: expected (x, y), got {p!r}")
        if self.order is not None and sorted(self.order) != list(range(n)):
            raise ValueError(f"power_grid.order: expected a permutation of 0..{n - 1}, got {list(self.order)!r}")
        if not self.activation_radius > 0:
            raise ValueError(f"power_grid.activation_radius: expected > 0 m, got {self.activation_radius!r}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"power_grid.time_limit: expected > 0 s or None, got {self.time_limit!r}")

    @property
    def activation_order(self) -> tuple[int, ...]:
        return tuple(range(len(self.switch_positions))) if self.order is None else tuple(self.order)


@dataclass(frozen=True)
class PowerGridDisplay:
    """What the participant sees in #1: all switches, which are on (green), and the next one (red)."""

    positions: np.ndarray  # (S, 2)
    activated: np.ndarray  # (S,) bool
    next_index: int | None  # switch index of the next one to activate, None when all are on
    next_position: np.ndarray | None  # (2,)


class PowerGridState:
    """Rules of scenario #1 for one trial. Feed it every step with :meth:`step`."""

    scenario = "power_grid"

    def __init__(self, config: PowerGridConfig | None = None) -> None:
        self.config = config or PowerGridConfig()
        self.positions = _readonly(np.asarray(self.config.switch_positions, dtype=float))
        self.order = self.config.activation_order
        self.radius = float(self.config.activation_radius)
        self.reset()

    def reset(self) -> None:
        n = self.positions.shape[0]
        self._k = 0  # position in the activation order
        self.activated = np.zeros(n, dtype=bool)
        self.activation_times: list[float] = []
        self.activation_events: list[TaskEvent] = []
        self.estimated_passes_without_activation = 0
        self.missed_pass_times: list[float] = []  # when each such pass ended
        self._est_inside: int | None = None  # the switch whose disc the estimated robot is in
        self._pass_switch: int | None = None
        self._t_prev: float | None = None
        self._t_last: float | None = None

    # -- queries
    @property
    def next_index(self) -> int | None:
        return self.order[self._k] if self._k < len(self.order) else None

    @property
    def completed(self) -> bool:
        return self._k >= len(self.order)

    @property
    def timed_out(self) -> bool:
        lim = self.config.time_limit
        return lim is not None and self._t_last is not None and self._t_last >= lim and not self.completed

    @property
    def done(self) -> bool:
        """All switches on, or the time limit reached."""
        return self.completed or self.timed_out

    @property
    def completion_time(self) -> float | None:
        return self.activation_times[-1] if self.completed else None

    def display(self) -> PowerGridDisplay:
        nxt = self.next_index
        return PowerGridDisplay(
            positions=self.positions,
            activated=_readonly(self.activated),
            next_index=nxt,
            next_position=None if nxt is None else _readonly(self.positions[nxt]),
        )

    # -- the rule
    def step(
        self,
        t: float,
        true_prev: np.ndarray,
        true_now: np.ndarray,
        est_prev: np.ndarray,
        est_now: np.ndarray,
    ) -> list[TaskEvent]:
        """Apply one step: the real robot moved true_prev→true_now, the estimate est_prev→est_now."""
        t = float(t)
        t0 = t if self._t_last is None else self._t_last
        self._t_last = t
        events: list[TaskEvent] = []
        a, b = _xy(true_prev), _xy(true_now)
        # The real robot: activate the next switch; the rest of the segment may then reach the following
        # one (only with very long steps), so keep testing from the activation point on.
        start = 0.0
        while not self.completed:
            idx = self.order[self._k]
            seg_a = a + start * (b - a)
            dist, tau = segment_point_distance(seg_a, b, self.positions[idx : idx + 1])
            if dist[0] > self.radius:
                break
            frac = start + float(tau[0]) * (1.0 - start)
            p = a + frac * (b - a)
            te = t0 + frac * (t - t0)
            ev = TaskEvent("switch_activated", int(idx), "real", te, float(p[0]), float(p[1]))
            events.append(ev)
            self.activation_events.append(ev)
            self.activation_times.append(te)
            self.activated[idx] = True
            self._k += 1
            start = frac
            if start >= 1.0:
                break
        # The estimated robot: count passes over the next switch that end without activating it.
        if self._pass_switch is not None and self.activated[self._pass_switch]:
            self._pass_switch = None  # the switch came on during the pass: not a frustrating one
        nxt = self.next_index
        inside = False
        if nxt is not None:
            dist, _ = segment_point_distance(_xy(est_prev), _xy(est_now), self.positions[nxt : nxt + 1])
            inside = bool(dist[0] <= self.radius)
        if self._est_inside is not None and (not inside or self._est_inside != nxt):
            self._close_pass(t)  # left the disc (or the next switch changed under it)
            self._est_inside = None
        if inside and self._est_inside is None:
            self._pass_switch = nxt
            self._est_inside = nxt
        return events

    def _close_pass(self, t: float) -> None:
        if self._pass_switch is not None and not self.activated[self._pass_switch]:
            self.estimated_passes_without_activation += 1
            self.missed_pass_times.append(t)
        self._pass_switch = None

    def finish(self) -> None:
        """Close an estimated pass still open at the end of the trial (call once, at the end)."""
        if self._est_inside is not None and self._t_last is not None:
            self._close_pass(self._t_last)
            self._est_inside = None

    def summary(self) -> dict:
        lim = self.config.time_limit
        ct = self.completion_time
        if ct is not None and lim:
            norm = ct / lim
        elif lim:
            norm = 1.0
        else:
            norm = None
        return {
            "scenario": self.scenario,
            "n_switches": int(self.positions.shape[0]),
            "switches_activated": int(self.activated.sum()),
            "completed": self.completed,
            "completion_time": ct,
            "normalized_time": norm,
            "activation_times": list(self.activation_times),
            "estimated_passes_without_activation": int(self.estimated_passes_without_activation),
            "last_time": self._t_last,
        }


# ------------------------------------------------------------------------------------------ scenario #2


@dataclass(frozen=True)
class MonitoringConfig:
    """Scenario #2 parameters: a grid of ``nx`` × ``ny`` tile centres over the ranges, or explicit centres."""

    nx: int = 10
    ny: int = 10
    x_range: tuple[float, float] = (-2.25, 2.25)
    y_range: tuple[float, float] = (-2.25, 2.25)
    visit_radius: float = 0.2
    time_limit: float | None = 400.0
    tile_centres: tuple[tuple[float, float], ...] | None = field(default=None)

    def __post_init__(self) -> None:
        if self.tile_centres is None and (self.nx < 1 or self.ny < 1):
            raise ValueError(f"monitoring.nx/ny: expected ≥ 1, got nx={self.nx!r}, ny={self.ny!r}")
        if self.tile_centres is not None and len(self.tile_centres) < 1:
            raise ValueError("monitoring.tile_centres: expected at least one (x, y) centre")
        if not self.visit_radius > 0:
            raise ValueError(f"monitoring.visit_radius: expected > 0 m, got {self.visit_radius!r}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"monitoring.time_limit: expected > 0 s or None, got {self.time_limit!r}")

    def centres(self) -> np.ndarray:
        if self.tile_centres is not None:
            c = np.asarray(self.tile_centres, dtype=float)
            if c.ndim != 2 or c.shape[1] != 2:
                raise ValueError(f"monitoring.tile_centres: expected a list of (x, y), got shape {c.shape}")
            return c
        return tile_grid(self.nx, self.ny, self.x_range, self.y_range)


@dataclass(frozen=True)
class MonitoringDisplay:
    """What the participant sees in #2: the tiles, and those visited by the *estimated* robot."""

    tile_centres: np.ndarray  # (K, 2)
    visited: np.ndarray  # (K,) bool — estimated visits only


class MonitoringState:
    """Rules of scenario #2 for one trial."""

    scenario = "monitoring"

    def __init__(self, config: MonitoringConfig | None = None) -> None:
        self.config = config or MonitoringConfig()
        self.tile_centres = _readonly(self.config.centres())
        self.radius = float(self.config.visit_radius)
        self.reset()

    def reset(self) -> None:
        k = self.tile_centres.shape[0]
        self.visited_real = np.zeros(k, dtype=bool)
        self.visited_estimated = np.zeros(k, dtype=bool)
        self.visit_time_real = np.full(k, np.nan)
        self.visit_time_estimated = np.full(k, np.nan)
        self.ended_by: str | None = None
        self.end_time: float | None = None
        self._t_last: float | None = None

    @property
    def n_tiles(self) -> int:
        return int(self.tile_centres.shape[0])

    @property
    def done(self) -> bool:
        return self.ended_by is not None

    def end(self, t: float) -> None:
        """The participant ends the trial (no effect if it has already ended)."""
        if self.ended_by is None:
            self.ended_by = "participant"
            self.end_time = float(t)

    def display(self) -> MonitoringDisplay:
        return MonitoringDisplay(tile_centres=self.tile_centres, visited=_readonly(self.visited_estimated))

    def _visit(
        self,
        by: Actor,
        p0: np.ndarray,
        p1: np.ndarray,
        visited: np.ndarray,
        times: np.ndarray,
        t0: float,
        t: float,
    ) -> list[TaskEvent]:
        dist, tau = segment_point_distance(p0, p1, self.tile_centres)
        new = np.flatnonzero((dist <= self.radius) & ~visited)
        if new.size == 0:
            return []
        new = new[np.argsort(tau[new], kind="stable")]  # in the order they were passed
        visited[new] = True
        times[new] = t0 + tau[new] * (t - t0)
        d = p1 - p0
        return [
            TaskEvent(
                "tile_visited",
                int(j),
                by,
                float(times[j]),
                float(p0[0] + tau[j] * d[0]),
                float(p0[1] + tau[j] * d[1]),
            )
            for j in new
        ]

    def step(
        self,
        t: float,
        true_prev: np.ndarray,
        true_now: np.ndarray,
        est_prev: np.ndarray,
        est_now: np.ndarray,
    ) -> list[TaskEvent]:
        """Apply one step (ignored once the trial has ended)."""
        t = float(t)
        if self.done:
            return []
        t0 = t if self._t_last is None else self._t_last
        self._t_last = t
        events = self._visit("real", _xy(true_prev), _xy(true_now), self.visited_real, self.visit_time_real, t0, t)
        events += self._visit(
            "estimated", _xy(est_prev), _xy(est_now), self.visited_estimated, self.visit_time_estimated, t0, t
        )
        lim = self.config.time_limit
        if lim is not None and t >= lim and self.ended_by is None:
            self.ended_by = "time_limit"
            self.end_time = t
        return events

    def finish(self) -> None:
        """Nothing to close in #2 (kept for a uniform interface)."""

    def summary(self) -> dict:
        real = int(self.visited_real.sum())
        est = int(self.visited_estimated.sum())
        lim = self.config.time_limit
        end = self.end_time if self.end_time is not None else self._t_last
        return {
            "scenario": self.scenario,
            "n_tiles": self.n_tiles,
            "tiles_real": real,
            "tiles_estimated": est,
            "tile_difference": est - real,
            "tiles_both": int((self.visited_real & self.visited_estimated).sum()),
            "tiles_estimated_only": int((self.visited_estimated & ~self.visited_real).sum()),
            "tiles_real_only": int((self.visited_real & ~self.visited_estimated).sum()),
            "ended_by": self.ended_by,
            "completion_time": end,
            "normalized_time": (end / lim) if (end is not None and lim) else None,
            "last_time": self._t_last,
        }


ScenarioState = PowerGridState | MonitoringState


def make_scenario(name: str | int, **params) -> ScenarioState:
    """Build a scenario state by name (any alias of ``"power_grid"`` / ``"monitoring"``) and parameters.

    ``params`` are the fields of :class:`PowerGridConfig` or :class:`MonitoringConfig`; an unknown field
    raises ``ValueError`` naming it and the fields there are.
    """
    canonical = canonical_scenario(name)
    cls, state = (PowerGridConfig, PowerGridState) if canonical == "power_grid" else (MonitoringConfig, MonitoringState)
    known = set(cls.__dataclass_fields__)
    unknown = sorted(set(params) - known)
    if unknown:
        raise ValueError(
            f"{canonical}: unknown parameter(s) {', '.join(unknown)}; expected some of {', '.join(sorted(known))}"
        )
    for key in ("switch_positions", "tile_centres"):
        if key in params and params[key] is not None:
            params[key] = tuple(tuple(float(v) for v in p) for p in params[key])
    for key in ("order",):
        if key in params and params[key] is not None:
            params[key] = tuple(int(v) for v in params[key])
    for key in ("x_range", "y_range"):
        if key in params:
            params[key] = tuple(float(v) for v in params[key])
    return state(cls(**params))
